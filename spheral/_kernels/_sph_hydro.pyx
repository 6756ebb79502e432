# The hydrodynamics pair pass of the SPH package (equations in _sph.pyx).
#
# One pass over the pairs in blocks of _BLOCK, in four stages per block, so that each
# stage is a short loop with independent iterations:
#
#   1. r_ij, eta = H r and |eta| for both nodes (gathers node data);
#   2. the kernel and the reciprocals 1/|eta|, 1/(|eta|^2 + eps^2) for the whole block,
#      branch-free (the compiler packs these loops into SIMD instructions);
#   3. per-pair physics: v_ij, both kernel gradients, the viscous terms and
#      P~ + Pi/2 of both nodes, written to block arrays only;
#   4. the additions into the nodes: node i's sums stay in locals over its run of pairs
#      (pairs come sorted by i; any order gives the same sums to round-off), node j's are
#      added in memory.
#
# Stage 2 gets both reciprocals of a node from one division (1/|eta| and
# 1/(|eta|^2 + eps^2), within two roundings of the quotients themselves).
#
# A node pass before the loop computes det H, P/(Omega rho^2) and 1/rho once per node
# and zeroes the outputs. The loop exists per dimension (Dim) and per feature set
# (Feat): _Lean drops the Balsara switch, the limiter, the tensile correction and XSPH
# at compile time; and per geometry (Geo): with isotropic H every eta is h^-1 r and
# every kernel gradient a multiple of r, so the tensor products drop out, and the
# correction tensor M, a sum of multiples of r (x) r, is symmetric: only its upper
# triangle is summed over the pairs and it is mirrored once per node at the end.
#
# The pair sums are written once, as inline functions that both loops (the general one
# and the 3D isotropic record loop) call: the reciprocals, the neighbour statistics, the
# momentum / energy / velocity-gradient / correction-tensor sums of a pair with isotropic
# or general gradients, and XSPH. Node i's scalar sums pass by value and come back as
# return values (a struct of them for the statistics), so they stay in registers over a
# run of pairs: sums held in a struct behind a pointer cost the 3D pass 5-10%.

from libc.math cimport fabs, pow, exp, fmin, fmax, HUGE_VAL
from libc.stdint cimport int64_t
from libc.stdlib cimport malloc, free

from spheral._kernels._sph_common cimport (
    Dim, _D1, _D2, _D3, Geo, _Iso, _Tensor, _Sched, _sched_of, _run_blocks, _BLOCK, _det,
    _block_geometry, _norm, _isotropic, _limiter_van_leer, _sgn, _max, _q_term, _check_rows)
from spheral._kernels._sph_kernel cimport kernel_eval_block
from spheral._kernels._neighbors_util cimport hint_huge_pages, prefetch


# -- feature tags of the hydrodynamics loop: _Lean leaves out the Balsara switch, the
#    limiter, the tensile correction and XSPH (the common case), _Full has them all
cdef struct _Lean:
    char c

cdef struct _Full:
    char c

ctypedef fused Feat:
    _Lean
    _Full


cdef struct _Hydro:
    Py_ssize_t n
    Py_ssize_t npairs
    const int64_t* pi
    const int64_t* pj
    int kind
    double norm
    const double* x
    const double* v
    const double* H
    const double* m
    const double* rho
    const double* P
    const double* cs
    const int64_t* lid
    const double* prep          # (n, 3): det H, P / (Omega rho^2), 1 / rho
    double Cl
    double Cq
    double eps2
    bint linear
    bint quadratic
    bint balsara
    const double* fshear
    bint limiter
    const double* G             # velocity gradient of the limiter
    double eta_crit
    double eta_fold
    bint tensile
    double eps_tensile
    double n_tensile
    double WnPerh
    bint xsph
    bint compatible
    bint do_rho
    bint do_M
    double* DvDt
    double* DepsDt
    double* DvDx
    double* Mc
    double* rho_sum
    double* wsum
    double* nneigh
    double* max_q
    double* xsph_dv
    double* xsph_w
    double* pacc
    const unsigned char* ghost  # rows that take no pair sums (the blocked passes), or NULL


cdef struct _JRows:
    # where a pair's node-j sums go
    double* w
    double* n
    double* r
    double* q
    double* e
    double* xw
    double* v
    double* xv
    double* dv
    double* m


cdef inline void _j_rows(_JRows* jt, const _Hydro* A, int64_t j, int D,
                         double* sink) noexcept nogil:
    # where a pair's node-j sums go: node j's rows, or the sink (48 doubles, never read)
    # for a row that takes none (a ghost, in the blocked passes) and for a feature off
    if A.ghost != NULL and A.ghost[j]:
        jt.w = &sink[0]
        jt.n = &sink[1]
        jt.r = &sink[2]
        jt.q = &sink[3]
        jt.e = &sink[4]
        jt.xw = &sink[5]
        jt.v = &sink[8]
        jt.xv = &sink[12]
        jt.dv = &sink[16]
        jt.m = &sink[32]
    else:
        jt.w = &A.wsum[j]
        jt.n = &A.nneigh[j]
        jt.r = &A.rho_sum[j] if A.do_rho else &sink[2]
        jt.q = &A.max_q[j]
        jt.e = &A.DepsDt[j]
        jt.xw = &A.xsph_w[j] if A.xsph else &sink[5]
        jt.v = &A.DvDt[j * D]
        jt.xv = &A.xsph_dv[j * D] if A.xsph else &sink[12]
        jt.dv = &A.DvDx[j * D * D]
        jt.m = &A.Mc[j * D * D] if A.do_M else &sink[32]


cdef inline double _iso_pair(int D, double sE, double* sV, double* sDV, double* sM,
                             _JRows* jt, double mi, double mj, const double* r,
                             const double* vij, double ci, double cj, double Ai, double Aj,
                             double* pacc, bint do_M) noexcept nogil:
    """Momentum, energy, velocity gradient and correction tensor of a pair with isotropic
    H, written once for the isotropic loops: grad W_i = c_i r, grad W_j = c_j r, so the
    tensors are multiples of v_ij (x) r and r (x) r. Node i's sums go to sV, sDV, sM and
    the returned sE (node i's scalar sum passes by value, so that it stays in a register
    over the run), node j's to jt; pacc (or NULL) takes node i's pair acceleration."""
    cdef int a, b
    cdef double g = Ai * ci + Aj * cj, vr = 0.0
    cdef double dlt[3]
    cdef double T[9]
    cdef double* out
    for a in range(D):
        dlt[a] = g * r[a]
        sV[a] -= mj * dlt[a]
        jt.v[a] += mi * dlt[a]
        vr = vr + vij[a] * r[a]
    if pacc != NULL:
        for a in range(D):
            pacc[a] = -mj * dlt[a]
    sE += mj * Ai * ci * vr
    jt.e[0] += mi * Aj * cj * vr
    ci = mj * ci
    cj = mi * cj
    for a in range(D):
        for b in range(D):
            T[a * D + b] = vij[a] * r[b]
    out = jt.dv
    for a in range(D * D):
        sDV[a] -= ci * T[a]
        out[a] -= cj * T[a]
    if do_M:
        # r (x) r is symmetric: the upper triangle only, mirrored after the loop
        # (r_a r_b == r_b r_a exactly, so the sums are the same bits)
        out = jt.m
        for a in range(D):
            for b in range(a, D):
                vr = r[a] * r[b]
                sM[a * D + b] -= ci * vr
                out[a * D + b] -= cj * vr
    return sE


