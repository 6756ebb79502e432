"""Domain decomposition over MPI ranks: :func:`distribute` and :func:`gathered`.

:func:`distribute` orders the nodes of every node list of a DataBase together along one
Morton (Z-order) curve over their common bounding box and gives each rank a run of the curve
of equal work (node count, or given weights): each rank then owns a compact region of space,
the same one for every node list. Nodes keep their global ids (``node_list.global_ids``) so
that results can be gathered back in the serial order.

:func:`gathered` is the other direction for output: inside it every node list on every rank
holds all the internal nodes of the problem in global-id order (errors against analytic
solutions, profiles, plots), and on leaving it each rank's own nodes come back as they were.
"""

import contextlib
import hashlib

import numpy as np

from .errors import ParallelError, ValidationError
from .field_names import HydroFieldNames as HFN

__all__ = ["assign", "distribute", "gathered", "morton_keys", "owners"]

_BITS = {1: 62, 2: 31, 3: 21}


def _spread(v, dim):
    # the bits of v (uint64) moved to every dim-th place
    v = v.astype(np.uint64)
    if dim == 2:
        v &= np.uint64(0x00000000FFFFFFFF)
        for shift, mask in ((16, 0x0000FFFF0000FFFF), (8, 0x00FF00FF00FF00FF),
                            (4, 0x0F0F0F0F0F0F0F0F), (2, 0x3333333333333333),
                            (1, 0x5555555555555555)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    elif dim == 3:
        v &= np.uint64(0x1FFFFF)
        for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF),
                            (8, 0x100F00F00F00F00F), (4, 0x10C30C30C30C30C3),
                            (2, 0x1249249249249249)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def morton_keys(x, lo, hi):
    """Morton keys (uint64) of the points ``x`` (n, dim) in the box ``[lo, hi]``."""
    x = np.asarray(x, dtype=np.float64)
    n, dim = x.shape
    bits = _BITS[dim]
    span = np.where(hi > lo, hi - lo, 1.0)
    cells = float(2 ** bits - 1)
    q = np.clip(np.floor((x - lo) / span * cells), 0.0, cells).astype(np.uint64)
    key = np.zeros(n, dtype=np.uint64)
    for a in range(dim):
        key |= _spread(q[:, a], dim) << np.uint64(dim - 1 - a)
    return key


def _attached(nl):
    """Every Field on the node list (its own, the packages', and copies of them)."""
    return [f for f in (ref() for ref in list(nl._attached.values())) if f is not None]


def _fields_of(nl):
    """The node list's fields by name, once each: its own, then for every other name the
    first made (a package's field before the copies that snapshots make of it)."""
    out = dict(nl.fields)
    for f in _attached(nl):
        out.setdefault(f.name, f)
    return out


def _digest(nl):
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(nl.position.values).tobytes())
    h.update(np.ascontiguousarray(nl.mass.values).tobytes())
    return h.hexdigest()


def _whole(comm, nl, extra):
    """Every internal row of the node list over the ranks, in global-id order, as
    ``(ids, {field name: values})`` (and the arrays of ``extra`` under ``(label,)``): from
    this rank's copy when every rank holds the same nodes, from rank 0 when only rank 0
    has any, gathered from all ranks otherwise."""
    fields = _fields_of(nl)
    names = sorted(fields)
    counts = comm.allgather(nl.n_internal)
    labels = sorted(extra)
    if len(set(comm.allgather((tuple(names), tuple(labels))))) != 1:
        raise ParallelError(f"distribute: node list {nl.name!r} has different fields (or "
                            "arrays to carry) on different ranks")
    local = {k: np.array(fields[k].values) for k in names}
    for label in labels:
        a = np.asarray(extra[label])
        if a.shape[:1] != (nl.n_internal,):
            raise ValidationError(f"distribute: array {label!r} to carry has {a.shape[:1]} "
                                  f"rows, node list {nl.name!r} {nl.n_internal} nodes")
        local[(label,)] = np.array(a)
    names = names + [(label,) for label in labels]
    ids = np.array(nl.global_ids)
    if len(set(counts)) == 1 and len(set(comm.allgather(_digest(nl)))) == 1:
        return ids, local                                   # the same set-up on every rank
    if all(c == 0 for c in counts[1:]):
        return comm.bcast((ids, local) if comm.Get_rank() == 0 else None, root=0)
    parts = comm.allgather((ids, local))
    ids = np.concatenate([p[0] for p in parts])
    order = np.argsort(ids, kind="stable")
    if np.unique(ids).size != ids.size:
        raise ParallelError(f"distribute: node list {nl.name!r} has a global id on more "
                            "than one rank")
    return ids[order], {k: np.concatenate([p[1][k] for p in parts])[order] for k in names}


def owners(pts, w, size):
    """The rank (int64) of each point ``pts`` (n, dim) when ``size`` ranks take runs of
    equal work ``w`` (n,) along the Morton curve over the points' bounding box."""
    keys = morton_keys(pts, pts.min(axis=0), pts.max(axis=0))
    order = np.argsort(keys, kind="stable")
    cum = np.cumsum(w[order]) - 0.5 * w[order]
    total = cum[-1] + 0.5 * w[order][-1] if w.size else 0.0
    owner = np.empty(pts.shape[0], dtype=np.int64)
    owner[order] = np.minimum((cum * size / max(total, 1e-300)).astype(np.int64), size - 1) \
        if total > 0.0 else np.arange(order.size) * size // max(order.size, 1)
    return owner


