# Kernel support radii of nodes for the boundaries' ghost bands.
#
# R_i = extent / sigma_min(H_i) bounds every point node i's kernel reaches. For an isotropic
# H = d I the smallest singular value is |d|; isotropic_radii() forms R for those rows in one
# pass and flags the others, whose smallest singular value the caller takes from an SVD.

from libc.math cimport fabs, isfinite
from libc.stdint cimport uint8_t


def isotropic_radii(const double[:, ::1] H, double extent, double[::1] R, uint8_t[::1] aniso):
    """``R[i] = extent / |H[i, 0]|`` where row i of the flattened ``H`` is d I (d finite).

    Parameters
    ----------
    H : float64 array (n, dim * dim)
        Flattened inverse smoothing tensors.
    extent : float
        Kernel extent in units of h.
    R : float64 array (n,)
        Output radii (left unset on the anisotropic rows; inf where d is 0).
    aniso : uint8 array (n,)
        Output: 1 on the rows that are not a finite multiple of the identity.

    Returns
    -------
    int
        The number of anisotropic rows.
    """
    cdef Py_ssize_t n = H.shape[0], m = H.shape[1], i, dim = 1, count = 0
    cdef double d
    cdef bint iso
    if R.shape[0] != n or aniso.shape[0] != n:
        raise ValueError("R and aniso must have one entry per row of H")
    if m == 4:
        dim = 2
    elif m == 9:
        dim = 3
    elif m != 1:
        raise ValueError("H must have 1, 4 or 9 columns (dim * dim, dim 1 to 3)")
    with nogil:
        for i in range(n):
            d = H[i, 0]
            if dim == 1:
                iso = isfinite(d)
            elif dim == 2:
                iso = isfinite(d) and H[i, 1] == 0.0 and H[i, 2] == 0.0 and H[i, 3] == d
            else:
                iso = (isfinite(d) and H[i, 1] == 0.0 and H[i, 2] == 0.0 and H[i, 3] == 0.0
                       and H[i, 4] == d and H[i, 5] == 0.0 and H[i, 6] == 0.0
                       and H[i, 7] == 0.0 and H[i, 8] == d)
            if iso:
                aniso[i] = 0
                R[i] = extent / fabs(d)
            else:
                aniso[i] = 1
                count += 1
    return count


# The planar boundaries' control nodes (ReflectingBoundary, PeriodicBoundary): the signed
# distance of every node to a plane, the band of the nodes whose support crosses it, and
# the nodes inside that band, in two passes instead of a dozen array operations. The
# distance is 0 + sum_k (x_k - p_k) n_k, first axis first, as the compiled ghost refresh
# mirrors positions: numpy's product gives the same bits for planes along an axis (a zero
# product too: +0.0 + -0.0 is +0.0), which are the planes the boundaries pass here.

import numpy as np


def plane_band(const double[:, ::1] x, const double[::1] R, const double[::1] point,
               const double[::1] normal, double[::1] d):
    """Fill ``d`` with the signed distances of the rows of ``x`` to the plane; return the
    largest ``R[i]`` over the rows with ``|d[i]| < R[i]`` (0.0 when there is none)."""
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], i, k
    cdef double s, best = 0.0
    cdef bint any_ = False
    if R.shape[0] != n or d.shape[0] != n or point.shape[0] != dim or normal.shape[0] != dim:
        raise ValueError("plane_band: sizes of x, R, d, point and normal do not agree")
    with nogil:
        for i in range(n):
            s = 0.0
            for k in range(dim):
                s = s + (x[i, k] - point[k]) * normal[k]
            d[i] = s
            if fabs(s) < R[i]:
                if not any_ or R[i] > best:
                    best = R[i]
                any_ = True
    return best


def plane_controls(const double[::1] d, double rmax):
    """The rows with ``0 <= d[i] <= rmax``, ascending (int64)."""
    cdef Py_ssize_t n = d.shape[0], i, count = 0
    out = np.empty(n, dtype=np.int64)
    cdef long long[::1] o = out
    with nogil:
        for i in range(n):
            if d[i] >= 0.0 and d[i] <= rmax:
                o[count] = i
                count += 1
    return out[:count]


cdef inline double _distance(const double[:, ::1] x, Py_ssize_t i, const double[::1] p,
                             const double[::1] nrm, Py_ssize_t dim) noexcept nogil:
    cdef double s = 0.0
    cdef Py_ssize_t k
    for k in range(dim):
        s = s + (x[i, k] - p[k]) * nrm[k]
    return s


def plane_distances(const double[:, ::1] x, const double[::1] point,
                    const double[::1] normal):
    """The signed distances of the rows of ``x`` to the plane (float64, one per row)."""
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], i
    if point.shape[0] != dim or normal.shape[0] != dim:
        raise ValueError("plane_distances: point and normal must have one entry per column")
    out = np.empty(n)
    cdef double[::1] d = out
    with nogil:
        for i in range(n):
            d[i] = _distance(x, i, point, normal, dim)
    return out


def plane_behind(const double[:, ::1] x, const double[::1] point, const double[::1] normal):
    """The rows of ``x`` on the far side of the plane (signed distance < 0), ascending."""
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], i, count = 0
    if point.shape[0] != dim or normal.shape[0] != dim:
        raise ValueError("plane_behind: point and normal must have one entry per column")
    out = np.empty(n, dtype=np.int64)
    cdef long long[::1] o = out
    with nogil:
        for i in range(n):
            if _distance(x, i, point, normal, dim) < 0.0:
                o[count] = i
                count += 1
    return out[:count]


def plane_mirror(const double[:, ::1] x, const double[::1] point, const double[::1] normal):
    """The mirror images of the rows of ``x`` through the plane, ``x - (2 d) n``."""
    cdef Py_ssize_t n = x.shape[0], dim = x.shape[1], i, k
    cdef double t
    if point.shape[0] != dim or normal.shape[0] != dim:
        raise ValueError("plane_mirror: point and normal must have one entry per column")
    out = np.empty((n, dim))
    cdef double[:, ::1] y = out
    with nogil:
        for i in range(n):
            t = 2.0 * _distance(x, i, point, normal, dim)
            for k in range(dim):
                y[i, k] = x[i, k] - t * normal[k]
    return out