cdef struct _Stats:
    # node i's neighbour statistics over its run of pairs: kernel sum, neighbour count,
    # density sum, largest viscous pressure (passed and returned by value: registers)
    double w
    double n
    double r
    double q


cdef inline _Stats _stats_start() noexcept nogil:
    cdef _Stats st
    st.w = 0.0
    st.n = 0.0
    st.r = 0.0
    st.q = -HUGE_VAL
    return st


cdef inline _Stats _pair_stats(_Stats st, _JRows* jt, double wi, double wj, bint rho_pair,
                               double mi, double mj, double deti, double detj, double qi,
                               double qj) noexcept nogil:
    """Neighbour statistics (ideal H), the density sum of a pair within one node list and
    the largest viscous pressure, for both nodes of a pair."""
    st.w += wi
    jt.w[0] += wj
    st.n += 1.0
    jt.n[0] += 1.0
    if rho_pair:
        st.r += mj * wi * deti
        jt.r[0] += mi * wj * detj
    st.q = _max(qi, st.q)
    jt.q[0] = _max(qj, jt.q[0])
    return st


cdef inline void _reciprocals(Py_ssize_t m, const double* be, double eps2, double* binv,
                              double* bmu) noexcept nogil:
    """1/|eta| (0 at eta = 0) and 1/(|eta|^2 + eps2) of m etas, branch-free, with one
    division for both: with d = |eta|^2 + eps2 and s = |eta| (1 at eta = 0), q = 1/(s d)
    gives 1/|eta| = d q and 1/d = s q."""
    cdef Py_ssize_t p
    cdef double e, e2, s, s2, q
    for p in range(m):
        e = be[p]
        e2 = <double> (e > 0.0)
        s = e + (1.0 - e2)
        s2 = e * e + eps2
        q = 1.0 / (s * s2)
        binv[p] = e2 * (s2 * q)
        bmu[p] = s * q


cdef inline double _tensor_pair(int D, double sE, double* sV, double* sDV, double* sM,
                                _JRows* jt, double mi, double mj, const double* r,
                                const double* vij, const double* gWi, const double* gWj,
                                double Ai, double Aj, double* pacc,
                                bint do_M) noexcept nogil:
    """The same with general kernel gradients grad W_i, grad W_j."""
    cdef int a, b
    cdef double vgi = 0.0, vgj = 0.0
    cdef double dlt[3]
    for a in range(D):
        dlt[a] = Ai * gWi[a] + Aj * gWj[a]
        sV[a] -= mj * dlt[a]
        jt.v[a] += mi * dlt[a]
        vgi = vgi + vij[a] * gWi[a]
        vgj = vgj + vij[a] * gWj[a]
    if pacc != NULL:
        for a in range(D):
            pacc[a] = -mj * dlt[a]
    sE += mj * Ai * vgi
    jt.e[0] += mi * Aj * vgj
    # velocity gradient and its linear correction tensor
    for a in range(D):
        for b in range(D):
            sDV[a * D + b] -= mj * vij[a] * gWi[b]
            jt.dv[a * D + b] -= mi * vij[a] * gWj[b]
    if do_M:
        for a in range(D):
            for b in range(D):
                sM[a * D + b] -= mj * r[a] * gWi[b]
                jt.m[a * D + b] -= mi * r[a] * gWj[b]
    return sE


cdef inline double _xsph_pair(int D, double sXW, double* sX, _JRows* jt, double mi,
                              double mj, double Wi, double Wj, double rinvi, double rinvj,
                              const double* vij) noexcept nogil:
    """XSPH (Monaghan 1989) velocity smoothing of a pair; returns node i's weight sum."""
    cdef int a
    cdef double wx = 0.5 * (mi * rinvi * Wi + mj * rinvj * Wj)
    sXW += wx
    jt.xw[0] += wx
    for a in range(D):
        sX[a] -= wx * vij[a]
        jt.xv[a] += wx * vij[a]
    return sXW


cdef inline void _viscous_pair(double mui, double muj, double csi, double csj, double Cl,
                               double Cq, bint linear, bint quadratic, double rhoi,
                               double rhoj, double Prhoi, double Prhoj, double rinvi,
                               double rinvj, double* q, double* Ptot) noexcept nogil:
    # the pair's Monaghan-Gingold viscosity seen from both nodes, from mu = v_ij . eta /
    # (|eta|^2 + eps2) of each: rho Pi (the largest viscous pressure's record) at q[0],
    # q[1], and P~ + Pi/2 (P~ the pressure over rho^2, after any tensile correction) at
    # Ptot[0], Ptot[1]
    cdef double qi = _q_term(mui, csi, Cl, Cq, linear, quadratic)
    cdef double qj = _q_term(muj, csj, Cl, Cq, linear, quadratic)
    q[0] = rhoi * qi
    q[1] = rhoj * qj
    Ptot[0] = Prhoi + 0.5 * qi * rinvi
    Ptot[1] = Prhoj + 0.5 * qj * rinvj


cdef struct _HydroJob:
    const _Hydro* A
    const double* IN            # the isotropic node records (3D lean loop), or NULL
    int dim
    bint full
    bint iso


cdef void _hydro_block(const void* job, Py_ssize_t k0, Py_ssize_t k1) noexcept nogil:
    # the job's loop (its dimension, features and geometry) over pairs k0 .. k1 - 1
    cdef const _HydroJob* J = <const _HydroJob*> job
    cdef _Hydro B = J.A[0]
    B.pi = J.A.pi + k0
    B.pj = J.A.pj + k0
    B.npairs = k1 - k0
    if J.A.pacc != NULL:
        B.pacc = J.A.pacc + k0 * J.dim
    if J.IN != NULL:
        _iso_loop(<_D3*> NULL, &B, J.IN)
    elif J.dim == 1:
        if J.full:
            _hydro_loop(<_D1*> NULL, <_Full*> NULL, <_Tensor*> NULL, &B)
        else:
            _hydro_loop(<_D1*> NULL, <_Lean*> NULL, <_Tensor*> NULL, &B)
    elif J.dim == 2:
        if J.full:
            if J.iso:
                _hydro_loop(<_D2*> NULL, <_Full*> NULL, <_Iso*> NULL, &B)
            else:
                _hydro_loop(<_D2*> NULL, <_Full*> NULL, <_Tensor*> NULL, &B)
        else:
            if J.iso:
                _hydro_loop(<_D2*> NULL, <_Lean*> NULL, <_Iso*> NULL, &B)
            else:
                _hydro_loop(<_D2*> NULL, <_Lean*> NULL, <_Tensor*> NULL, &B)
    else:
        if J.full:
            if J.iso:
                _hydro_loop(<_D3*> NULL, <_Full*> NULL, <_Iso*> NULL, &B)
            else:
                _hydro_loop(<_D3*> NULL, <_Full*> NULL, <_Tensor*> NULL, &B)
        else:
            if J.iso:
                _hydro_loop(<_D3*> NULL, <_Lean*> NULL, <_Iso*> NULL, &B)
            else:
                _hydro_loop(<_D3*> NULL, <_Lean*> NULL, <_Tensor*> NULL, &B)


cdef void _hydro_run(_HydroJob* J, const _Sched* S) noexcept nogil:
    # the pass over every pair (blocked per S), then the lower triangle of M where the
    # isotropic loops summed only the upper one
    _run_blocks(S, _hydro_block, J, J.A.npairs)
    if (J.IN != NULL or J.iso) and J.A.do_M:
        _mirror_upper(J.dim, J.A.n, J.A.Mc)


