"""One serial restart file from the files of a divided run, and the other way round.

A run divided between MPI ranks (:func:`spheral.parallel.distribute`) writes one restart
file per rank, each holding that rank's nodes and, in its ``domain`` group, their global
ids; such a set restores on the same rank count. :func:`gather_restart` makes one serial
file of the set, :func:`scatter_restart` divides a serial file between K ranks, so a run
can continue on another rank count: gather, then scatter to K if K > 1.

What moves with the nodes (every row follows its node's global id):

* the node lists' fields;
* package and policy restart fields stored as ``field`` or ``field_list``;
* arrays of the integrator's restart state under a state key ``"<name>|<node list>"``
  with one row per internal node of that list (CheapSynchronousRK2's midpoint
  derivatives).

Everything else (clock, scalars, other arrays, boundary state) is the whole problem's and
must be the same in every rank's file; a value that differs is refused by name, since no
rule says how to combine it. The DataBase's DistributedBoundary (the last boundary of a
divided run) is dropped from a gathered file and added to a scattered one.

Both work on files alone, without MPI and without the problem; the result is written
atomically and restores as a file written by the run itself would (the serial row of a
node is its global id order, which is the set-up's order).
"""

import json
import os

import numpy as np

from ..errors import RestartError
from ._ranks import logical_path, rank_path
from .restart import read_verified
from ._tree import Node, decode_name, encode_name, to_python, write_stamped

__all__ = ["gather_restart", "scatter_restart"]

_DOMAIN = "DistributedBoundary"
# root attributes that differ between the files of one set by construction
_PER_FILE = ("rank", "n_ranks", "created", "digest")


def _rank_files(path):
    """The files of the set ``path`` names (a logical name or one rank's file), read."""
    first = rank_path(path, 0, 2)
    if not os.path.exists(first):
        raise RestartError(f"there is no file of rank 0, {first!r}: {os.fspath(path)!r} "
                           "names no set of per-rank restart files")
    trees = [read_verified(first)]
    size = int(to_python(trees[0].attrs.get("n_ranks", 1)))
    if size < 2:
        raise RestartError(f"restart file {first!r} records {size} rank(s): it is not part "
                           "of a divided run's set")
    for r in range(1, size):
        p = rank_path(path, r, size)
        if not os.path.exists(p):
            raise RestartError(f"the restart set of {os.fspath(path)!r} lacks the file of "
                               f"rank {r} of {size}, {p!r}")
        trees.append(read_verified(p))
    for r, t in enumerate(trees):
        if (int(to_python(t.attrs.get("rank", -1))), int(to_python(t.attrs.get("n_ranks", 0)))
                ) != (r, size):
            raise RestartError(f"restart file {rank_path(path, r, size)!r} says it is rank "
                               f"{to_python(t.attrs.get('rank'))} of "
                               f"{to_python(t.attrs.get('n_ranks'))}, not {r} of {size}")
        if "domain" not in t.groups:
            raise RestartError(f"restart file {rank_path(path, r, size)!r} has no global ids "
                               "(group 'domain'): it was not written by a divided run")
    return trees


def _same(a, b):
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                and a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes())
    return a == b


def _agree(values, what):
    """The one value every file holds for ``what``."""
    for r, v in enumerate(values[1:], 1):
        if not _same(values[0], v):
            raise RestartError(f"{what} differs between the files of ranks 0 and {r}; it is "
                               "not a value over nodes, and cannot be gathered")
    return values[0]


def _follows(node, kind, k, lists, state):
    """The node list whose nodes the rows of dataset ``k`` of ``node`` follow, else None:
    a ``field`` entry's values, a ``field_list`` entry's dataset of each node list, an
    integrator state array under a key ``"<name>|<node list>"``."""
    if kind == "field" and k == "values":
        return node.attrs.get("node_list")
    if kind == "field_list":
        return decode_name(k)
    if state:
        head, sep, tail = decode_name(k).rpartition("|")
        return tail if sep and head and tail in lists else None
    return None


class _Rows:
    """The rows of every node list across the files: gather concatenates in rank order
    and sorts by global id; scatter picks each rank's rows."""

    def __init__(self, counts, take):
        self.counts = counts        # {node list: [rows of file 0, file 1, ...]}
        self.take = take            # {node list: index array into the concatenation}


