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

"Within reach": every rank publishes the cells of one grid (half the smallest median
support radius wide) that hold its internal nodes, of every node list, with the largest
support radius in each; a row k with support radius R is sent to rank p when one of p's
cells lies within ``ceil(R / width)`` cells of k's cell in every direction, or k's cell
lies within ``ceil(r / width)`` cells of a cell of p whose largest radius is r. That holds
every pair the neighbour search can make (an SPH pair needs ``|x_i - x_j|`` within the
support of one of the two nodes), also between different node lists.

The exchanges are point-to-point between the ranks that send each other rows, and each
rank must refresh the same fields in the same order: a package refreshes the ghosts of a
node list that is ``divided`` even when this rank holds none of them (a rank that skipped
the refresh would leave its peers waiting).

Failures: :func:`agree` (and :func:`agreed` around a block) makes every rank learn of
another's failure at a point they all reach; :func:`fail_together` meets the other ranks after a failed step, on a communicator
of its own, and ends the MPI job after :data:`FAILURE_WAIT_SECONDS` when they cannot know
of it.
"""

import contextlib

import numpy as np

from ..errors import ParallelError
from .base import GHOST_EPOCH, domain_boundary, support_radius

__all__ = ["DistributedBoundary", "agree", "agreed", "domain_boundary", "fail_together"]

_TAG = 7_101


class _Exchange:
    """One node list's sends (rank, rows) and receives (rank, first ghost row, count)."""

    __slots__ = ("count", "first", "masks", "node_list", "recvs", "sends", "sources")

    def __init__(self, node_list, sends, recvs, first, count):
        self.node_list = node_list
        self.sends = sends
        self.recvs = recvs
        self.first = first
        self.count = count
        self.masks = np.zeros(count, dtype=np.int64)
        self.sources = np.full(count, -1, dtype=np.int64)


class DistributedBoundary:
    """Ghosts of the nodes that other MPI ranks own (see the module's description).

    Not a :class:`~spheral.Boundary`: its ghosts have no control nodes on this rank, so it
    fills them through its own methods (the boundary protocol), not a compiled gather plan.
    """

    #: culling would drop rows a peer sends to, and the exchange counts would differ
    allow_ghost_culling = False
    allow_division = True

    def __init__(self, comm):
        self._comm = comm
        # failures agree on a communicator of their own, whose calls match no other
        self._failures = comm.Dup()
        self._sets = {}
        self._physical = ()

    @property
    def comm(self):
        """The communicator of the ranks the problem is divided between."""
        return self._comm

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
        lists = db.node_lists
        rows = [(nl.position.all_values[:nl.num_nodes],
                 extent_factor * support_radius(nl.H.all_values[:nl.num_nodes],
                                                nl.kernel_extent)) for nl in lists]
        cells, grid = _occupied_cells(comm, lists, rows)
        others = comm.allgather(cells)
        sends = {nl.name: [] for nl in lists}
        counts = {nl.name: [0] * size for nl in lists}
        for p, theirs in enumerate(others):
            if p == rank or theirs is None:
                continue
            for nl, (x, R) in zip(lists, rows):
                sel = _within_reach(x, R, theirs, grid)
                if sel.size:
                    sends[nl.name].append((p, sel))
                    counts[nl.name][p] = int(sel.size)
        for nl in lists:
            incoming = comm.alltoall(counts[nl.name])
            n_all = nl.num_nodes
            recvs, first = [], n_all
            for p, c in enumerate(incoming):
                if c:
                    recvs.append((p, first, int(c)))
                    first += int(c)
            nl.set_ghost_count(nl.n_ghost + (first - n_all))
            self._sets[nl.name] = _Exchange(nl, sends[nl.name], recvs, n_all, first - n_all)
        # positions and H; the walls each row images through (the compatible energy's
        # pair split needs it: a pair with a wall ghost of another rank's node takes the
        # split its image pair would on that rank); and the global id of the node each row
        # stands for (ghost_sources)
        masks, roots = self._wall_masks(db)
        for nl in lists:
            ex = self._sets[nl.name]
            column = np.zeros((nl.num_nodes, 2))
            column[:ex.first, 0] = masks[nl.name][:ex.first]
            column[:ex.first, 1] = roots[nl.name][:ex.first]
            if ex.sends or ex.recvs:
                self._exchange_many(ex, [nl.position, nl.H], [column])
            ex.masks = column[ex.first:, 0].astype(np.int64)
            ex.sources = column[ex.first:, 1].astype(np.int64)

    def set_physical_boundaries(self, boundaries):
        """The boundaries applied before this one (the integrators set them at each step),
        whose ghosts this rank sends as rows with the walls they image through."""
        self._physical = tuple(b for b in boundaries if b is not self)

    @property
    def physical_boundaries(self):
        return self._physical

    def ghost_walls(self, node_list):
        """For each ghost received on ``node_list``: the bit mask of the physical
        boundaries (bit k: :attr:`physical_boundaries` [k]) its sending rank made it
        through, 0 for another rank's internal node (or for any row, when the sending
        rank was given no physical boundaries: outside an integrator), -1 where unknown."""
        s = self._sets.get(getattr(node_list, "name", node_list))
        return np.empty(0, dtype=np.int64) if s is None else s.masks.copy()

    def ghost_sources(self, node_list):
        """For each ghost received on ``node_list``: the global id of the internal node it
        stands for (another rank's node, or the node a wall ghost of that rank images),
        -1 where the sending rank did not know it."""
        s = self._sets.get(getattr(node_list, "name", node_list))
        return np.empty(0, dtype=np.int64) if s is None else s.sources.copy()

    def _wall_masks(self, db):
        # the mask of every row now on each node list, as in
        # spheral.physics.hydro._image_pairs.ghost_sets (later boundaries image earlier
        # ghosts); boundaries past the 52nd are not told apart (float-exact masks): -1.
        # And the global id of the internal node each row images (-1 unknown)
        out, roots = {}, {}
        for nl in db.node_lists:
            out[nl.name] = np.zeros(nl.num_nodes, dtype=np.int64)
            r = roots[nl.name] = np.full(nl.num_nodes, -1, dtype=np.int64)
            r[:nl.n_internal] = nl.global_ids
        for bit, b in enumerate(self._physical):
            for nl in db.node_lists:
                if nl not in getattr(b, "node_lists", ()):
                    continue
                m = out[nl.name]
                g = np.asarray(b.ghost_nodes(nl), dtype=np.int64)
                c = np.asarray(b.control_nodes(nl), dtype=np.int64)
                m[g] = -1 if bit >= 52 else np.where(m[c] < 0, -1, m[c] | (1 << bit))
                if c.size == g.size:
                    roots[nl.name][g] = roots[nl.name][c]
        return out, roots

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

    def _exchange_many(self, s, fields, arrays=()):
        # the rows of every field (and of the 2D float arrays over the rows) side by
        # side: one message to and from each peer
        comm = self.comm
        nl = s.node_list
        n = s.first + s.count
        columns = list(arrays)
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


