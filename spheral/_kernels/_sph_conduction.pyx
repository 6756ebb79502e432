# Artificial conductivity of the SPH package (Price 2008), as one pair pass.
#
# Layout as described in _sph.pyx (flat arrays over the DataBase's fluid nodes, pairs
# (i, j) once each, tensors (N, D*D) row-major). With r = x_i - x_j, eta_i = |H_i r| and
# each node's own smoothing scale,
#
#   F_i    = |grad W_ij(h_i)| = |w'(eta_i)| det H_i |H_i H_i r| / eta_i
#   F_ij   = (F_i + F_j) / 2,        rho_ij = (rho_i + rho_j) / 2
#   v_ij^u = sqrt(|P_i - P_j| / rho_ij)                       (the signal speed)
#   q_ij   = alpha v_ij^u (eps_i - eps_j) F_ij / rho_ij
#   (deps/dt)_i -= m_j q_ij        (deps/dt)_j += m_i q_ij
#
# so m_i (deps/dt)_i + m_j (deps/dt)_j = 0 for every pair: heat flows from the hotter node
# of the pair to the colder one, and the total thermal energy is unchanged. A pair at zero
# distance has F_ij = 0 (the kernels' w'(0) = 0) and contributes nothing. Values summed
# into ghost nodes are meaningless (their pairs are incomplete); the Python layer keeps
# the internal ones. D. J. Price, J. Comput. Phys. 227, 10040-10057 (2008), eq. 28 with
# the signal speed of eq. 30. tests/physics/test_conduction.py holds this pass to a numpy
# reference.
#
# The same pass gives the physical heat conduction of spheral.HeatConduction
# (mode 1), with the node's conductivity kappa in the place of P and its temperature T in
# that of eps, in the pairwise form of Brookshaw (1985) with the harmonic-mean
# conductivity of Cleary & Monaghan (1999):
#
#   k_ij = 4 kappa_i kappa_j / (kappa_i + kappa_j)       (0 when both are 0)
#   q_ij = k_ij (T_i - T_j) F_ij / (|r| rho_i rho_j)
#   (deps/dt)_i -= m_j q_ij        (deps/dt)_j += m_i q_ij
#
# which is -sum_j m_j k_ij (T_i - T_j) r . grad W_ij / (r^2 rho_i rho_j), the SPH second
# derivative of Brookshaw, Proc. Astron. Soc. Aust. 6, 207 (1985), eq. 4; P. W. Cleary and
# J. J. Monaghan, J. Comput. Phys. 148, 227 (1999), eq. 8. It conserves the thermal energy
# pair by pair as well.

import numpy as np

from libc.math cimport sqrt, fabs
from libc.stdint cimport int64_t
from libc.string cimport memset

from spheral._kernels._sph_common cimport (
    Dim, _D1, _D2, _D3, _Sched, _sched_of, _run_blocks, _BLOCK, _det, _matvec, _norm,
    _pair_geometry, _check_pairs, _check_rows)
from spheral._kernels._sph_kernel cimport kernel_eval_block


