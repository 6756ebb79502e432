"""ConnectivityMap: the neighbours of every node of a DataBase, and its unique pair list.

Flat numbering
--------------
Every node of the DataBase has a flat index: node lists in DataBase order, each node list's
internal nodes followed by its ghost nodes. ``cm.offsets[k]`` is the first flat index of
node list ``k`` (``cm.offsets[-1]`` the total), so node ``i`` of list ``k`` is
``cm.offsets[k] + i`` and is a ghost when ``i >= cm.n_internal_per_list[k]``.

Pairs
-----
``cm.pairs()`` holds each interacting pair once, sorted by (i, j) in flat numbering: ``i``
is internal, ``j`` internal (``j > i``) or a ghost. With ``ghost=True`` ghost-ghost pairs
are included as well (``i < j``, both ghosts), after which ghosts have full neighbour lists.
"""

import numpy as np

from ..errors import NeighborError
from .search import FlatNodes, find_pairs, morton_order, pairs_to_csr

__all__ = ["ConnectivityMap"]


class ConnectivityMap:
    """Neighbour lists and unique pair list of every node of a DataBase.

    Build with :meth:`build` (normally through ``db.update_connectivity_map``).

    Attributes
    ----------
    ghost, overlap : bool
        Whether ghost and overlap connectivity were built.
    intersection_connectivity : bool
        Whether :meth:`intersection` queries are available.
    options : tuple of bool
        ``(ghost, overlap, intersection)`` as passed to :meth:`build`.
    offsets : ndarray of int64, shape (n_lists + 1,)
        First flat index of each node list; ``offsets[-1]`` is the number of nodes.
    n_internal_per_list, n_ghost_per_list : ndarray of int64, shape (n_lists,)
    node_list_names : tuple of str
    num_pairs : int
        Number of pairs in :meth:`pairs`.
    overlap_map : ConnectivityMap or None
        With ``overlap=True``: the connectivity under doubled kernel extents (ghost
        neighbour lists included); nodes whose kernels may overlap without being neighbours
        are neighbours there. ``None`` otherwise.
    stats : dict
        Search statistics: grid levels, cells, candidate tests, cell tables (``dense_cells``,
        ``box_levels``, ``hashed_levels``), cell lookups with the table entries they read
        (``lookups``, ``table_reads``, ``probes``), phase times (wall seconds) and the threads
        the search ran on; see
        ``spheral._kernels._neighbors.find_pairs``.

    Notes
    -----
    Nodes i != j interact when :math:`|H_i r_{ij}| \\le \\eta_i` or
    :math:`|H_j r_{ij}| \\le \\eta_j` (gather or scatter), with :math:`\\eta_k` the kernel
    extent of the node's list and ``H`` the inverse smoothing tensor (Spheral,
    ``ConnectivityMap::computeConnectivity``). The search is a multi-level sorted-cell grid
    (see ``spheral/_kernels/_neighbors.pyx``): linear in N for any spread of h.

    Examples
    --------
    >>> cm = db.update_connectivity_map()                     # doctest: +SKIP
    >>> i, j = cm.pairs()                                      # doctest: +SKIP
    >>> gas_nbrs, dust_nbrs = cm.neighbors(0, 17)              # doctest: +SKIP
    """

    def __init__(self, flat, pi, pj, row_ptr, info, ghost=False, overlap=False,
                 intersection=False, ghost_ghost_computed=None, node_lists=()):
        self._flat = flat
        self.ghost = bool(ghost)
        self.overlap = bool(overlap)
        self.intersection_connectivity = bool(intersection)
        self.offsets = flat.offsets
        self.n_internal_per_list = flat.n_internal
        self.n_ghost_per_list = flat.n_ghost
        self.node_list_names = flat.names
        self.dim = flat.dim
        self.stats = info
        self._node_lists = tuple(node_lists)
        self._gg = self.ghost if ghost_ghost_computed is None else bool(ghost_ghost_computed)
        self._pi_all, self._pj_all, self._row_ptr = pi, pj, row_ptr
        self._pairs = None
        self._pair_arrays = None
        self._csr = None
        self._order = None
        self._is_ghost = None
        self.overlap_map = None

    # -- construction ---------------------------------------------------------------------
    @classmethod
    def build(cls, db, ghost=False, overlap=False, intersection=False):
        """Search the neighbours of every node of ``db``.

        Parameters
        ----------
        db : DataBase
            Node lists with current ``position``, ``H`` (inverse smoothing tensor) and
            ``kernel_extent``; ghosts must already be in place.
        ghost : bool
            Also compute ghost nodes' neighbour lists, and include ghost-ghost pairs.
        overlap : bool
            Also build :attr:`overlap_map` with doubled kernel extents.
        intersection : bool
            Allow :meth:`intersection` queries; ghosts' neighbour lists are computed so
            that intersections involving ghosts are complete (the pair list is unchanged).

        Returns
        -------
        ConnectivityMap

        Raises
        ------
        NeighborError
            On non-finite positions or singular H (naming node list and node), or an empty
            DataBase.
        """
        flat = FlatNodes.from_database(db)
        gg = bool(ghost or intersection)
        pi, pj, ptr, info = find_pairs(flat, ghost_pairs=gg)
        cm = cls(flat, pi, pj, ptr, info, ghost=ghost, overlap=overlap, intersection=intersection,
                 ghost_ghost_computed=gg, node_lists=db.node_lists)
        if overlap:
            oflat = FlatNodes.from_database(db, extent_factor=2.0)
            opi, opj, optr, oinfo = find_pairs(oflat, ghost_pairs=True)
            cm.overlap_map = cls(oflat, opi, opj, optr, oinfo, ghost=True, node_lists=db.node_lists)
        return cm

    def culled(self, db, keep):
        """This map after the nodes where ``keep`` is False were removed from ``db``.

        ``keep`` is a boolean array over this map's flat numbering; ``db`` must already
        hold exactly the kept nodes, in their old order (as :func:`spheral.boundaries.
        cull_ghost_nodes` leaves it). Only ghosts that are in no pair can go, and only from a
        map without ghost-ghost pairs or an overlap map: then renumbering the pairs keeps
        them sorted and oriented, and the result equals a new search of ``db``
        (:meth:`build` with the same options) without the search.

        Raises
        ------
        NeighborError
            If ``keep`` does not cover this map's nodes, drops an internal node or a node in
            some pair, ``db`` does not hold the kept nodes, or the map has ghost-ghost pairs
            or an overlap map.
        """
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (self.num_nodes,):
            raise NeighborError(f"ConnectivityMap.culled: 'keep' must have {self.num_nodes} "
                                f"entries (the map's nodes), got shape {keep.shape}")
        if self._gg or self.overlap_map is not None:
            raise NeighborError("ConnectivityMap.culled: a map with ghost-ghost pairs or an "
                                "overlap map cannot be culled; build a new one")
        if not keep[~self.is_ghost].all():
            raise NeighborError("ConnectivityMap.culled: only ghost nodes can be removed")
        kept = np.flatnonzero(keep)
        new_index = np.full(self.num_nodes, -1, dtype=np.int64)
        new_index[kept] = np.arange(kept.size, dtype=np.int64)
        pi = self._pi_all
        pj = np.take(new_index, self._pj_all)
        if pj.size and pj.min() < 0:
            raise NeighborError("ConnectivityMap.culled: a removed node is in a pair")
        flat = FlatNodes.from_database(db)
        counts = [int(np.count_nonzero(keep[self.offsets[k]:self.offsets[k + 1]]))
                  for k in range(self.num_node_lists)]
        if (flat.names != self.node_list_names or list(np.diff(flat.offsets)) != counts
                or not np.array_equal(flat.n_internal, self.n_internal_per_list)):
            raise NeighborError(
                "ConnectivityMap.culled: the DataBase does not hold the kept nodes of this map "
                f"(node lists {list(flat.names)} with {list(np.diff(flat.offsets))} nodes, "
                f"expected {list(self.node_list_names)} with {counts})")
        # i is internal, and internal nodes move only when an earlier list loses ghosts
        if self.num_node_lists > 1:
            pi = np.take(new_index, pi)
        # the renumbering is increasing on the kept nodes, so (i, j) order and the
        # orientation of every pair carry over; removed rows are empty
        row_ptr = np.append(self._row_ptr[kept], self._row_ptr[-1]).astype(np.int64)
        return type(self)(flat, pi, pj, row_ptr, dict(self.stats),
                          ghost=self.ghost, overlap=self.overlap,
                          intersection=self.intersection_connectivity,
                          ghost_ghost_computed=self._gg, node_lists=db.node_lists)

    # -- sizes and indexing ---------------------------------------------------------------
    @property
    def num_node_lists(self):
        return len(self.node_list_names)

    @property
    def num_nodes(self):
        """Total nodes (internal and ghost) in the flat numbering."""
        return int(self.offsets[-1])

    @property
    def num_pairs(self):
        return int(self.pairs()[0].shape[0])

    @property
    def is_ghost(self):
        """Boolean array over flat indices: True for ghost nodes."""
        if self._is_ghost is None:
            g = np.zeros(self.num_nodes, dtype=bool)
            for k in range(self.num_node_lists):
                g[self.offsets[k] + self.n_internal_per_list[k]: self.offsets[k + 1]] = True
            self._is_ghost = g
        return self._is_ghost

    def list_index(self, node_list):
        """Index of a node list given as index, NodeList or name."""
        if isinstance(node_list, (int, np.integer)) and not isinstance(node_list, bool):
            k = int(node_list)
            if 0 <= k < self.num_node_lists:
                return k
        else:
            name = getattr(node_list, "name", node_list)
            if name in self.node_list_names:
                return self.node_list_names.index(name)
        raise NeighborError(
            f"node list {getattr(node_list, 'name', node_list)!r} is not in this ConnectivityMap; "
            f"it has {list(self.node_list_names)}")

    def flat_index(self, i_list, i_node):
        """Flat index of node ``i_node`` of node list ``i_list``."""
        k = self.list_index(i_list)
        n = int(self.offsets[k + 1] - self.offsets[k])
        i = int(i_node)
        if not 0 <= i < n:
            raise NeighborError(
                f"node {i_node} is out of range for node list {self.node_list_names[k]!r} "
                f"({n} nodes including ghosts)")
        return int(self.offsets[k]) + i

    def split(self, flat):
        """``(list, node)`` int64 arrays for flat indices."""
        flat = np.asarray(flat, dtype=np.int64)
        k = np.searchsorted(self.offsets, flat, side="right") - 1
        return k.astype(np.int64), flat - self.offsets[k]

    # -- pairs ----------------------------------------------------------------------------
    def pairs(self):
        """The unique interacting pairs in flat numbering.

        Returns
        -------
        i, j : ndarray of int64, C-contiguous
            Sorted by (i, j). ``i`` is internal and ``j`` internal (``j > i``) or ghost;
            only when built with ``ghost=True`` also ghost-ghost pairs (``i < j``).
        """
        if self._pairs is None:
            if self._gg and not self.ghost:
                keep = ~(self.is_ghost[self._pi_all] & self.is_ghost[self._pj_all])
                self._pairs = (np.ascontiguousarray(self._pi_all[keep]),
                               np.ascontiguousarray(self._pj_all[keep]))
            else:
                self._pairs = (self._pi_all, self._pj_all)
        return self._pairs

    def pair_arrays(self):
        """The pairs of :meth:`pairs` as ``(i_list, i_node, j_list, j_node)`` int64 arrays."""
        if self._pair_arrays is None:
            i, j = self.pairs()
            il, inode = self.split(i)
            jl, jnode = self.split(j)
            self._pair_arrays = (il, inode, jl, jnode)
        return self._pair_arrays

    @property
    def pair_row_ptr(self):
        """``row_ptr[f]:row_ptr[f+1]`` slices the pairs of :meth:`pairs` whose ``i`` is ``f``."""
        if self._gg and not self.ghost:
            i, _ = self.pairs()
            return np.searchsorted(i, np.arange(self.num_nodes + 1), side="left").astype(np.int64)
        return self._row_ptr

    # -- neighbour lists ------------------------------------------------------------------
    def _rows_on(self):
        if self._gg:
            return np.ones(self.num_nodes, dtype=np.uint8)
        return (~self.is_ghost).astype(np.uint8)

    def _build_csr(self):
        if self._csr is None:
            self._csr = pairs_to_csr(self._pi_all, self._pj_all, self.num_nodes, self._rows_on())
        return self._csr

    @property
    def indptr(self):
        """CSR row pointer (int64, num_nodes + 1) over flat indices.

        Rows of ghost nodes are empty unless ghost neighbour lists were computed
        (``ghost=True`` or ``intersection=True``).
        """
        return self._build_csr()[0]

    @property
    def indices(self):
        """CSR neighbour indices (int64, flat numbering), each row ascending, self excluded."""
        return self._build_csr()[1]

    def _check_row(self, f, k, i):
        if not self._gg and self.is_ghost[f]:
            raise NeighborError(
                f"neighbours of ghost node {i} of node list {self.node_list_names[k]!r} were not "
                "computed; build the map with ghost=True")

    def neighbors(self, i_list, i_node):
        """Neighbours of one node, one array of node-local indices per node list.

        Parameters
        ----------
        i_list : int, NodeList or str
        i_node : int
            Node index within its node list (ghosts need ghost neighbour lists).

        Returns
        -------
        list of ndarray of int64
            ``result[k]`` holds the neighbours in node list ``k``, ascending.

        Raises
        ------
        NeighborError
            For an unknown node list, an index out of range, or a ghost whose neighbours
            were not computed.
        """
        f = self.flat_index(i_list, i_node)
        k = self.list_index(i_list)
        self._check_row(f, k, i_node)
        indptr, indices = self._build_csr()
        row = indices[indptr[f]:indptr[f + 1]]
        cuts = np.searchsorted(row, self.offsets)
        return [row[cuts[m]:cuts[m + 1]] - self.offsets[m] for m in range(self.num_node_lists)]

    def num_neighbors(self, i_list, i_node):
        """Number of neighbours (over all node lists) of one node."""
        f = self.flat_index(i_list, i_node)
        self._check_row(f, self.list_index(i_list), i_node)
        indptr = self._build_csr()[0]
        return int(indptr[f + 1] - indptr[f])

    def neighbor_counts(self):
        """Neighbour count of every node (int64 over flat indices; 0 for rows not computed)."""
        return np.diff(self._build_csr()[0])

    def intersection(self, i_list, i_node, j_list, j_node):
        """Common neighbours of two nodes, plus the two nodes themselves.

        Follows Spheral's ``ConnectivityMap::connectivityIntersectionForNodes``: the result
        is, per node list, the sorted node-local indices of every k that is a neighbour of
        both i and j, with i and j added to their own lists. Ghost nodes have complete
        neighbour lists in a map built with ``intersection=True``.

        Raises
        ------
        NeighborError
            If the map was built without ``intersection=True`` (or ``ghost=True``).
        """
        if not (self.intersection_connectivity or self.ghost):
            raise NeighborError(
                "intersection connectivity was not built; a package needing it must declare "
                "it so that the map is built with intersection=True")
        fi = self.flat_index(i_list, i_node)
        fj = self.flat_index(j_list, j_node)
        indptr, indices = self._build_csr()
        ri = indices[indptr[fi]:indptr[fi + 1]]
        rj = indices[indptr[fj]:indptr[fj + 1]]
        common = np.union1d(np.intersect1d(ri, rj, assume_unique=True), [fi, fj])
        cuts = np.searchsorted(common, self.offsets)
        return [common[cuts[m]:cuts[m + 1]] - self.offsets[m] for m in range(self.num_node_lists)]

    def overlap_neighbors(self, i_list, i_node):
        """Neighbours of one node under doubled extents (needs ``overlap=True``)."""
        if self.overlap_map is None:
            raise NeighborError(
                "overlap connectivity was not built; a package needing it must declare it so "
                "that the map is built with overlap=True")
        return self.overlap_map.neighbors(i_list, i_node)

    # -- ordering -------------------------------------------------------------------------
    @property
    def order(self):
        """Morton (Z-order) ordering of the internal nodes of each node list.

        A list with one int64 permutation per node list; the curve spans the bounding box of
        all internal nodes, so the orders of different lists are consistent. Reordering a
        node list by it puts spatial neighbours next to each other in memory.
        """
        if self._order is None:
            x = self._flat.x
            internal = ~self.is_ghost
            if not internal.any():
                self._order = [np.empty(0, np.int64) for _ in self.node_list_names]
            else:
                lo = x[internal].min(axis=0)
                hi = x[internal].max(axis=0)
                self._order = [
                    morton_order(x[self.offsets[k]:self.offsets[k] + self.n_internal_per_list[k]],
                                 lo, hi)
                    for k in range(self.num_node_lists)]
        return self._order

    @property
    def options(self):
        return (self.ghost, self.overlap, self.intersection_connectivity)

    def __repr__(self):
        opts = [o for o, on in zip(("ghost", "overlap", "intersection"), self.options) if on]
        return (f"ConnectivityMap(node_lists={list(self.node_list_names)}, nodes={self.num_nodes}, "
                f"pairs={self.num_pairs}, options={opts})")