_MAX_CELLS_AWAY = 32          # rows reaching further are sent whatever lies there
_MAX_GRID = 1 << 24            # cells of the grid a peer's occupancy is looked up in


def _occupied_cells(comm, lists, rows):
    """The grid of every rank (one origin and width: the smallest corner of all rows and half
    the smallest median support radius of the internal nodes), and this rank's cells that hold
    internal nodes of some node list with the largest support radius of each (None on a
    rank without nodes)."""
    radii = np.concatenate([R[:nl.n_internal] for nl, (_, R) in zip(lists, rows)])
    xs = [x for x, _ in rows if x.shape[0]]
    dim = lists[0].dim if lists else 1
    corner = np.min([x.min(axis=0) for x in xs], axis=0) if xs else np.full(dim, np.inf)
    local = np.concatenate([[0.5 * float(np.median(radii)) if radii.size else np.inf], corner])
    glob = np.empty_like(local)
    comm.Allreduce(local, glob, op=_min_op())
    width, origin = float(glob[0]), glob[1:]
    if not radii.size:
        return None, (origin, width)
    if not (np.isfinite(width) and width > 0.0):
        raise ParallelError(f"DistributedBoundary: the nodes' support radii give no cell "
                            f"width (smallest median {width!r})")
    x = np.concatenate([x[:nl.n_internal] for nl, (x, _) in zip(lists, rows)])
    keys = np.floor((x - origin) / width).astype(np.int64)
    lo = keys.min(axis=0)
    dims = keys.max(axis=0) - lo + 1
    if np.prod(dims.astype(np.float64)) < 2.0 ** 62:
        flat = np.ravel_multi_index(tuple((keys - lo).T), tuple(dims))
        cells, inverse = np.unique(flat, return_inverse=True)
        cells = np.stack(np.unravel_index(cells, tuple(dims)), axis=1) + lo
    else:                           # a span too wide for one flat index: rows of keys
        cells, inverse = np.unique(keys, axis=0, return_inverse=True)
    reach = np.zeros(cells.shape[0])
    np.maximum.at(reach, inverse.reshape(-1), radii)
    return (cells, reach), (origin, width)


