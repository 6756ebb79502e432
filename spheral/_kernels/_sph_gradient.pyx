# The linearly corrected SPH velocity gradient of a state, as one pair pass and one node
# pass: the viscosity's start-up gradient (ArtificialViscosity.initialize_gradient), which
# the limiter and the Balsara switch read before the first derivative evaluation.
#
# Layout as described in _sph.pyx (flat arrays over the DataBase's fluid nodes, pairs
# (i, j) once each, tensors (N, D*D) row-major). With r = x_i - x_j, v_ij = v_i - v_j and
# each node's own smoothing scale (the gather form),
#
#   grad W_i = w'(|H_i r|) det H_i / |H_i r| * H_i H_i r           (gradient in x_i)
#   grad W_j = w'(|H_j r|) det H_j / |H_j r| * H_j H_j (-r)        (gradient in x_j)
#   (DvDx)_i -= m_j v_ij (x) grad W_i     (DvDx)_j += m_i v_ij (x) grad W_j
#   M_i      -= m_j r (x) grad W_i         M_j      += m_i r (x) grad W_j
#
# (a zero distance contributes nothing), and then per node
#
#   out_i = DvDx_i M_i^-1   where |det M_i| > det_tol and node i has more than
#                           min_neighbors neighbours,
#   out_i = DvDx_i / rho_i  otherwise.
#
# Pairs are handled in blocks: H r of both nodes, then the kernel for the block
# (_sph_kernel.kernel_eval_block), then the sums. The node pass covers every node, ghosts
# included; the values of ghost nodes are meaningless (their pairs are incomplete) and
# the Python layer keeps the internal ones. tests/physics/test_sph_sums.py holds this to
# its numpy reference (tests/physics/_sph_reference.py).

from libc.stdint cimport int64_t
from libc.stdlib cimport malloc, free
from libc.string cimport memset

from spheral._kernels._sph_common cimport (
    Dim, _D1, _D2, _D3, _BLOCK, _det, _inverse, _matvec, _pair_geometry, _times, _check_pairs,
    _check_rows)
from spheral._kernels._sph_kernel cimport kernel_eval_block


cdef void _gradient_pairs(const Dim* tag, Py_ssize_t npairs, const int64_t* pi,
                          const int64_t* pj, int kind, double norm, const double* x,
                          const double* v, const double* H, const double* m,
                          const double* det, double* DvDx, double* M,
                          double* nneigh) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t k0 = 0, nb, p, k
    cdef int64_t i, j
    cdef int a, b
    cdef double r[3 * _BLOCK]           # r of pair p at 3p
    cdef double hr[6 * _BLOCK]          # H_i r at 6p, H_j r at 6p + 3
    cdef double eta[2 * _BLOCK]         # |H_i r| at 2p, |H_j r| at 2p + 1
    cdef double w[2 * _BLOCK]
    cdef double dw[2 * _BLOCK]
    cdef double gi[3]
    cdef double gj[3]
    cdef double vij[3]
    cdef double hh[3]
    cdef double ci, cj, mi, mj
    while k0 < npairs:
        nb = npairs - k0
        if nb > _BLOCK:
            nb = _BLOCK
        _pair_geometry(nb, &pi[k0], &pj[k0], x, H, r, hr, eta, D)
        kernel_eval_block(kind, norm, 2 * nb, eta, w, dw)
        for p in range(nb):
            k = k0 + p
            i = pi[k]
            j = pj[k]
            mi = m[i]
            mj = m[j]
            nneigh[i] += 1.0
            nneigh[j] += 1.0
            ci = dw[2 * p] * det[i] / eta[2 * p] if eta[2 * p] > 0.0 else 0.0
            cj = dw[2 * p + 1] * det[j] / eta[2 * p + 1] if eta[2 * p + 1] > 0.0 else 0.0
            _matvec(&H[i * D * D], &hr[6 * p], hh, D)
            for a in range(D):
                gi[a] = ci * hh[a]
            _matvec(&H[j * D * D], &hr[6 * p + 3], hh, D)
            for a in range(D):
                gj[a] = -cj * hh[a]         # H_j H_j (-r) = -(H_j H_j r)
            for a in range(D):
                vij[a] = v[i * D + a] - v[j * D + a]
            for a in range(D):
                for b in range(D):
                    DvDx[i * D * D + a * D + b] -= mj * vij[a] * gi[b]
                    DvDx[j * D * D + a * D + b] += mi * vij[a] * gj[b]
                    M[i * D * D + a * D + b] -= mj * r[3 * p + a] * gi[b]
                    M[j * D * D + a * D + b] += mi * r[3 * p + a] * gj[b]
        k0 += nb