cdef void _conduction_pairs(const Dim* tag, Py_ssize_t npairs, const int64_t* pi,
                            const int64_t* pj, int kind, double norm, double alpha, int mode,
                            const double* x, const double* H, const double* m,
                            const double* rho, const double* P, const double* eps,
                            double* out, const unsigned char* ghost) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t k0 = 0, nb, p
    cdef int64_t i, j
    cdef double r[3 * _BLOCK]           # r of pair p at 3p
    cdef double hr[6 * _BLOCK]          # H_i r at 6p, H_j r at 6p + 3
    cdef double eta[2 * _BLOCK]         # |H_i r| at 2p, |H_j r| at 2p + 1
    cdef double w[2 * _BLOCK]
    cdef double dw[2 * _BLOCK]
    cdef double hh[3]
    cdef double Fi, Fj, rb, q, ks, rr
    cdef int a
    while k0 < npairs:
        nb = npairs - k0
        if nb > _BLOCK:
            nb = _BLOCK
        _pair_geometry(nb, &pi[k0], &pj[k0], x, H, r, hr, eta, D)
        kernel_eval_block(kind, norm, 2 * nb, eta, w, dw)
        for p in range(nb):
            i = pi[k0 + p]
            j = pj[k0 + p]
            Fi = 0.0
            Fj = 0.0
            if eta[2 * p] > 0.0:
                _matvec(&H[i * D * D], &hr[6 * p], hh, D)
                Fi = fabs(dw[2 * p]) * _det(&H[i * D * D], D) * _norm(hh, D) / eta[2 * p]
            if eta[2 * p + 1] > 0.0:
                _matvec(&H[j * D * D], &hr[6 * p + 3], hh, D)
                Fj = fabs(dw[2 * p + 1]) * _det(&H[j * D * D], D) * _norm(hh, D) / eta[2 * p + 1]
            if mode == 0:
                rb = 0.5 * (rho[i] + rho[j])
                q = alpha * sqrt(fabs(P[i] - P[j]) / rb) * (eps[i] - eps[j]) * 0.5 * (Fi + Fj) / rb
            else:
                ks = P[i] + P[j]
                rr = 0.0
                for a in range(D):
                    rr = rr + r[3 * p + a] * r[3 * p + a]
                q = 0.0
                if ks > 0.0 and rr > 0.0:
                    q = (4.0 * P[i] * P[j] / ks) * 0.5 * (Fi + Fj) / (sqrt(rr) * rho[i] * rho[j])
                if mode == 3:
                    out[k0 + p] = q         # the pair's coefficient (pair_out)
                    continue
                q = q * (eps[i] - eps[j])
            out[i] -= m[j] * q
            if ghost == NULL or not ghost[j]:
                out[j] += m[i] * q
        k0 += nb


cdef struct _ConductionJob:
    int dim
    const int64_t* pi
    const int64_t* pj
    int kind
    double norm
    double alpha
    int mode
    const double* x
    const double* H
    const double* m
    const double* rho
    const double* P
    const double* eps
    double* out
    const unsigned char* ghost


cdef void _conduction_block(const void* job, Py_ssize_t k0, Py_ssize_t k1) noexcept nogil:
    # the conduction pairs of the job's dimension over pairs k0 .. k1 - 1
    cdef const _ConductionJob* J = <const _ConductionJob*> job
    # mode 3 writes one value per pair: its output moves with the block
    cdef double* out = J.out + (k0 if J.mode == 3 else 0)
    if J.dim == 1:
        _conduction_pairs(<_D1*> NULL, k1 - k0, J.pi + k0, J.pj + k0, J.kind, J.norm, J.alpha,
                          J.mode, J.x, J.H, J.m, J.rho, J.P, J.eps, out, J.ghost)
    elif J.dim == 2:
        _conduction_pairs(<_D2*> NULL, k1 - k0, J.pi + k0, J.pj + k0, J.kind, J.norm, J.alpha,
                          J.mode, J.x, J.H, J.m, J.rho, J.P, J.eps, out, J.ghost)
    else:
        _conduction_pairs(<_D3*> NULL, k1 - k0, J.pi + k0, J.pj + k0, J.kind, J.norm, J.alpha,
                          J.mode, J.x, J.H, J.m, J.rho, J.P, J.eps, out, J.ghost)


def conduction(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind, double norm,
               double alpha, const double[:, ::1] x, const double[:, ::1] H,
               const double[::1] m, const double[::1] rho, const double[::1] P,
               const double[::1] eps, double[::1] out, blocks=None, ghost_rows=None,
               int nthreads=1):
    """The artificial-conductivity energy rate of every node into ``out`` (N,), overwritten.

    ``x`` (N, dim), ``H`` (N, dim*dim), ``m``, ``rho``, ``P``, ``eps`` (N,) over the flat
    numbering; ``pi``/``pj`` the pairs; ``alpha`` the coefficient (see the module header).
    With ``blocks`` (``spheral._kernels._pair_blocks.pair_blocks``) the pass runs block by
    block on up to ``nthreads`` threads, the same rates for any thread count; the rows
    flagged in ``ghost_rows`` take no pair sums.
    """
    _run("conduction", 0, pi, pj, dim, kind, norm, alpha, x, H, m, rho, P, eps, out,
         blocks, ghost_rows, nthreads)