cdef Py_ssize_t _prep_pass(const Dim* tag, Py_ssize_t n, const double* omega, double* prep,
                           _Hydro* A, Py_ssize_t n_positive) noexcept nogil:
    """Per-node constants of the pair loop into ``prep``; the outputs set to zero.

    Returns the first node below ``n_positive`` whose density is not > 0 (NaN included),
    or -1; the constants are computed either way (the caller skips the pair loop)."""
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t i, bad = -1
    cdef int a
    cdef double ri
    cdef const double* H = A.H
    cdef const double* P = A.P
    cdef const double* rho = A.rho
    cdef bint nonpositive = False
    for i in range(n):
        ri = 1.0 / rho[i]
        prep[3 * i] = _det(&H[i * D * D], D)
        prep[3 * i + 1] = (1.0 / omega[i]) * P[i] * (ri * ri)
        prep[3 * i + 2] = ri
        # no branch per node: the first bad node is searched only if there is one
        nonpositive = nonpositive | ((i < n_positive) & (not rho[i] > 0.0))
    if nonpositive:
        for i in range(n_positive):
            if not rho[i] > 0.0:
                bad = i
                break
    for i in range(n * D):
        A.DvDt[i] = 0.0
    for i in range(n * D * D):
        A.DvDx[i] = 0.0
    for i in range(n):
        A.DepsDt[i] = 0.0
        A.wsum[i] = 0.0
        A.nneigh[i] = 0.0
        A.max_q[i] = 0.0
    if A.do_M:
        for i in range(n * D * D):
            A.Mc[i] = 0.0
    if A.do_rho:
        for i in range(n):
            A.rho_sum[i] = 0.0
    if A.xsph:
        for i in range(n):
            A.xsph_w[i] = 0.0
        for i in range(n * D):
            A.xsph_dv[i] = 0.0
    return bad


cdef inline void _hydro_flush(const Dim* tag, _Hydro* A, int64_t i, const double* sV,
                              double sE, const double* sDV, const double* sM, _Stats st,
                              const double* sX, double sXW) noexcept nogil:
    """Add node i's run sums into the outputs."""
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef int a
    for a in range(D):
        A.DvDt[i * D + a] += sV[a]
    A.DepsDt[i] += sE
    for a in range(D * D):
        A.DvDx[i * D * D + a] += sDV[a]
    if A.do_M:
        for a in range(D * D):
            A.Mc[i * D * D + a] += sM[a]
    if A.do_rho:
        A.rho_sum[i] += st.r
    A.wsum[i] += st.w
    A.nneigh[i] += st.n
    if st.q > A.max_q[i]:
        A.max_q[i] = st.q
    if A.xsph:
        A.xsph_w[i] += sXW
        for a in range(D):
            A.xsph_dv[i * D + a] += sX[a]