cdef void _gradient_nodes(const Dim* tag, Py_ssize_t n, const double* rho, const double* M,
                          const double* nneigh, double min_neighbors, double det_tol,
                          double* DvDx) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t i
    cdef int a
    cdef double Minv[9]
    cdef double rinv
    cdef double* g
    for i in range(n):
        g = &DvDx[i * D * D]
        if nneigh[i] > min_neighbors and _inverse(&M[i * D * D], Minv, D, det_tol):
            _times(g, Minv, D)
        else:
            rinv = 1.0 / rho[i]
            for a in range(D * D):
                g[a] = g[a] * rinv


def velocity_gradient(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind,
                      double norm, const double[:, ::1] x, const double[:, ::1] v,
                      const double[:, ::1] H, const double[::1] m, const double[::1] rho,
                      double min_neighbors, double det_tol, double[:, ::1] out):
    """The linearly corrected velocity gradient of every node into ``out`` (N, dim*dim).

    ``x``, ``v`` (N, dim), ``H`` (N, dim*dim), ``m``, ``rho`` (N,) over the flat numbering;
    ``pi``/``pj`` the pairs. ``out`` is overwritten (see the module header for the sums and
    the correction; ``min_neighbors`` and ``det_tol`` choose between corrected and plain).
    """
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.velocity_gradient: dim must be 1, 2 or 3, got {dim}")
    cdef Py_ssize_t n = x.shape[0], npairs = pi.shape[0], DD = dim * dim, i
    _check_pairs("velocity_gradient", pi, pj, n)
    for name, arr in (("x", x), ("v", v)):
        _check_rows(name, arr.shape[0], n, arr.shape[1], dim)
    _check_rows("H", H.shape[0], n, H.shape[1], DD)
    _check_rows("out", out.shape[0], n, out.shape[1], DD)
    _check_rows("m", m.shape[0], n)
    _check_rows("rho", rho.shape[0], n)
    if n == 0:
        return
    cdef double* det = <double*> malloc(n * sizeof(double))
    cdef double* M = <double*> malloc(n * DD * sizeof(double))
    cdef double* nneigh = <double*> malloc(n * sizeof(double))
    if det == NULL or M == NULL or nneigh == NULL:
        free(det)
        free(M)
        free(nneigh)
        raise MemoryError("_sph.velocity_gradient: no memory for the scratch arrays")
    cdef double* g = &out[0, 0]
    try:
        with nogil:
            for i in range(n):
                det[i] = _det(&H[i, 0], dim)
            memset(g, 0, n * DD * sizeof(double))
            memset(M, 0, n * DD * sizeof(double))
            memset(nneigh, 0, n * sizeof(double))
            if dim == 1:
                _gradient_pairs(<_D1*> NULL, npairs, &pi[0] if npairs else NULL,
                                &pj[0] if npairs else NULL, kind, norm, &x[0, 0], &v[0, 0],
                                &H[0, 0], &m[0], det, g, M, nneigh)
                _gradient_nodes(<_D1*> NULL, n, &rho[0], M, nneigh, min_neighbors, det_tol, g)
            elif dim == 2:
                _gradient_pairs(<_D2*> NULL, npairs, &pi[0] if npairs else NULL,
                                &pj[0] if npairs else NULL, kind, norm, &x[0, 0], &v[0, 0],
                                &H[0, 0], &m[0], det, g, M, nneigh)
                _gradient_nodes(<_D2*> NULL, n, &rho[0], M, nneigh, min_neighbors, det_tol, g)
            else:
                _gradient_pairs(<_D3*> NULL, npairs, &pi[0] if npairs else NULL,
                                &pj[0] if npairs else NULL, kind, norm, &x[0, 0], &v[0, 0],
                                &H[0, 0], &m[0], det, g, M, nneigh)
                _gradient_nodes(<_D3*> NULL, n, &rho[0], M, nneigh, min_neighbors, det_tol, g)
    finally:
        free(det)
        free(M)
        free(nneigh)
