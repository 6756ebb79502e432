"""Ranks and restart file names, and the division of a problem between MPI ranks as a
restart file records it (for :mod:`spheral.io.restart`)."""

import os

import numpy as np

from ..boundaries.distributed import domain_boundary
from ..errors import RestartError
from ._tree import encode_name, normalize

__all__ = ["match_division", "rank_path", "restart_path", "write_division"]


def _rank_size():
    """(rank, size) from :mod:`spheral.parallel` when it exists, else (0, 1)."""
    try:
        from .. import parallel
    except ImportError:
        return 0, 1
    r = getattr(parallel, "rank", 0)
    s = getattr(parallel, "size", 1)
    r = r() if callable(r) else r
    s = s() if callable(s) else s
    return int(r), int(s)


def rank_path(path, rank=None, size=None):
    """The file of ``rank`` for the logical restart file ``path``.

    With one rank the path is returned unchanged; with several, ``_rank<r>`` is inserted
    before the suffix (``run_cycle000100.h5`` -> ``run_cycle000100_rank0003.h5``). A path
    that already names a rank file has its rank replaced.
    """
    r0, s0 = _rank_size()
    rank = r0 if rank is None else int(rank)
    size = s0 if size is None else int(size)
    path = os.fspath(path)
    if size <= 1:
        return path
    stem, suffix = os.path.splitext(logical_path(path))
    return f"{stem}_rank{rank:04d}{suffix}"


def logical_path(path):
    """The logical name of a set that ``path`` (a logical name or one rank's file) names."""
    stem, suffix = os.path.splitext(os.fspath(path))
    head, sep, tail = stem.rpartition("_rank")
    return (head if sep and tail.isdigit() else stem) + (suffix or ".h5")


def names_divided_set(path):
    """True when ``path`` is no file but the logical name of a divided run's set (its
    rank-0 file exists)."""
    return not os.path.exists(path) and os.path.exists(rank_path(path, 0, 2))


def restart_path(base, cycle):
    """Logical restart file name for ``cycle``: ``<base>_cycle<cycle:06d>.h5``."""
    return f"{os.fspath(base)}_cycle{int(cycle):06d}.h5"


def write_division(root, db):
    """Record in the restart tree ``root`` the global ids of this rank's nodes, when ``db``
    is divided between MPI ranks (a group ``domain``: one int64 dataset per node list), so
    that a restore finds them again."""
    if domain_boundary(db) is None:
        return
    dg = root.group("domain")
    for nl in db.node_lists:
        dg.data[encode_name(nl.name)] = normalize(np.array(nl.global_ids))


def match_division(tree, db, path):
    """Give every rank of a divided problem the nodes its restart file holds: a run divided
    again as its nodes moved (``redistribute_every``) wrote other nodes than the rebuilt
    set-up's first division gives each rank. Collective: every rank calls it."""
    from .. import parallel
    from .._domains import assign

    stored = tree.groups.get("domain")
    if domain_boundary(db) is None:
        if stored is not None:
            raise RestartError(
                f"restart file {path!r} holds one MPI rank's part of a divided problem; "
                "divide the running problem first (spheral.parallel.distribute)")
        return
    problem, ids = None, {}
    if stored is None:
        problem = (f"restart file {path!r} was written by a problem not divided between "
                   "the MPI ranks, the running one is divided")
    else:
        for nl in db.node_lists:
            data = stored.data.get(encode_name(nl.name))
            if data is None:
                problem = (f"restart file {path!r} has no global ids for node list "
                           f"{nl.name!r}")
                break
            ids[nl.name] = np.asarray(data, dtype=np.int64)
    # every rank learns of another's refusal (before any of them re-divides the nodes)
    said = parallel.comm.allgather(problem)
    refused = [(r, p) for r, p in enumerate(said) if p is not None]
    if refused:
        raise RestartError(problem if problem is not None else
                           f"MPI rank {refused[0][0]}: {refused[0][1]}")
    differs = any(not np.array_equal(ids[nl.name], nl.global_ids) for nl in db.node_lists)
    if parallel.allreduce_max(int(differs)):
        assign(db, ids, parallel.comm)