cdef void _hydro_loop(const Dim* tag, const Feat* feat, const Geo* geo, _Hydro* A) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t k0 = 0, nb, p, k
    cdef int64_t i, j, cur = -1, lidi = 0
    cdef int a, b
    # per block, pair p: stage 1 (geometry), stage 2 (kernel, reciprocals), stage 3
    # (per-pair physics) fill these; stage 4 adds them into the nodes
    cdef double br[3 * _BLOCK]          # r_ij
    cdef double beta[6 * _BLOCK]        # H_i r at 6p, H_j r at 6p + 3
    cdef double be[2 * _BLOCK]          # |eta_i|, |eta_j| at 2p, 2p + 1
    cdef double bw[2 * _BLOCK]          # w(eta_i), w(eta_j)
    cdef double bdw[2 * _BLOCK]         # w'(eta_i), w'(eta_j)
    cdef double binv[2 * _BLOCK]        # 1/|eta| (0 at eta = 0)
    cdef double bmu[2 * _BLOCK]         # 1/(|eta|^2 + eps2)
    cdef double bv[3 * _BLOCK]          # v_ij
    cdef double bgi[3 * _BLOCK]         # grad W_ij(h_i)
    cdef double bgj[3 * _BLOCK]         # grad W_ij(h_j)
    cdef double bA[2 * _BLOCK]          # P~ + Pi/2 of node i, node j
    cdef double bq[2 * _BLOCK]          # rho Pi of node i, node j (max viscous pressure)
    # node i of the current run in stage 4: its sums
    cdef double mi = 0.0
    cdef double sV[3]
    cdef double sDV[9]
    cdef double sM[9]
    cdef double sX[3]
    cdef double sE = 0.0, sXW = 0.0
    cdef _Stats st = _stats_start()
    cdef double vq[3]
    cdef const double* r
    cdef const double* etai
    cdef const double* etaj
    cdef const double* vij
    cdef const double* gWi
    cdef const double* gWj
    cdef const double* Hi
    cdef const double* Hj
    cdef const double* Gi
    cdef const double* Gj
    cdef const double* pri
    cdef const double* prj
    cdef double mj, fi, fj, Ai, Aj, s, s2, gi, gj
    cdef double mui, muj, fsh, Clij, Cqij, phi, etamin, fij, Prhoi, Prhoj
    cdef const int64_t* pi = A.pi
    cdef const int64_t* pj = A.pj
    cdef const double* x = A.x
    cdef const double* v = A.v
    cdef const double* H = A.H
    cdef const double* m = A.m
    cdef const double* rho = A.rho
    cdef const double* cs = A.cs
    cdef const int64_t* lid = A.lid
    cdef const double* prep = A.prep
    cdef double eps2 = A.eps2
    cdef bint do_M = A.do_M, do_rho = A.do_rho, limiter = A.limiter, tensile = A.tensile
    cdef bint balsara = A.balsara, xsph = A.xsph, compatible = A.compatible
    cdef bint linear = A.linear, quadratic = A.quadratic
    cdef double Cl = A.Cl, Cq = A.Cq, eta_crit = A.eta_crit, eta_fold = A.eta_fold
    cdef double eps_tensile = A.eps_tensile, n_tensile = A.n_tensile, WnPerh = A.WnPerh
    cdef const double* fshear = A.fshear
    cdef const double* G = A.G
    cdef const double* P = A.P
    cdef double* pacc = A.pacc
    cdef int kind = A.kind
    cdef double norm = A.norm
    cdef Py_ssize_t npairs = A.npairs
    cdef _JRows jt
    cdef double sink[48]                # node-j sums of rows that take none (never read)
    for a in range(48):
        sink[a] = 0.0
    for a in range(3):
        sV[a] = 0.0
        sX[a] = 0.0
    for a in range(9):
        sDV[a] = 0.0
        sM[a] = 0.0
    while k0 < npairs:
        nb = npairs - k0
        if nb > _BLOCK:
            nb = _BLOCK
        # stage 1: r_ij, eta = H r and |eta| for both nodes (isotropic H: eta = h^-1 r,
        # not stored)
        _block_geometry(tag, geo, nb, &pi[k0], &pj[k0], x, H, br, beta, be)

        # stage 2: kernel and reciprocals, branch-free over the block
        kernel_eval_block(kind, norm, 2 * nb, be, bw, bdw)
        _reciprocals(2 * nb, be, eps2, binv, bmu)

        # stage 3: per-pair physics (reads nodes, writes only the block)
        for p in range(nb):
            i = pi[k0 + p]
            j = pj[k0 + p]
            r = &br[3 * p]
            etai = &beta[6 * p]
            etaj = &beta[6 * p + 3]
            Hi = &H[i * D * D]
            Hj = &H[j * D * D]
            pri = &prep[3 * i]
            prj = &prep[3 * j]
            for a in range(D):
                bv[3 * p + a] = v[i * D + a] - v[j * D + a]
            # grad W = w'(eta) det H * H eta / |eta|  (isotropic: w' det H h^-2 r / |eta|)
            fi = bdw[2 * p] * pri[0] * binv[2 * p]
            fj = bdw[2 * p + 1] * prj[0] * binv[2 * p + 1]
            if Geo is _Iso:
                bgi[3 * p] = fi * (Hi[0] * Hi[0])        # grad W_i = bgi[3p] r
                bgj[3 * p] = fj * (Hj[0] * Hj[0])
            else:
                for a in range(D):
                    s = 0.0
                    s2 = 0.0
                    for b in range(D):
                        s = s + Hi[a * D + b] * etai[b]
                        s2 = s2 + Hj[a * D + b] * etaj[b]
                    bgi[3 * p + a] = fi * s
                    bgj[3 * p + a] = fj * s2

            # Monaghan-Gingold viscosity, optionally on velocities reconstructed linearly to
            # the pair midpoint with a van Leer limiter: v_ij -> v_ij - phi/2 (DvDx_i +
            # DvDx_j) r_ij. (Spheral's LimitedMonaghanGingoldViscosity reconstructs over the
            # full separation; the midpoint is the usual MUSCL choice and keeps the sign of
            # v_ij for phi <= 1.)
            for a in range(D):
                vq[a] = bv[3 * p + a]
            Clij = Cl
            Cqij = Cq
            if Feat is _Full:
                if balsara:
                    fsh = 0.5 * (fshear[i] + fshear[j])
                    Clij = Cl * fsh
                    Cqij = Cq * fsh
                if limiter:
                    Gi = &G[i * D * D]
                    Gj = &G[j * D * D]
                    gi = 0.0
                    gj = 0.0
                    for a in range(D):
                        s = 0.0
                        s2 = 0.0
                        for b in range(D):
                            s = s + Gi[a * D + b] * r[b]
                            s2 = s2 + Gj[a * D + b] * r[b]
                        gi = gi + s * r[a]
                        gj = gj + s2 * r[a]
                    phi = _limiter_van_leer(fmin(gi / (_sgn(gj) * fmax(1.0e-30, fabs(gj))),
                                                 gj / (_sgn(gi) * fmax(1.0e-30, fabs(gi)))))
                    etamin = fmin(be[2 * p], be[2 * p + 1])
                    if etamin < eta_crit:
                        phi = phi * exp(-((etamin - eta_crit) / eta_fold) ** 2)
                    for a in range(D):
                        s = 0.0
                        for b in range(D):
                            s = s + (Gi[a * D + b] + Gj[a * D + b]) * r[b]
                        vq[a] = vq[a] - 0.5 * phi * s
            mui = 0.0
            muj = 0.0
            if Geo is _Iso:
                for a in range(D):
                    mui = mui + vq[a] * r[a]
                muj = mui * Hj[0]
                mui = mui * Hi[0]
            else:
                for a in range(D):
                    mui = mui + vq[a] * etai[a]
                    muj = muj + vq[a] * etaj[a]
            # pressure, with the optional tensile-instability correction (Monaghan 2000):
            # P -> P (1 - eps (W_i / W(1/n_per_h))^n) for P < 0, with W_i/det H_i = w(eta_i)
            Prhoi = pri[1]
            Prhoj = prj[1]
            if Feat is _Full:
                if tensile:
                    fij = eps_tensile * pow(bw[2 * p] / WnPerh, n_tensile)
                    if P[i] < 0.0:
                        Prhoi = Prhoi - fij * Prhoi
                    if P[j] < 0.0:
                        Prhoj = Prhoj - fij * Prhoj
            _viscous_pair(mui * bmu[2 * p], muj * bmu[2 * p + 1], cs[i], cs[j], Clij, Cqij,
                          linear, quadratic, rho[i], rho[j], Prhoi, Prhoj, pri[2], prj[2],
                          &bq[2 * p], &bA[2 * p])

        # stage 4: add each pair into its two nodes; node i's sums stay local over a run
        for p in range(nb):
            k = k0 + p
            i = pi[k]
            j = pj[k]
            if i != cur:
                if cur >= 0:
                    _hydro_flush(tag, A, cur, sV, sE, sDV, sM, st, sX, sXW)
                cur = i
                mi = m[i]
                lidi = lid[i]
                for a in range(D):
                    sV[a] = 0.0
                    sX[a] = 0.0
                for a in range(D * D):
                    sDV[a] = 0.0
                    sM[a] = 0.0
                sE = 0.0
                st = _stats_start()
                sXW = 0.0
            mj = m[j]
            r = &br[3 * p]
            vij = &bv[3 * p]
            gWi = &bgi[3 * p]
            gWj = &bgj[3 * p]
            Ai = bA[2 * p]
            Aj = bA[2 * p + 1]
            _j_rows(&jt, A, j, D, sink)

            st = _pair_stats(st, &jt, bw[2 * p], bw[2 * p + 1], do_rho and lidi == lid[j],
                             mi, mj, prep[3 * i], prep[3 * j], bq[2 * p], bq[2 * p + 1])
            if Geo is _Iso:
                sE = _iso_pair(D, sE, sV, sDV, sM, &jt, mi, mj, r, vij, gWi[0], gWj[0], Ai,
                               Aj, &pacc[k * D] if compatible else NULL, do_M)
            else:
                sE = _tensor_pair(D, sE, sV, sDV, sM, &jt, mi, mj, r, vij, gWi, gWj, Ai, Aj,
                                  &pacc[k * D] if compatible else NULL, do_M)
            if Feat is _Full:
                if xsph:
                    sXW = _xsph_pair(D, sXW, sX, &jt, mi, mj, bw[2 * p] * prep[3 * i],
                                     bw[2 * p + 1] * prep[3 * j], prep[3 * i + 2],
                                     prep[3 * j + 2], vij)
        k0 += nb
    if cur >= 0:
        _hydro_flush(tag, A, cur, sV, sE, sDV, sM, st, sX, sXW)


cdef void _mirror_upper(int D, Py_ssize_t n, double* Mc) noexcept nogil:
    # the isotropic loops sum the upper triangle of the symmetric M; copy it down
    cdef Py_ssize_t k
    cdef int a, b
    cdef double* out
    for k in range(n):
        out = &Mc[k * D * D]
        for a in range(D):
            for b in range(a + 1, D):
                out[b * D + a] = out[a * D + b]



# -- the isotropic lean loop: SPH's common case (H a multiple of the identity, no Balsara
#    switch, limiter, tensile correction or XSPH), taken in 3D (written for any D; 1D
#    and 2D take the general loop, see sph_pairs)
#
# The stages and sums are those of the general loop's isotropic path; what differs is
# where node data come from. The general loop gathers node j from eight input arrays
# (a cache line each); here
#
#   * a node pass packs each node's inputs into a 128-byte input record (checking in
#     the same pass over H that every H is isotropic, and precomputing det H h^2, the
#     factor of every kernel gradient), so a pair reads node j from two adjacent lines;
#   * stage 1 asks for the input record of the pair _AHEAD on: the nodes of the pairs
#     are scattered (more so along a Morton curve than in lattice order), and the
#     hardware prefetchers cannot guess them;
#   * the records live in one block kept between calls (see _scratch_take), on huge
#     pages where the system allows it (fewer TLB misses on the scattered reads).
#
# Node j's sums go into the output arrays as in the general loop. (Packing them into
# per-node output records too, copied out at the end, measured no faster at 1e5 nodes
# and 16% slower at 1e6, where the copy is a pass through main memory.)
#
# The sums are the general loop's with det H h^2 precomputed per node: the same to
# round-off.

