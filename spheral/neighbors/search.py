"""Validation and dispatch for the Cython neighbour search (``spheral._kernels._neighbors``).

The search works on one flat node numbering over a DataBase: node lists in DataBase order,
each node list's internal nodes followed by its ghost nodes. This module gathers positions,
H tensors and kernel extents into that layout, calls the kernel once, and turns kernel error
codes into :class:`~spheral.errors.NeighborError` naming the node list and node at fault.
"""

import numpy as np

from .. import threads
from ..errors import NeighborError
from .._kernels import _neighbors as _kn
from .._kernels import _neighbors_csr as _kcsr

__all__ = ["neighbor_pairs", "morton_order"]

# error codes of _neighbors.find_pairs
_ERR_POSITION, _ERR_H, _ERR_MEMORY, _ERR_TOO_MANY = 1, 2, 3, 4


class FlatNodes:
    """Positions, H and extents of every node of a DataBase in flat numbering.

    Attributes
    ----------
    x : ndarray, shape (N, dim)
    H : ndarray, shape (N, dim*dim)
    offsets : ndarray of int64, shape (n_lists + 1,)
        First flat index of each node list; the last entry is N.
    n_internal, n_ghost : ndarray of int64, shape (n_lists,)
    extent : ndarray of float64, shape (n_lists,)
        Kernel extent of each node list (times the requested factor).
    names : tuple of str
    """

    __slots__ = ("x", "H", "offsets", "n_internal", "n_ghost", "extent", "names", "dim")

    def __init__(self, x, H, offsets, n_internal, n_ghost, extent, names, dim):
        self.x, self.H, self.offsets = x, H, offsets
        self.n_internal, self.n_ghost, self.extent = n_internal, n_ghost, extent
        self.names, self.dim = names, dim

    @property
    def num_nodes(self):
        return int(self.offsets[-1])

    def locate(self, flat):
        """(node-list index, local index) of a flat index."""
        k = int(np.searchsorted(self.offsets, flat, side="right") - 1)
        return k, int(flat - self.offsets[k])

    def describe(self, flat):
        k, i = self.locate(flat)
        kind = "internal" if i < self.n_internal[k] else "ghost"
        return f"node {i} ({kind}) of node list {self.names[k]!r}"

    @classmethod
    def from_database(cls, db, extent_factor=1.0):
        lists = db.node_lists
        if not lists:
            raise NeighborError("cannot build connectivity: the DataBase has no node lists")
        dim = lists[0].dim
        xs, Hs, ext = [], [], []
        offsets = np.zeros(len(lists) + 1, dtype=np.int64)
        n_int = np.empty(len(lists), dtype=np.int64)
        n_gh = np.empty(len(lists), dtype=np.int64)
        for k, nl in enumerate(lists):
            x = nl.position.all_values
            H = nl.H.all_values
            n = nl.num_nodes
            if x.shape != (n, dim) or H.shape != (n, dim, dim):
                raise NeighborError(
                    f"node list {nl.name!r}: position {x.shape} and H {H.shape} do not match "
                    f"{n} nodes in {dim}D; expected ({n}, {dim}) and ({n}, {dim}, {dim})"
                )
            e = float(nl.kernel_extent) * float(extent_factor)
            if not np.isfinite(e) or e <= 0.0:
                raise NeighborError(f"node list {nl.name!r}: kernel_extent must be positive, got {e}")
            xs.append(x)
            Hs.append(H.reshape(n, dim * dim))
            ext.append(e)
            offsets[k + 1] = offsets[k] + n
            n_int[k] = nl.n_internal
            n_gh[k] = nl.n_ghost
        if len(lists) == 1:
            x, H = xs[0], Hs[0]
        else:
            x, H = np.concatenate(xs), np.concatenate(Hs)
        x = np.ascontiguousarray(x, dtype=np.float64)
        H = np.ascontiguousarray(H, dtype=np.float64)
        return cls(x, H, offsets, n_int, n_gh, np.asarray(ext, dtype=np.float64),
                   tuple(nl.name for nl in lists), dim)


def find_pairs(flat, ghost_pairs=False):
    """Run the kernel on :class:`FlatNodes`; return ``(i, j, row_ptr, info)``.

    Pairs are unique, sorted by (i, j) in flat numbering; ``i`` is the internal node of an
    internal-ghost pair and otherwise the smaller index. Ghost-ghost pairs only when
    ``ghost_pairs``. ``row_ptr[f]:row_ptr[f+1]`` indexes the pairs whose ``i`` is ``f``.
    The search runs on up to :func:`spheral.threads.get_num_threads` threads, one per
    :data:`~spheral.threads.PAIRS_PER_THREAD` estimated pairs, with the same result on any
    count.
    """
    err, where, pi, pj, ptr, info = _kn.find_pairs(
        flat.x, flat.H, flat.offsets, flat.n_internal, flat.extent, bool(ghost_pairs),
        threads.get_num_threads(), threads.PAIRS_PER_THREAD)
    if err == 0:
        return pi, pj, ptr, info
    if err == _ERR_POSITION:
        raise NeighborError(
            f"non-finite position {flat.x[where].tolist()} at {flat.describe(where)}; "
            "positions must be finite to build connectivity")
    if err == _ERR_H:
        d = flat.dim
        raise NeighborError(
            f"unusable H {flat.H[where].reshape(d, d).tolist()} at {flat.describe(where)}: "
            "H (the inverse smoothing tensor) must be finite and non-singular")
    if err == _ERR_MEMORY:
        raise NeighborError(f"out of memory building the pair list of {flat.num_nodes} nodes")
    if err == _ERR_TOO_MANY:
        raise NeighborError(f"{flat.num_nodes} nodes exceed the search limit of 2**31 - 1")
    raise NeighborError(f"neighbour search failed with code {err}")  # pragma: no cover


