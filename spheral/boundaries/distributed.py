"""The boundary between MPI domains: ghosts of the nodes other ranks own.

After :func:`spheral.parallel.distribute` each rank owns part of every node list. Its
pairs with nodes of other ranks go through a :class:`DistributedBoundary`, which the
integrators append last to every package's boundaries (after the physical ones, so that the
ghosts those make near a wall can be sent too):

* :meth:`~DistributedBoundary.set_ghost_nodes` finds, for every other rank, the rows of each
  node list (internal, and ghosts of the physical boundaries) within reach of that rank's
  nodes, and appends the rows the other ranks send as ghosts;
* :meth:`~DistributedBoundary.update_ghost_nodes` exchanges their positions and H,
  :meth:`~DistributedBoundary.apply_ghost_boundary` the values of one field.

"Within reach": a row k is sent to rank p when its distance to the bounding box of p's
internal nodes is at most the larger of its own support radius and the largest support
radius of p's nodes, which holds every pair the neighbour search can make (an SPH pair
needs ``|x_i - x_j|`` within the support of one of the two nodes).

The exchanges are point-to-point between the ranks that send each other rows, and each
rank must refresh the same fields in the same order: packages refresh their ghosts through
their boundary list whatever their own node counts (a rank that skipped a refresh because
it holds no ghost would leave its peers waiting).
"""

import numpy as np

from .. import parallel
from ..errors import ParallelError
from .base import GHOST_EPOCH, support_radius

__all__ = ["DistributedBoundary", "domain_boundary"]

_TAG = 7_101


class _Exchange:
    """One node list's sends (rank, rows) and receives (rank, first ghost row, count)."""

    __slots__ = ("count", "first", "node_list", "recvs", "sends")

    def __init__(self, node_list, sends, recvs, first, count):
        self.node_list = node_list
        self.sends = sends
        self.recvs = recvs
        self.first = first
        self.count = count