def heat_conduction(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind,
                    double norm, const double[:, ::1] x, const double[:, ::1] H,
                    const double[::1] m, const double[::1] rho, const double[::1] kappa,
                    const double[::1] T, double[::1] out, blocks=None, ghost_rows=None,
                    int nthreads=1):
    """The heat-conduction energy rate of every node into ``out`` (N,), overwritten: the
    pairwise Brookshaw / Cleary-Monaghan form with conductivities ``kappa`` and
    temperatures ``T`` (N,) (see the module header). Arguments as for :func:`conduction`.
    """
    _run("heat_conduction", 1, pi, pj, dim, kind, norm, 0.0, x, H, m, rho, kappa, T, out,
         blocks, ghost_rows, nthreads)


def heat_conduction_pairs(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind,
                          double norm, const double[:, ::1] x, const double[:, ::1] H,
                          const double[::1] rho, const double[::1] kappa,
                          double[::1] out):
    """Each pair's coefficient ``q_ij / (T_i - T_j)`` of the heat conduction into ``out``
    (npairs,): node i's rate is ``-sum_j m_j q_ij``, so the Jacobian of the rates by the
    temperatures has ``m_j q_ij`` off the diagonal (the conductivities held fixed)."""
    cdef Py_ssize_t n = x.shape[0], npairs = pi.shape[0]
    _check_rows("out", out.shape[0], npairs)
    ones = np.ones(n)
    if npairs == 0:
        return
    _run("heat_conduction_pairs", 3, pi, pj, dim, kind, norm, 0.0, x, H, ones, rho, kappa,
         ones, out, None, None, 1)


cdef _run(str name, int mode, const int64_t[::1] pi, const int64_t[::1] pj, int dim,
          int kind, double norm, double alpha, const double[:, ::1] x,
          const double[:, ::1] H, const double[::1] m, const double[::1] rho,
          const double[::1] P, const double[::1] eps, double[::1] out, blocks, ghost_rows,
          int nthreads):
    # mode 3 writes one value per pair into out (checked by its entry point), the others
    # one per node, zeroed here first
    cdef _Sched S
    cdef const unsigned char* ghost = NULL
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.{name}: dim must be 1, 2 or 3, got {dim}")
    cdef Py_ssize_t n = x.shape[0], npairs = pi.shape[0]
    _check_pairs(name, pi, pj, n)
    _check_rows("x", x.shape[0], n, x.shape[1], dim)
    _check_rows("H", H.shape[0], n, H.shape[1], dim * dim)
    names = ("P", "eps") if mode == 0 else ("kappa", "T")
    for what, arr in (("m", m), ("rho", rho), (names[0], P), (names[1], eps)):
        _check_rows(what, arr.shape[0], n)
    if mode != 3:
        _check_rows("out", out.shape[0], n)
    _sched_of(&S, blocks, ghost_rows, nthreads, n, npairs, "_sph." + name, &ghost)
    if n == 0:
        return
    cdef const int64_t* ppi = &pi[0] if npairs else NULL
    cdef const int64_t* ppj = &pj[0] if npairs else NULL
    cdef _ConductionJob J
    J.dim = dim
    J.pi = ppi
    J.pj = ppj
    J.kind = kind
    J.norm = norm
    J.alpha = alpha
    J.mode = mode
    J.x = &x[0, 0]
    J.H = &H[0, 0]
    J.m = &m[0]
    J.rho = &rho[0]
    J.P = &P[0]
    J.eps = &eps[0]
    J.out = &out[0]
    J.ghost = ghost
    with nogil:
        if mode != 3:
            memset(&out[0], 0, n * sizeof(double))
        _run_blocks(&S, _conduction_block, &J, npairs)