cdef enum:
    _SIN = 16                   # doubles per input record
    _AHEAD = 64                 # pairs ahead for the input records' prefetch


# input record of node k at IN + k * _SIN (64-byte aligned): x (D), h = H[0, 0], v (D),
# m, cs, rho, P / (Omega rho^2), 1 / rho, det H, the node list id, det H h^2
cdef inline int _in_h(int D) noexcept nogil:
    return D

cdef inline int _in_v(int D) noexcept nogil:
    return D + 1

cdef inline int _in_m(int D) noexcept nogil:
    return 2 * D + 1

cdef inline int _in_cs(int D) noexcept nogil:
    return 2 * D + 2

cdef inline int _in_rho(int D) noexcept nogil:
    return 2 * D + 3

cdef inline int _in_prho(int D) noexcept nogil:
    return 2 * D + 4

cdef inline int _in_rinv(int D) noexcept nogil:
    return 2 * D + 5

cdef inline int _in_det(int D) noexcept nogil:
    return 2 * D + 6

cdef inline int _in_lid(int D) noexcept nogil:
    return 2 * D + 7

cdef inline int _in_dh2(int D) noexcept nogil:
    return 2 * D + 8


cdef Py_ssize_t _iso_prep(const Dim* tag, Py_ssize_t n, const double* omega, double* IN,
                          _Hydro* A, Py_ssize_t n_positive, bint* nonpositive) noexcept nogil:
    """The input records of all nodes, while every H is a multiple of the identity;
    ``nonpositive`` set if a node below ``n_positive`` has a density that is not > 0.

    Returns n if every H is isotropic (the records are complete, the outputs zeroed),
    else the number of nodes filled before the first that is not (the caller takes the
    general path, which zeroes the outputs itself). The node list id is stored as a
    double (exact: ids are small integers) and compared as one."""
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t i
    cdef int a, b
    cdef double ri, h0, dt
    cdef double* R
    cdef const double* Hk
    cdef bint off, bad = False
    for i in range(n):
        Hk = &A.H[i * D * D]
        h0 = Hk[0]
        off = False
        for a in range(D):
            for b in range(D):
                if a == b:
                    off = off | (Hk[a * D + a] != h0)
                else:
                    off = off | (Hk[a * D + b] != 0.0)
        if off:
            return i
        R = &IN[i * _SIN]
        ri = 1.0 / A.rho[i]
        dt = _det(Hk, D)
        for a in range(D):
            R[a] = A.x[i * D + a]
            R[_in_v(D) + a] = A.v[i * D + a]
        R[_in_h(D)] = h0
        R[_in_m(D)] = A.m[i]
        R[_in_cs(D)] = A.cs[i]
        R[_in_rho(D)] = A.rho[i]
        R[_in_prho(D)] = (1.0 / omega[i]) * A.P[i] * (ri * ri)
        R[_in_rinv(D)] = ri
        R[_in_det(D)] = dt
        R[_in_lid(D)] = <double> A.lid[i]
        R[_in_dh2(D)] = dt * (h0 * h0)
        bad = bad | ((i < n_positive) & (not A.rho[i] > 0.0))
    nonpositive[0] = bad
    for i in range(n * D):
        A.DvDt[i] = 0.0
    for i in range(n * D * D):
        A.DvDx[i] = 0.0
    for i in range(n):
        A.DepsDt[i] = 0.0
        A.wsum[i] = 0.0
        A.nneigh[i] = 0.0
        A.max_q[i] = 0.0
    if A.do_M:
        for i in range(n * D * D):
            A.Mc[i] = 0.0
    if A.do_rho:
        for i in range(n):
            A.rho_sum[i] = 0.0
    return n


cdef void _iso_loop(const Dim* tag, _Hydro* A, const double* IN) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef int IH = _in_h(D), IV = _in_v(D), IM = _in_m(D), ICS = _in_cs(D)
    cdef int IRHO = _in_rho(D), IPR = _in_prho(D), IRI = _in_rinv(D), IDET = _in_det(D)
    cdef int ILID = _in_lid(D), IDH2 = _in_dh2(D)
    cdef Py_ssize_t k0 = 0, nb, p, k
    cdef int64_t i, j, cur = -1
    cdef int a
    # per block, pair p: stage 1 (geometry), stage 2 (kernel, reciprocals), stage 3
    # (per-pair scalars) fill these; stage 4 adds them into the nodes
    cdef double br[3 * _BLOCK]          # r_ij
    cdef double bv[3 * _BLOCK]          # v_ij
    cdef double be[2 * _BLOCK]          # |eta_i|, |eta_j| at 2p, 2p + 1
    cdef double bw[2 * _BLOCK]          # w(eta_i), w(eta_j)
    cdef double bdw[2 * _BLOCK]         # w'(eta_i), w'(eta_j)
    cdef double binv[2 * _BLOCK]        # 1/|eta| (0 at eta = 0)
    cdef double bmu[2 * _BLOCK]         # 1/(|eta|^2 + eps2)
    cdef double bc[2 * _BLOCK]          # grad W_i = c_i r, grad W_j = c_j r
    cdef double bA[2 * _BLOCK]          # P~ + Pi/2 of node i, node j
    cdef double bq[2 * _BLOCK]          # rho Pi of node i, node j (max viscous pressure)
    # node i of the current run in stage 4: its sums (M: the upper triangle)
    cdef double mi = 0.0, lidi = 0.0
    cdef double sV[3]
    cdef double sDV[9]
    cdef double sM[9]
    cdef double sX[3]                   # no XSPH in this loop: zero, and read by no flush
    cdef double sE = 0.0
    cdef _Stats st = _stats_start()
    cdef double e, mj, ci, cj, Ai, Aj, vr
    cdef const double* r
    cdef const double* vij
    cdef const double* Ri
    cdef const double* Rj
    cdef const int64_t* PI = A.pi
    cdef const int64_t* PJ = A.pj
    cdef double eps2 = A.eps2
    cdef bint do_M = A.do_M, do_rho = A.do_rho, compatible = A.compatible
    cdef bint linear = A.linear, quadratic = A.quadratic
    cdef double Cl = A.Cl, Cq = A.Cq
    cdef double* pacc = A.pacc
    cdef int kind = A.kind
    cdef double norm = A.norm
    cdef Py_ssize_t npairs = A.npairs
    cdef _JRows jt
    cdef double sink[48]                # node-j sums of rows that take none (never read)
    for a in range(48):
        sink[a] = 0.0
    for a in range(3):
        sV[a] = 0.0
        sX[a] = 0.0
    for a in range(9):
        sDV[a] = 0.0
        sM[a] = 0.0
    while k0 < npairs:
        nb = npairs - k0
        if nb > _BLOCK:
            nb = _BLOCK
        # stage 1: r_ij, v_ij, |eta| = h |r| for both nodes; the input record of the pair
        # _AHEAD on is asked for (the pairs' nodes are scattered: the hardware
        # prefetchers cannot guess them)
        for p in range(nb):
            k = k0 + p + _AHEAD
            k = k if k < npairs else npairs - 1
            Rj = &IN[PJ[k] * _SIN]
            prefetch(Rj)
            prefetch(&Rj[8])
            Ri = &IN[PI[k0 + p] * _SIN]
            Rj = &IN[PJ[k0 + p] * _SIN]
            for a in range(D):
                br[3 * p + a] = Ri[a] - Rj[a]
                bv[3 * p + a] = Ri[IV + a] - Rj[IV + a]
            e = _norm(&br[3 * p], D)
            be[2 * p] = Ri[IH] * e
            be[2 * p + 1] = Rj[IH] * e

        # stage 2: kernel and reciprocals, branch-free over the block (as the general loop)
        kernel_eval_block(kind, norm, 2 * nb, be, bw, bdw)
        _reciprocals(2 * nb, be, eps2, binv, bmu)

        # stage 3: the gradient factors, the viscosity and P~ + Pi/2 of both nodes
        for p in range(nb):
            Ri = &IN[PI[k0 + p] * _SIN]
            Rj = &IN[PJ[k0 + p] * _SIN]
            r = &br[3 * p]
            vij = &bv[3 * p]
            bc[2 * p] = bdw[2 * p] * binv[2 * p] * Ri[IDH2]
            bc[2 * p + 1] = bdw[2 * p + 1] * binv[2 * p + 1] * Rj[IDH2]
            vr = 0.0
            for a in range(D):
                vr = vr + vij[a] * r[a]
            _viscous_pair(vr * Ri[IH] * bmu[2 * p], vr * Rj[IH] * bmu[2 * p + 1], Ri[ICS],
                          Rj[ICS], Cl, Cq, linear, quadratic, Ri[IRHO], Rj[IRHO], Ri[IPR],
                          Rj[IPR], Ri[IRI], Rj[IRI], &bq[2 * p], &bA[2 * p])

        # stage 4: add each pair into its two nodes; node i's sums stay local over a run
        for p in range(nb):
            k = k0 + p
            i = PI[k]
            j = PJ[k]
            if i != cur:
                if cur >= 0:
                    _hydro_flush(tag, A, cur, sV, sE, sDV, sM, st, sX, 0.0)
                cur = i
                Ri = &IN[i * _SIN]
                mi = Ri[IM]
                lidi = Ri[ILID]
                for a in range(D):
                    sV[a] = 0.0
                for a in range(D * D):
                    sDV[a] = 0.0
                    sM[a] = 0.0
                sE = 0.0
                st = _stats_start()
            Rj = &IN[j * _SIN]
            mj = Rj[IM]
            r = &br[3 * p]
            vij = &bv[3 * p]
            ci = bc[2 * p]
            cj = bc[2 * p + 1]
            Ai = bA[2 * p]
            Aj = bA[2 * p + 1]
            _j_rows(&jt, A, j, D, sink)

            st = _pair_stats(st, &jt, bw[2 * p], bw[2 * p + 1], do_rho and lidi == Rj[ILID],
                             mi, mj, IN[i * _SIN + IDET], Rj[IDET], bq[2 * p], bq[2 * p + 1])
            sE = _iso_pair(D, sE, sV, sDV, sM, &jt, mi, mj, r, vij, ci, cj, Ai, Aj,
                           &pacc[k * D] if compatible else NULL, do_M)
        k0 += nb
    if cur >= 0:
        _hydro_flush(tag, A, cur, sV, sE, sDV, sM, st, sX, 0.0)