def _within_reach(x, R, theirs, grid):
    """The rows of ``x`` (support radii ``R``) another rank's nodes can pair with, from its
    occupied cells: rows with one of its cells within ``ceil(R / width)`` cells of their
    own (|x_i - x_k| <= R_k), or within ``ceil(r / width)`` cells of a cell whose largest
    radius is r (|x_i - x_k| <= R_i)."""
    from scipy.ndimage import maximum_filter

    cells, reach = theirs
    origin, width = grid
    n = x.shape[0]
    if n == 0:
        return np.empty(0, dtype=np.int64)
    mine = np.floor((x - origin) / width).astype(np.int64)
    m_row = np.ceil(R / width).astype(np.int64)
    m_cell = np.ceil(reach / width).astype(np.int64)
    far = m_row > _MAX_CELLS_AWAY
    pad = int(min(max(m_cell.max(), m_row[~far].max(initial=0)), _MAX_CELLS_AWAY))
    lo = cells.min(axis=0) - pad
    dims = cells.max(axis=0) + pad - lo + 1
    if m_cell.max() > _MAX_CELLS_AWAY or np.prod(dims.astype(np.float64)) > _MAX_GRID:
        return np.arange(n, dtype=np.int64)          # too coarse a grid: send every row
    occupied = np.zeros(tuple(dims), dtype=np.uint8)
    occupied[tuple((cells - lo).T)] = 1
    reached = np.zeros_like(occupied)
    for m in np.unique(m_cell):
        g = np.zeros_like(occupied)
        g[tuple((cells[m_cell == m] - lo).T)] = 1
        reached |= maximum_filter(g, size=2 * int(m) + 1, mode="constant")
    at = mine - lo
    inside = np.all((at >= 0) & (at < dims), axis=1)
    send = far.copy()
    rows = inside.nonzero()[0]
    send[rows] |= reached[tuple(at[rows].T)].astype(bool)
    near, grown = occupied, 0
    for m in np.unique(m_row[rows]):
        # the occupancy grown by m cells, from the last growth (they add up)
        if m > grown:
            near = maximum_filter(near, size=2 * int(m - grown) + 1, mode="constant")
            grown = int(m)
        pick = rows[m_row[rows] == m]
        send[pick] |= near[tuple(at[pick].T)].astype(bool)
    return send.nonzero()[0].astype(np.int64)


#: Seconds a rank that failed waits for the others to fail with it (they do when the
#: failure was agreed: a failed update or dt selection). A failure the others cannot know
#: of (a restart file that one rank cannot write) leaves them waiting in an exchange; past
#: this wait the failing rank ends the whole MPI job with its error instead.
FAILURE_WAIT_SECONDS = 60.0


def fail_together(db, error):
    """On a problem divided between MPI ranks, called by a rank whose step or run failed
    with ``error``, once per failure: returns when every rank has failed too, and ends the
    MPI job with ``error`` after :data:`FAILURE_WAIT_SECONDS` otherwise. A no-op on an
    undivided problem, or when this failure was met already."""
    domain = domain_boundary(db)
    if domain is None or getattr(error, "_spheral_failed_together", False):
        return
    try:
        error._spheral_failed_together = True
    except AttributeError:
        pass
    wait_or_abort(domain._failures, domain._failures.Ibarrier(), error)


@contextlib.contextmanager
def agreed(comm, other):
    """Run the block so that every rank learns of another's failure in it (:func:`agree`
    at its end, a collective call); with ``comm`` None (an undivided problem) the block
    runs as it is."""
    if comm is None:
        yield
        return
    error = None
    try:
        yield
    except Exception as exc:
        error = exc
    agree(comm, error, other)


def agree(comm, error, other):
    """Every rank learns of another's failure at a point all ranks reach: a collective
    call. Returns when no rank failed; raises ``error`` on a rank that failed, and
    ``other(rank, what)`` on the others (``what``: the first failed rank's error, as
    text)."""
    said = comm.allgather(None if error is None else f"{type(error).__name__}: {error}")
    if error is not None:
        raise error
    for rank, what in enumerate(said):
        if what is not None:
            raise other(rank, what)


def wait_or_abort(comm, request, error):
    """Wait for ``request``; after :data:`FAILURE_WAIT_SECONDS` end the MPI job, saying
    ``error``."""
    import sys
    import time

    deadline = time.perf_counter() + FAILURE_WAIT_SECONDS
    while not request.Test():
        if time.perf_counter() > deadline:
            sys.stderr.write(
                f"spheral: MPI rank {comm.Get_rank()} failed ({type(error).__name__}: "
                f"{error}) while the other ranks did not reach the point where they learn of "
                f"it within {FAILURE_WAIT_SECONDS:g} s (they wait in an exchange); ending the "
                "MPI job\n")
            sys.stderr.flush()
            comm.Abort(1)
        time.sleep(1e-4)


def _min_op():
    from mpi4py import MPI
    return MPI.MIN


def _waitall(reqs):
    if not reqs:
        return
    from mpi4py import MPI
    MPI.Request.Waitall(reqs)