def distribute(db, comm, weights=None, carry=None):
    """Divide the nodes of ``db`` over the MPI ranks (every node owned by exactly one rank).

    Parameters
    ----------
    db : DataBase
        Set up on every rank alike, on rank 0 alone (the other ranks' node lists empty), or
        already distributed (the nodes are then divided again as they now lie).
    weights : dict, optional
        Work per node, ``{node list name: array over the whole node list in global-id
        order}``; the default counts every node as 1.
    comm : mpi4py communicator
        :func:`spheral.parallel.distribute` passes :data:`spheral.parallel.comm`.
    carry : dict, optional
        Arrays over the internal nodes to move with them, ``{node list name: {label:
        array}}`` (what an integrator keeps between steps in node order); each is replaced
        by the array of the nodes this rank then owns.

    Returns
    -------
    DistributedBoundary or None
        The boundary between the domains (the integrators append it to every package), or
        None with one rank, where nothing changes.

    Notes
    -----
    Call it before the integrator's first step, or between steps: what an integrator keeps
    in node order outside the node lists' fields is then not carried over (a new division
    epoch: CheapSynchronousRK2 evaluates its predictor afresh on every rank), whereas the
    integrators' ``redistribute_every`` carries it with the nodes.
    """
    from .boundaries.base import _set_domain_boundary, domain_boundary
    from .boundaries.distributed import DistributedBoundary

    size, rank = comm.Get_size(), comm.Get_rank()
    if size == 1:
        return None
    lists = db.node_lists
    for nl in lists:
        nl.set_ghost_count(0)
    carry = {} if carry is None else carry
    whole = [_whole(comm, nl, carry.get(nl.name, {})) for nl in lists]
    xs = [w[1][HFN.position] for w in whole]
    pts = np.concatenate(xs) if xs else np.zeros((0, db.dim or 1))
    if pts.shape[0] == 0:
        raise ValidationError("distribute: the DataBase has no nodes")
    w = []
    for nl, (ids, _) in zip(lists, whole):
        wi = np.ones(ids.size) if weights is None or nl.name not in weights else \
            np.asarray(weights[nl.name], dtype=np.float64).reshape(-1)
        if wi.shape != (ids.size,) or not (np.all(np.isfinite(wi)) and np.all(wi >= 0.0)):
            raise ValidationError(f"distribute: weights of node list {nl.name!r} must be "
                                  f"{ids.size} finite values >= 0")
        w.append(wi)
    owner = owners(pts, np.concatenate(w), size)
    start = 0
    for nl, (ids, values) in zip(lists, whole):
        mine = (owner[start:start + ids.size] == rank).nonzero()[0]
        start += ids.size
        fields = _fields_of(nl)
        nl.resize(mine.size)
        for name, f in fields.items():
            f.values[...] = values[name][mine]
        nl._set_global_ids(ids[mine])
        nl.divided = True
        moved = carry.get(nl.name, {})
        for label in moved:
            moved[label] = values[(label,)][mine]
    db.connectivity_map = None
    db.connectivity_options = None
    boundary = domain_boundary(db) or DistributedBoundary(comm)
    _set_domain_boundary(db, boundary)          # a new division epoch
    boundary.reset()
    return boundary


def assign(db, ids, comm):
    """Give each rank of a divided ``db`` exactly the nodes ``ids[node list name]`` (global
    ids, in that order), wherever they are now: the division a restart file was written
    with. Collective; every id must be owned by exactly one rank's list."""
    from .boundaries.base import _set_domain_boundary, domain_boundary

    for nl in db.node_lists:
        nl.set_ghost_count(0)
    for nl in db.node_lists:
        have, values = _whole(comm, nl, {})
        want = np.asarray(ids[nl.name], dtype=np.int64)
        wanted = np.concatenate(comm.allgather(want))
        at = np.minimum(np.searchsorted(have, want), max(have.size - 1, 0))
        if (np.unique(wanted).size != wanted.size or wanted.size != have.size
                or not np.array_equal(have[at], want)):
            raise ValidationError(f"the division of node list {nl.name!r} to restore does "
                                  "not give every node to exactly one rank")
        fields = _fields_of(nl)
        nl.resize(want.size)
        for name, f in fields.items():
            f.values[...] = values[name][at]
        nl._set_global_ids(want)
        nl.divided = True
    db.connectivity_map = None
    db.connectivity_options = None
    boundary = domain_boundary(db)
    _set_domain_boundary(db, boundary)          # a new division epoch
    boundary.reset()


@contextlib.contextmanager
def gathered(db, comm):
    """Inside the block every node list on every rank holds the whole problem's internal
    nodes in global-id order (every field: the node list's own and the packages'); on
    leaving, each rank's own nodes and ghosts come back exactly as they were. A no-op unless
    ``db`` was distributed over more than one rank."""
    from .boundaries.distributed import domain_boundary

    if domain_boundary(db) is None or comm.Get_size() == 1:
        yield db
        return
    saved = []
    for nl in db.node_lists:
        every = [(f, np.array(f.all_values)) for f in _attached(nl)]
        saved.append((nl, nl.n_internal, nl.n_ghost, _fields_of(nl), every, nl.global_ids))
    try:
        for nl, _, _, fields, _, _ in saved:
            all_ids, values = _whole(comm, nl, {})
            nl.resize(all_ids.size)
            for k, f in fields.items():
                f.values[...] = values[k]
            nl._set_global_ids(all_ids)
        yield db
    finally:
        for nl, n, g, _, every, ids in saved:
            nl.resize(n)
            nl.set_ghost_count(g)
            for f, values in every:
                f.all_values[...] = values
            nl._set_global_ids(ids)