# -- scratch kept between calls: the node records of a large problem are tens of MB, and
#    a fresh allocation of that size is new memory from the system on every call (a page
#    fault on every first touch). The block is taken and given back with the GIL held,
#    so concurrent calls never share it (a second caller allocates its own).
cdef char* _scratch = NULL
cdef size_t _scratch_size = 0


cdef char* _scratch_take(size_t need, size_t* size):
    """A block of at least ``need`` bytes (its size in ``size``): the kept one if large
    enough, else a new one; NULL if the allocation fails."""
    global _scratch, _scratch_size
    cdef char* buf = _scratch
    size[0] = _scratch_size
    _scratch = NULL
    _scratch_size = 0
    if buf == NULL or size[0] < need:
        free(buf)
        buf = <char*> malloc(need)
        size[0] = need if buf != NULL else 0
        if buf != NULL:
            hint_huge_pages(buf, need)
    return buf


cdef void _scratch_give(char* buf, size_t size):
    """Keep ``buf`` for the next call (or free it if another block is kept already)."""
    global _scratch, _scratch_size
    if _scratch == NULL:
        _scratch = buf
        _scratch_size = size
    else:
        free(buf)


def sph_pairs(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind, double norm,
              const double[:, ::1] x, const double[:, ::1] v, const double[:, ::1] H,
              const double[::1] m, const double[::1] rho, const double[::1] P,
              const double[::1] cs, const double[::1] omega, const int64_t[::1] list_id,
              double Cl, double Cq, double eps2, bint linear_in_expansion,
              bint quadratic_in_expansion, bint balsara, const double[::1] fshear,
              bint limiter, const double[:, ::1] DvDxQ, double eta_crit, double eta_fold,
              double eps_tensile, double n_tensile, double WnPerh,
              bint xsph, bint compatible,
              double[:, ::1] DvDt, double[::1] DepsDt, double[:, ::1] DvDx, double[:, ::1] Mc,
              double[::1] rho_sum, double[::1] wsum, double[::1] nneigh, double[::1] max_q,
              double[:, ::1] xsph_dv, double[::1] xsph_w, double[:, ::1] pacc,
              Py_ssize_t n_positive=0, blocks=None, ghost_rows=None, int nthreads=1):
    """The SPH hydrodynamics pair loop (see the module comment for the equations).

    ``omega`` is the grad-h correction Omega (its reciprocal is taken per node, as
    ``1.0 / omega``; pass ones without grad-h). The densities of nodes ``0 ..
    n_positive-1`` are checked to be > 0 first: the return value is the first node that
    is not (NaN included), and then only the outputs' zeroing has been done; otherwise -1.

    Every output is overwritten (first zeroed, then summed over the pairs; ``max_q`` is
    the largest of 0 and the pairs' viscous pressures). ``pacc`` (npairs, dim) receives node i's
    pair acceleration when ``compatible``; ``xsph_dv``/``xsph_w`` are touched only when
    ``xsph``; ``fshear`` only when ``balsara``; ``DvDxQ`` only when ``limiter``. ``Mc``
    and ``rho_sum`` with fewer rows than nodes (pass shape ``(0, dim*dim)`` / ``(0,)``)
    are not computed: the velocity-gradient correction or the summed density is not
    wanted then.

    With ``blocks`` (``spheral._kernels._pair_blocks.pair_blocks`` of the pairs and
    ``ghost_rows``) the pass runs block by block on up to ``nthreads`` threads, the same
    sums for any thread count, and the rows flagged in ``ghost_rows`` take no pair sums
    (they are left 0).
    """
    cdef HydroPass hp = HydroPass(
        dim=dim, kind=kind, norm=norm, Cl=Cl, Cq=Cq, eps2=eps2,
        linear_in_expansion=linear_in_expansion, quadratic_in_expansion=quadratic_in_expansion,
        balsara=balsara, limiter=limiter, eta_crit=eta_crit, eta_fold=eta_fold,
        eps_tensile=eps_tensile, n_tensile=n_tensile, WnPerh=WnPerh, xsph=xsph,
        compatible=compatible)
    hp.bind(pi, pj, list_id, x, v, H, m, rho, P, cs, omega, DvDt, DepsDt, DvDx, wsum, nneigh,
            max_q, DvDxQ=DvDxQ, Mc=Mc, rho_sum=rho_sum, xsph_dv=xsph_dv, xsph_w=xsph_w)
    hp.set_fshear(fshear)
    hp.set_pacc(pacc)
    hp.set_blocks(blocks, ghost_rows, nthreads)
    return _sph_pairs(hp, n_positive)