def _merge(nodes, rows, what, lists, state=False):
    """One node from the same node of every file: node rows combined by ``rows``,
    everything else agreed on."""
    out = Node()
    first = nodes[0]
    for r, n in enumerate(nodes[1:], 1):
        if set(n.attrs) != set(first.attrs) or set(n.data) != set(first.data) \
                or set(n.groups) != set(first.groups):
            raise RestartError(f"{what} holds different entries in the files of ranks 0 "
                               f"and {r}")
    for k in first.attrs:
        out.attrs[k] = _agree([n.attrs[k] for n in nodes], f"{what} attribute {k!r}")
    kind = first.attrs.get("kind")
    for k in first.data:
        parts = [n.data[k] for n in nodes]
        nl = _follows(first, kind, k, lists, state)
        if nl is not None and nl in rows.counts and all(
                p.ndim >= 1 and p.shape[0] == c for p, c in zip(parts, rows.counts[nl])):
            out.data[k] = np.ascontiguousarray(np.concatenate(parts)[rows.take[nl]])
        else:
            out.data[k] = _agree(parts, f"{what} dataset {decode_name(k)!r}")
    for k in first.groups:
        out.groups[k] = _merge([n.groups[k] for n in nodes], rows, f"{what}/{decode_name(k)}",
                               lists, state)
    return out


def _split(node, rows, r, lists, kind=None, state=False):
    """Rank ``r``'s part of a node of a serial file (node rows picked by ``rows``)."""
    out = Node()
    out.attrs.update(node.attrs)
    kind = node.attrs.get("kind", kind)
    for k, v in node.data.items():
        nl = _follows(node, kind, k, lists, state)
        if nl is not None and nl in rows.counts and v.ndim >= 1 \
                and v.shape[0] == rows.counts[nl][0]:
            out.data[k] = np.ascontiguousarray(v[rows.take[nl][r]])
        else:
            out.data[k] = v
    for k, g in node.groups.items():
        out.groups[k] = _split(g, rows, r, lists, state=state)
    return out


def _finish(tree, rank, size):
    tree.attrs["rank"] = np.asarray(rank, dtype=np.int64)
    tree.attrs["n_ranks"] = np.asarray(size, dtype=np.int64)
    return tree


def _boundaries(group, keep):
    """The boundaries group with the domain boundary dropped (keep=False) or added last."""
    out = Node()
    listed = [group.groups[k] for k in sorted(group.groups, key=int)]
    listed = [g for g in listed if g.attrs.get("class") != _DOMAIN]
    if keep:
        g = Node()
        g.attrs["class"] = _DOMAIN
        listed.append(g)
    for i, g in enumerate(listed):
        out.groups[str(i)] = g
    return out


def gather_restart(path, out=None):
    """Write one serial restart file from the per-rank files of a divided run.

    Parameters
    ----------
    path : str or os.PathLike
        The logical name the run wrote (``restart/sod_cycle000100.h5``) or any of its
        per-rank files (``..._rank0001.h5``); every rank's file must be there.
    out : str or os.PathLike, optional
        The serial file to write (default: the logical name, which no rank file uses).

    Returns
    -------
    str
        The file written.

    Raises
    ------
    RestartError
        A file of the set is missing, damaged or of another set (rank, clock, node
        lists, packages), the global ids do not give every node once, or a value that
        is not over nodes differs between the files (named).
    """
    trees = _rank_files(path)
    lists = json.loads(trees[0].attrs["node_lists"])
    enc = {name: encode_name(name) for name in lists}
    counts, take = {}, {}
    for name in lists:
        ids = [np.asarray(t.groups["domain"].data.get(enc[name], np.zeros(0, np.int64)))
               for t in trees]
        for r, (t, i) in enumerate(zip(trees, ids)):
            n = int(to_python(t.groups["node_lists"].groups[enc[name]].attrs["n_internal"]))
            if i.shape != (n,):
                raise RestartError(f"the file of rank {r} holds {n} nodes of node list "
                                   f"{name!r} but {i.shape[0]} global ids")
        every = np.concatenate(ids)
        if np.unique(every).size != every.size:
            raise RestartError(f"a global id of node list {name!r} is in more than one "
                               "rank's file")
        counts[name] = [i.size for i in ids]
        take[name] = np.argsort(every, kind="stable")
    rows = _Rows(counts, take)
    root = Node()
    for k in trees[0].attrs:
        if k not in _PER_FILE:
            root.attrs[k] = _agree([t.attrs.get(k) for t in trees], f"root attribute {k!r}")
    for g in ("node_lists", "packages", "policies", "integrator"):
        parts = [t.groups[g] for t in trees]
        if g == "node_lists":
            merged = root.group(g)
            for name in lists:
                merged.groups[enc[name]] = _node_list(
                    [p.groups[enc[name]] for p in parts], name, take[name])
        elif g == "integrator":
            root.groups[g] = _merge(parts, rows, "the integrator", lists, state=True)
        else:
            root.groups[g] = _merge(parts, rows, g, lists)
    bparts = [_boundaries(t.groups["boundaries"], keep=False) for t in trees]
    root.groups["boundaries"] = _merge(bparts, rows, "boundaries", lists)
    target = os.fspath(out) if out is not None else logical_path(path)
    return write_stamped(target, _finish(root, 0, 1))