def pairs_to_csr(pi, pj, n_nodes, row_on):
    """Symmetric CSR ``(indptr, indices)`` of sorted pairs; rows where ``row_on`` is 0 empty."""
    return _kcsr.pairs_to_csr(pi, pj, int(n_nodes), np.ascontiguousarray(row_on, dtype=np.uint8))


def _as_points(positions, what="positions"):
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[1] not in (1, 2, 3):
        raise NeighborError(f"{what} must have shape (n, dim) with dim 1, 2 or 3, got {x.shape}")
    return np.ascontiguousarray(x)


def neighbor_pairs(positions, H=None, *, h=None, kernel_extent=2.0):
    """Interacting pairs of a point set under Spheral's gather-scatter criterion.

    Parameters
    ----------
    positions : array_like, shape (n, dim)
        Point coordinates, dim 1, 2 or 3.
    H : array_like, shape (n, dim, dim), optional
        Inverse smoothing tensor of every point (symmetric positive definite).
    h : float or array_like of shape (n,), optional
        Isotropic smoothing lengths, used when ``H`` is not given (``H = I / h``).
    kernel_extent : float, optional
        Kernel support in units of h (default 2).

    Returns
    -------
    i, j : ndarray of int64
        Each interacting pair once with ``i < j``, sorted by (i, j).

    Raises
    ------
    NeighborError
        On bad shapes, non-finite positions, singular H, or non-positive h or extent.

    Notes
    -----
    Points i != j interact when :math:`|H_i r_{ij}| \\le \\eta` or
    :math:`|H_j r_{ij}| \\le \\eta`, with :math:`\\eta` the kernel extent
    (Spheral, ``ConnectivityMap::computeConnectivity``).

    Examples
    --------
    >>> import numpy as np
    >>> from spheral.neighbors import neighbor_pairs
    >>> i, j = neighbor_pairs(np.array([[0.0], [1.0], [5.0]]), h=1.0)
    >>> i.tolist(), j.tolist()
    ([0], [1])
    """
    x = _as_points(positions)
    n, dim = x.shape
    if H is None:
        if h is None:
            raise NeighborError("neighbor_pairs: give H (n, dim, dim) or h (scalar or (n,))")
        hv = np.broadcast_to(np.asarray(h, dtype=np.float64), (n,))
        if not np.all(np.isfinite(hv)) or np.any(hv <= 0.0):
            raise NeighborError("neighbor_pairs: h must be positive and finite everywhere")
        Hm = np.zeros((n, dim, dim))
        for d in range(dim):
            Hm[:, d, d] = 1.0 / hv
    else:
        Hm = np.asarray(H, dtype=np.float64)
        if Hm.shape != (n, dim, dim):
            raise NeighborError(f"neighbor_pairs: H must have shape {(n, dim, dim)}, got {Hm.shape}")
    ext = float(kernel_extent)
    if not np.isfinite(ext) or ext <= 0.0:
        raise NeighborError(f"neighbor_pairs: kernel_extent must be positive, got {kernel_extent!r}")
    flat = FlatNodes(x, np.ascontiguousarray(Hm.reshape(n, dim * dim)),
                     np.array([0, n], dtype=np.int64), np.array([n], dtype=np.int64),
                     np.array([0], dtype=np.int64), np.array([ext]), ("points",), dim)
    pi, pj, _, _ = find_pairs(flat)
    return pi, pj


def morton_order(positions, lower=None, upper=None):
    """Permutation that orders points along a Morton (Z-order) space-filling curve.

    Reordering nodes by it (``x[order]``) makes nearby nodes nearby in memory, so pair loops
    over a ConnectivityMap stream memory. The curve is taken over the box ``[lower, upper]``
    (default: the bounding box of the points) with 2^21 (3D), 2^31 (2D) or 2^62 (1D) cells
    per axis; points in one finest cell keep their input order.

    Parameters
    ----------
    positions : array_like, shape (n, dim)
    lower, upper : array_like, shape (dim,), optional

    Returns
    -------
    order : ndarray of int64, shape (n,)

    Raises
    ------
    NeighborError
        If a coordinate is not finite or the shapes are wrong.
    """
    x = _as_points(positions)
    dim = x.shape[1]
    if x.shape[0] == 0:
        return np.empty(0, dtype=np.int64)
    lo = np.asarray(x.min(axis=0) if lower is None else lower, dtype=np.float64).reshape(-1)
    hi = np.asarray(x.max(axis=0) if upper is None else upper, dtype=np.float64).reshape(-1)
    if lo.shape != (dim,) or hi.shape != (dim,):
        raise NeighborError(f"morton_order: lower/upper must have shape ({dim},)")
    err, where, order = _kn.morton_argsort(x, np.ascontiguousarray(lo), np.ascontiguousarray(hi))
    if err:
        raise NeighborError(f"morton_order: non-finite position {x[where].tolist()} at row {where}")
    return order


def release_workspace():
    """Free the scratch memory the search keeps between calls (regrown on demand).

    That is the sorted node records, cell tables, neighbourhoods and pair buckets of
    ``_neighbors``, and the memory pool behind the pair arrays it returns (arrays still
    referenced are not affected).
    """
    _kn.release_workspace()