cdef class HydroPass:
    """The hydro pair pass with its arguments prepared: options once, arrays when they change.

    A physics package builds one when its options or connectivity change, sets the arrays
    with :meth:`bind` when their storage changes (typed views are taken once there, not per
    evaluation) and calls :meth:`run` per evaluation. ``sph_pairs`` documents the
    arguments; the optional arrays are None when their feature is off (``fshear`` without
    ``balsara``, ``DvDxQ`` without ``limiter``, the XSPH sums without ``xsph``, ``pacc``
    without ``compatible``, ``Mc`` without the velocity-gradient correction and
    ``rho_sum`` without the summed density). ``fshear`` and ``pacc``, which change with
    every evaluation, are set by :meth:`set_fshear` and :meth:`set_pacc`.

    Parameters (keywords)
    ---------------------
    dim, kind, norm
        Dimension and kernel (``kernel.kind``, ``kernel.norm``).
    Cl, Cq, eps2, linear_in_expansion, quadratic_in_expansion, balsara, limiter,
    eta_crit, eta_fold
        The viscosity.
    eps_tensile, n_tensile, WnPerh
        The tensile correction.
    xsph, compatible
        The XSPH sums and the per-pair accelerations of compatible energy.
    """

    cdef int dim, kind
    cdef double norm, Cl, Cq, eps2, eta_crit, eta_fold, eps_tensile, n_tensile, WnPerh
    cdef bint linear, quadratic, balsara, limiter, xsph, compatible, bound
    cdef const int64_t[::1] pi, pj, list_id
    cdef const double[:, ::1] x, v, H, DvDxQ
    cdef const double[::1] m, rho, P, cs, omega, fshear
    cdef double[:, ::1] DvDt, DvDx, Mc, xsph_dv, pacc
    cdef double[::1] DepsDt, rho_sum, wsum, nneigh, max_q, xsph_w
    cdef object blocks, ghost_rows      # the schedule (None: one pass over every pair)
    cdef int nthreads
    cdef object _none1, _none2, _noneD    # zero-row stand-ins for the features that are off

    def __init__(self, *, int dim, int kind, double norm, double Cl, double Cq, double eps2,
                 bint linear_in_expansion, bint quadratic_in_expansion, bint balsara,
                 bint limiter, double eta_crit, double eta_fold, double eps_tensile,
                 double n_tensile, double WnPerh, bint xsph, bint compatible):
        import numpy as np
        self.dim = dim
        self.kind = kind
        self.norm = norm
        self.Cl = Cl
        self.Cq = Cq
        self.eps2 = eps2
        self.linear = linear_in_expansion
        self.quadratic = quadratic_in_expansion
        self.balsara = balsara
        self.limiter = limiter
        self.eta_crit = eta_crit
        self.eta_fold = eta_fold
        self.eps_tensile = eps_tensile
        self.n_tensile = n_tensile
        self.WnPerh = WnPerh
        self.xsph = xsph
        self.compatible = compatible
        self.bound = False
        self.blocks = None
        self.ghost_rows = None
        self.nthreads = 1
        self._none1 = np.zeros(1)
        self._none2 = np.zeros((0, dim * dim))
        self._noneD = np.zeros((1, dim))

    def options(self):
        """The options as a tuple (what a package compares to know they changed)."""
        return (self.dim, self.kind, self.norm, self.Cl, self.Cq, self.eps2, self.linear,
                self.quadratic, self.balsara, self.limiter, self.eta_crit, self.eta_fold,
                self.eps_tensile, self.n_tensile, self.WnPerh, self.xsph, self.compatible)

    def bind(self, pi, pj, list_id, x, v, H, m, rho, P, cs, omega, DvDt, DepsDt, DvDx, wsum,
             nneigh, max_q, *, fshear=None, DvDxQ=None, Mc=None, rho_sum=None,
             xsph_dv=None, xsph_w=None, pacc=None):
        """Take typed views of the arrays (``H`` and ``DvDx`` as ``(n, dim*dim)`` rows)."""
        self.pi = pi
        self.pj = pj
        self.list_id = list_id
        self.x = x
        self.v = v
        self.H = H
        self.m = m
        self.rho = rho
        self.P = P
        self.cs = cs
        self.omega = omega
        self.DvDt = DvDt
        self.DepsDt = DepsDt
        self.DvDx = DvDx
        self.wsum = wsum
        self.nneigh = nneigh
        self.max_q = max_q
        self.fshear = fshear if fshear is not None else self._none1
        self.DvDxQ = DvDxQ if DvDxQ is not None else self._none2
        self.Mc = Mc if Mc is not None else self._none2
        self.rho_sum = rho_sum if rho_sum is not None else self._none1[:0]
        self.xsph_dv = xsph_dv if xsph_dv is not None else self._noneD
        self.xsph_w = xsph_w if xsph_w is not None else self._none1
        self.pacc = pacc if pacc is not None else self._noneD
        if self.limiter and DvDxQ is None or self.xsph and (xsph_dv is None or xsph_w is None):
            self.bound = False
            raise ValueError("HydroPass.bind: an array of a feature that is on is missing")
        self.bound = True

    def set_pairs(self, pi, pj):
        """Rebind the pair list alone (a new connectivity over the same bound arrays; the
        pass checks every size when it runs)."""
        if not self.bound:
            raise ValueError("HydroPass.set_pairs: bind the arrays first")
        self.pi = pi
        self.pj = pj

    def set_blocks(self, blocks, ghost_rows, int nthreads=1):
        """Run block by block (``blocks`` from ``spheral._kernels._pair_blocks.pair_blocks``
        over the bound pairs, ``ghost_rows`` uint8 per node: 1 for a row that takes no
        pair sums) on up to ``nthreads`` threads, with the same sums for every thread
        count; ``blocks=None`` runs one pass over every pair, as before."""
        self.blocks = blocks
        self.ghost_rows = ghost_rows
        self.nthreads = max(1, nthreads)

    def set_fshear(self, fshear):
        """Rebind the Balsara shear factors (computed per evaluation)."""
        self.fshear = fshear if fshear is not None else self._none1

    def set_pacc(self, pacc):
        """Rebind the per-pair accelerations (their storage grows with the pair count)."""
        self.pacc = pacc if pacc is not None else self._noneD

    def run(self, Py_ssize_t n_positive=0):
        """The pair pass over the bound arrays; returns what ``sph_pairs`` returns."""
        if not self.bound:
            raise ValueError("HydroPass.run: bind the arrays first")
        return _sph_pairs(self, n_positive)