def _node_list(nodes, name, take):
    """A node list's group from every file: each dataset is over its nodes."""
    m = Node()
    what = f"node list {name!r}"
    for k in nodes[0].attrs:
        if k != "n_internal":
            m.attrs[k] = _agree([n.attrs.get(k) for n in nodes], f"{what} attribute {k!r}")
    m.attrs["n_internal"] = np.asarray(take.size, dtype=np.int64)
    for r, n in enumerate(nodes):
        if set(n.data) != set(nodes[0].data):
            raise RestartError(f"{what} has other fields in the file of rank {r} than in "
                               "rank 0's")
    for k in nodes[0].data:
        m.data[k] = np.ascontiguousarray(np.concatenate([n.data[k] for n in nodes])[take])
    return m


def scatter_restart(path, ranks, out=None):
    """Divide a serial restart file between ``ranks`` MPI ranks: one file per rank.

    The nodes are divided as :func:`spheral.parallel.distribute` divides them (runs of
    equal node count along one Morton curve over every node list); a run on ``ranks``
    ranks that divides its set-up and restores the logical name continues from them (each
    rank is given the nodes of its file, whatever its set-up's division was).

    Parameters
    ----------
    path : str or os.PathLike
        A serial restart file (written by an undivided run, or by :func:`gather_restart`).
    ranks : int
        The rank count, at least 2.
    out : str or os.PathLike, optional
        The logical name of the files to write (default ``path``); rank ``r`` writes
        :func:`~spheral.io.rank_path` of it.

    Returns
    -------
    list of str
        The files written, by rank.
    """
    from .._domains import owners

    if isinstance(ranks, bool) or not isinstance(ranks, (int, np.integer)) or ranks < 2:
        raise RestartError(f"scatter_restart: ranks must be an integer >= 2, got {ranks!r}")
    ranks = int(ranks)
    path = os.fspath(path)
    tree = read_verified(path)
    if int(to_python(tree.attrs.get("n_ranks", 1))) != 1 or "domain" in tree.groups:
        raise RestartError(f"restart file {path!r} is one rank's part of a divided run; "
                           "gather the set into one serial file first (gather_restart)")
    lists = json.loads(tree.attrs["node_lists"])
    groups = tree.groups["node_lists"].groups
    xs = [np.asarray(groups[encode_name(name)].data["position"], dtype=np.float64)
          for name in lists]
    dim = int(to_python(tree.attrs["dim"]))
    pts = np.concatenate([x.reshape(-1, dim) for x in xs])
    if pts.shape[0] == 0:
        raise RestartError(f"restart file {path!r} has no nodes to divide")
    owner = owners(pts, np.ones(pts.shape[0]), ranks)
    counts, take, start = {}, {}, 0
    for name, x in zip(lists, xs):
        o = owner[start:start + x.shape[0]]
        start += x.shape[0]
        counts[name] = [x.shape[0]]
        take[name] = [(o == r).nonzero()[0] for r in range(ranks)]
    rows = _Rows(counts, take)
    target = os.fspath(out) if out is not None else path
    made = []
    for r in range(ranks):
        part = Node()
        part.attrs.update({k: v for k, v in tree.attrs.items() if k not in _PER_FILE})
        nls = part.group("node_lists")
        for name in lists:
            g = groups[encode_name(name)]
            m = Node()
            m.attrs.update(g.attrs)
            m.attrs["n_internal"] = np.asarray(take[name][r].size, dtype=np.int64)
            for k, v in g.data.items():
                m.data[k] = np.ascontiguousarray(v[take[name][r]])
            nls.groups[encode_name(name)] = m
        for g in ("packages", "policies"):
            part.groups[g] = _split(tree.groups[g], rows, r, lists)
        part.groups["integrator"] = _split(tree.groups["integrator"], rows, r, lists,
                                           state=True)
        part.groups["boundaries"] = _boundaries(tree.groups["boundaries"], keep=True)
        dom = part.group("domain")
        for name in lists:
            dom.data[encode_name(name)] = np.ascontiguousarray(take[name][r], dtype=np.int64)
        made.append((rank_path(target, r, ranks), _finish(part, r, ranks)))
    return [write_stamped(p, t) for p, t in made]