class DistributedBoundary:
    """Ghosts of the nodes that other MPI ranks own (see the module's description).

    Not a :class:`~spheral.Boundary`: its ghosts have no control nodes on this rank, so it
    fills them through its own methods (the boundary protocol), not a compiled gather plan.
    """

    #: culling would drop rows a peer sends to, and the exchange counts would differ
    allow_ghost_culling = False

    def __init__(self, comm=None):
        self._comm = comm
        self._sets = {}

    @property
    def comm(self):
        return parallel.comm if self._comm is None else self._comm

    def _label(self):
        return type(self).__name__

    # -- the boundary protocol --------------------------------------------------------------
    @property
    def node_lists(self):
        return tuple(s.node_list for s in self._sets.values())

    @property
    def num_ghost_nodes(self):
        return int(sum(s.count for s in self._sets.values()))

    def ghost_nodes(self, node_list):
        """The ghost rows this rank received on ``node_list`` (NodeList or name)."""
        s = self._sets.get(getattr(node_list, "name", node_list))
        if s is None:
            return np.empty(0, dtype=np.int64)
        return np.arange(s.first, s.first + s.count, dtype=np.int64)

    def control_nodes(self, node_list):
        """None on this rank: the ghosts' sources are another rank's nodes."""
        return np.empty(0, dtype=np.int64)

    def send_nodes(self, node_list):
        """``{rank: rows}`` of ``node_list`` this rank sends as ghosts to each other rank."""
        s = self._sets.get(getattr(node_list, "name", node_list))
        return {} if s is None else {p: rows.copy() for p, rows in s.sends}

    def reset(self):
        GHOST_EPOCH[0] += 1
        self._sets = {}

    def set_ghost_nodes(self, db, extent_factor=1.0):
        """Append the ghosts of the other ranks' nodes to every node list of ``db``."""
        comm = self.comm
        size, rank = comm.Get_size(), comm.Get_rank()
        GHOST_EPOCH[0] += 1
        self._sets = {}
        for nl in db.node_lists:
            n_int, n_all = nl.n_internal, nl.num_nodes
            x = nl.position.all_values[:n_all]
            R = extent_factor * support_radius(nl.H.all_values[:n_all], nl.kernel_extent)
            if n_int:
                box = (x[:n_int].min(axis=0), x[:n_int].max(axis=0), float(R[:n_int].max()))
            else:
                box = None
            boxes = comm.allgather(box)
            sends = []
            counts = [0] * size
            for p, other in enumerate(boxes):
                if p == rank or other is None or n_all == 0:
                    continue
                lo, hi, reach = other
                gap = np.maximum(np.maximum(lo - x, x - hi), 0.0)
                rows = (np.sqrt((gap * gap).sum(axis=1)) <= np.maximum(R, reach)).nonzero()[0]
                if rows.size:
                    sends.append((p, rows.astype(np.int64)))
                    counts[p] = int(rows.size)
            incoming = comm.alltoall(counts)
            recvs, first = [], n_all
            for p, c in enumerate(incoming):
                if c:
                    recvs.append((p, first, int(c)))
                    first += int(c)
            nl.set_ghost_count(nl.n_ghost + (first - n_all))
            self._sets[nl.name] = _Exchange(nl, sends, recvs, n_all, first - n_all)
        self.update_ghost_nodes(db)

    def update_ghost_nodes(self, db=None):
        """Exchange the ghosts' positions and H."""
        for s in self._iter(db):
            if s.sends or s.recvs:
                self._exchange_many(s, [s.node_list.position, s.node_list.H])

    def apply_ghost_boundary(self, field):
        """Fill ``field``'s ghost rows from the ranks that own them."""
        s = self._sets.get(field.node_list.name)
        if s is not None and s.node_list is field.node_list:
            self._exchange(s, field)

    def apply_ghost_boundaries(self, fields):
        """Fill the ghost rows of every Field in ``fields`` in one message per node list and
        peer (what :func:`spheral.boundaries.refresh_ghosts` uses); every rank must pass
        the same fields in the same order."""
        groups = {}
        for f in fields:
            s = self._sets.get(f.node_list.name)
            if s is not None and s.node_list is f.node_list and (s.sends or s.recvs):
                groups.setdefault(s.node_list.name, (s, []))[1].append(f)
        for s, group in groups.values():
            self._exchange_many(s, group)

    def finalize_ghost_boundary(self):
        pass

    def set_violation_nodes(self, db):
        pass

    def enforce_boundary(self, state=None, db=None):
        pass

    def _iter(self, db):
        if db is None:
            return list(self._sets.values())
        return [self._sets[nl.name] for nl in db.node_lists if nl.name in self._sets]

    def _exchange(self, s, field):
        if s.sends or s.recvs:
            self._exchange_many(s, [field])

    def _exchange_many(self, s, fields):
        # the rows of every field side by side: one message to and from each peer
        comm = self.comm
        nl = s.node_list
        n = s.first + s.count
        columns = []
        for f in fields:
            data = f.all_values
            if data.shape[0] < n:
                raise ParallelError(
                    f"{self._label()}: field {f.name!r} of node list {nl.name!r} has "
                    f"{data.shape[0]} rows, fewer than the {n} its ghosts need; call "
                    "set_ghost_nodes(db) after changing ghost counts")
            columns.append(data.reshape(data.shape[0], -1))
        width = sum(c.shape[1] for c in columns)
        try:
            incoming = [np.empty((count, width)) for _, _, count in s.recvs]
            reqs = [comm.Irecv(buf, source=p, tag=_TAG)
                    for (p, _, _), buf in zip(s.recvs, incoming)]
            outgoing = [np.concatenate([c[rows] for c in columns], axis=1)
                        for _, rows in s.sends]
            reqs += [comm.Isend(buf, dest=p, tag=_TAG)
                     for (p, _), buf in zip(s.sends, outgoing)]
            _waitall(reqs)
        except Exception as exc:
            names = ", ".join(repr(f.name) for f in fields)
            raise ParallelError(
                f"{self._label()}: the exchange of field(s) {names} of node list "
                f"{nl.name!r} failed on rank {comm.Get_rank()}: {exc}") from exc
        for (_, first, count), buf in zip(s.recvs, incoming):
            at = 0
            for c in columns:
                w = c.shape[1]
                c[first:first + count] = buf[:, at:at + w]
                at += w

    def __repr__(self):
        comm = self.comm
        return (f"DistributedBoundary(rank {comm.Get_rank()} of {comm.Get_size()}, "
                f"{self.num_ghost_nodes} ghosts)")


def _waitall(reqs):
    if not reqs:
        return
    from mpi4py import MPI
    MPI.Request.Waitall(reqs)


def domain_boundary(db):
    """The DataBase's :class:`DistributedBoundary` when :func:`spheral.parallel.distribute`
    has divided it over more than one rank, else None."""
    return db.__dict__.get("_domain_boundary")


def _set_domain_boundary(db, boundary):
    db.__dict__["_domain_boundary"] = boundary