cdef Py_ssize_t _sph_pairs(HydroPass p, Py_ssize_t n_positive) except -2:
    # the pair pass over the arrays and options of ``p`` (sph_pairs documents them)
    cdef const int64_t[::1] pi = p.pi, pj = p.pj, list_id = p.list_id
    cdef int dim = p.dim, kind = p.kind
    cdef double norm = p.norm, Cl = p.Cl, Cq = p.Cq, eps2 = p.eps2
    cdef double eta_crit = p.eta_crit, eta_fold = p.eta_fold
    cdef double eps_tensile = p.eps_tensile, n_tensile = p.n_tensile, WnPerh = p.WnPerh
    cdef bint linear_in_expansion = p.linear, quadratic_in_expansion = p.quadratic
    cdef bint balsara = p.balsara, limiter = p.limiter, xsph = p.xsph
    cdef bint compatible = p.compatible
    cdef const double[:, ::1] x = p.x, v = p.v, H = p.H, DvDxQ = p.DvDxQ
    cdef const double[::1] m = p.m, rho = p.rho, P = p.P, cs = p.cs, omega = p.omega
    cdef const double[::1] fshear = p.fshear
    cdef double[:, ::1] DvDt = p.DvDt, DvDx = p.DvDx, Mc = p.Mc, xsph_dv = p.xsph_dv
    cdef double[:, ::1] pacc = p.pacc
    cdef double[::1] DepsDt = p.DepsDt, rho_sum = p.rho_sum, wsum = p.wsum
    cdef double[::1] nneigh = p.nneigh, max_q = p.max_q, xsph_w = p.xsph_w
    cdef Py_ssize_t n = x.shape[0], npairs = pi.shape[0]
    cdef Py_ssize_t DD = dim * dim
    cdef _Hydro A
    cdef double* prep = NULL
    cdef char* scratch = NULL
    cdef size_t size = 0
    cdef double* IN = NULL
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.sph_pairs: dim must be 1, 2 or 3, got {dim}")
    _check_rows("pj", pj.shape[0], npairs)
    for name, arr in (("x", x), ("v", v), ("DvDt", DvDt)):
        _check_rows(name, arr.shape[0], n, arr.shape[1], dim)
    for name, arr in (("H", H), ("DvDx", DvDx)):
        _check_rows(name, arr.shape[0], n, arr.shape[1], DD)
    for name, arr in (("m", m), ("rho", rho), ("P", P), ("cs", cs), ("omega", omega),
                      ("list_id", list_id), ("DepsDt", DepsDt), ("wsum", wsum),
                      ("nneigh", nneigh), ("max_q", max_q)):
        _check_rows(name, arr.shape[0], n)
    if balsara:
        _check_rows("fshear", fshear.shape[0], n)
    if limiter:
        _check_rows("DvDxQ", DvDxQ.shape[0], n, DvDxQ.shape[1], DD)
    if xsph:
        _check_rows("xsph_dv", xsph_dv.shape[0], n, xsph_dv.shape[1], dim)
        _check_rows("xsph_w", xsph_w.shape[0], n)
    if compatible:
        _check_rows("pacc", pacc.shape[0], npairs, pacc.shape[1], dim)
    A.do_M = Mc.shape[0] >= n
    A.do_rho = rho_sum.shape[0] >= n
    if A.do_M:
        _check_rows("Mc", Mc.shape[0], n, Mc.shape[1], DD)
    if n_positive < 0 or n_positive > n:
        raise ValueError(f"_sph.sph_pairs: n_positive must be in [0, {n}], got {n_positive}")
    if n == 0:
        return -1
    A.n = n
    A.npairs = npairs
    A.pi = &pi[0] if npairs else NULL
    A.pj = &pj[0] if npairs else NULL
    A.kind = kind
    A.norm = norm
    A.x = &x[0, 0]
    A.v = &v[0, 0]
    A.H = &H[0, 0]
    A.m = &m[0]
    A.rho = &rho[0]
    A.P = &P[0]
    A.cs = &cs[0]
    A.lid = &list_id[0]
    A.prep = prep
    A.Cl = Cl
    A.Cq = Cq
    A.eps2 = eps2
    A.linear = linear_in_expansion
    A.quadratic = quadratic_in_expansion
    A.balsara = balsara
    A.fshear = &fshear[0] if balsara else NULL
    A.limiter = limiter
    A.G = &DvDxQ[0, 0] if limiter else NULL
    A.eta_crit = eta_crit
    A.eta_fold = eta_fold
    A.tensile = eps_tensile != 0.0
    A.eps_tensile = eps_tensile
    A.n_tensile = n_tensile
    A.WnPerh = WnPerh
    A.xsph = xsph
    A.compatible = compatible
    A.DvDt = &DvDt[0, 0]
    A.DepsDt = &DepsDt[0]
    A.DvDx = &DvDx[0, 0]
    A.Mc = &Mc[0, 0] if A.do_M else NULL
    A.rho_sum = &rho_sum[0] if A.do_rho else NULL
    A.wsum = &wsum[0]
    A.nneigh = &nneigh[0]
    A.max_q = &max_q[0]
    A.xsph_dv = &xsph_dv[0, 0] if xsph else NULL
    A.xsph_w = &xsph_w[0] if xsph else NULL
    A.pacc = &pacc[0, 0] if compatible and npairs else NULL
    cdef _Sched S
    cdef _HydroJob J
    _sched_of(&S, p.blocks, p.ghost_rows, p.nthreads, n, npairs, "_sph.sph_pairs", &A.ghost)
    cdef bint full = balsara or limiter or A.tensile or xsph
    cdef bint iso = False, nonpositive = False, nomem = False
    cdef Py_ssize_t bad = -1
    # the isotropic lean loop (3D) needs the node records; the general loop the per-node
    # constants ``prep``. (In 2D, with 10 neighbours per node instead of 28, the record
    # loop measured no faster than the general one.)
    cdef bint try_iso = dim == 3 and not full
    if try_iso:
        scratch = _scratch_take(_SIN * n * sizeof(double) + 64, &size)
        if scratch == NULL:
            raise MemoryError(f"_sph.sph_pairs: cannot allocate the records of {n} nodes")
        IN = <double*> (scratch + (64 - (<size_t> scratch) % 64))
    else:
        prep = <double*> malloc(3 * n * sizeof(double))
        if prep == NULL:
            raise MemoryError("_sph.sph_pairs: cannot allocate scratch")
    A.prep = prep
    with nogil:
        if try_iso:
            iso = _iso_prep(<_D3*> NULL, n, &omega[0], IN, &A, n_positive, &nonpositive) == n
            if iso and not nonpositive:
                J.A = &A
                J.IN = IN
                J.dim = 3
                J.full = False
                J.iso = True
                _hydro_run(&J, &S)
            if not iso or nonpositive:
                # anisotropic H, or a density to report: the general path
                prep = <double*> malloc(3 * n * sizeof(double))
                A.prep = prep
                nomem = prep == NULL
        if (not try_iso or not iso or nonpositive) and not nomem:
            _general(dim, full, n, &omega[0], prep, &A, n_positive, &bad, &S)
    if scratch != NULL:
        _scratch_give(scratch, size)
    free(prep)
    if nomem:
        raise MemoryError("_sph.sph_pairs: cannot allocate scratch")
    return bad


def run_hydro_pass(HydroPass p, Py_ssize_t n_positive=0):
    """``p.run(n_positive)``: the entry point packages call (one name to time or trace)."""
    return p.run(n_positive)


cdef void _general(int dim, bint full, Py_ssize_t n, const double* omega, double* prep,
                   _Hydro* A, Py_ssize_t n_positive, Py_ssize_t* bad,
                   const _Sched* S) noexcept nogil:
    """The general loop (any dimension, geometry and feature set), after its node pass;
    ``bad`` is the node pass's density check (the loop is skipped if >= 0)."""
    cdef _HydroJob J
    if dim == 1:
        bad[0] = _prep_pass(<_D1*> NULL, n, omega, prep, A, n_positive)
    elif dim == 2:
        bad[0] = _prep_pass(<_D2*> NULL, n, omega, prep, A, n_positive)
    else:
        bad[0] = _prep_pass(<_D3*> NULL, n, omega, prep, A, n_positive)
    if bad[0] >= 0:
        return
    J.A = A
    J.IN = NULL
    J.dim = dim
    J.full = full
    J.iso = dim > 1 and _isotropic(dim, n, A.H)
    _hydro_run(&J, S)
