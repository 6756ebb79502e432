# The density / grad-h pair pass of the SPH package and its per-node completion, and the
# zeroth-moment pair pass of the ideal-H update.
#
# Layout as described in _sph.pyx (flat arrays over the DataBase's fluid nodes, pairs
# (i, j) once each). ``density_sum`` runs in blocks of _BLOCK pairs: stage 1 computes
# |H r| of both nodes of every pair of the block, stage 2 evaluates the kernel for the
# block in one vectorisable pass (_sph_kernel.kernel_eval_block), stage 3 adds the pairs
# into their nodes -- node i's sums in locals over its run of pairs (pairs come sorted by
# i), node j's in memory. Any pair order gives the same sums to round-off.
#
# The sums' outputs are accumulators. Asked to (``zero=True``), a pass clears them itself
# with memset just before its loop instead of the caller filling them with numpy first:
# the same lines are written again by the pair loop right after, and a memset of zero
# bits costs less than numpy's strided fill (0.0 is all zero bits in IEEE 754).
#
# ``density_nodes`` can also evaluate the node list's equation of state on the density it
# has just formed (pressure and sound speed in the same loop, instead of two more passes
# over rho and eps afterwards). The forms are those of spheral.eos, written here in the
# same order of operations as the compiled passes of _eos.pyx, so the results are the
# same bit for bit (the EOS says which form it is with ``EquationOfState.fused_form``):
#
#   kind 1, gamma law   P = clip((rho * eps) * a, p_min, p_max)   c = sqrt(max(eps, 0) * b)
#   kind 2, isothermal  P = clip(rho * a, p_min, p_max)           c = b
#
# with NaN propagated as numpy does (a NaN eps gives NaN P and c).

from libc.math cimport fabs, sqrt
from libc.stdint cimport int64_t
from libc.stdlib cimport malloc, free
from libc.string cimport memset

from spheral._kernels._sph_common cimport (
    Dim, _D1, _D2, _D3, Geo, _Iso, _Tensor, _Sched, _sched_of, _run_blocks, _BLOCK, _det,
    _block_geometry, _isotropic, _check_rows)
from spheral._kernels._sph_kernel cimport kernel_eval_block


def kernel_values(int kind, double norm, const double[::1] eta, double[::1] w, double[::1] dw):
    """``w``, ``dw`` at every ``eta`` through the pair loops' block evaluator (for tests)."""
    cdef Py_ssize_t n = eta.shape[0]
    _check_rows("w", w.shape[0], n)
    _check_rows("dw", dw.shape[0], n)
    if n == 0:
        return
    with nogil:
        kernel_eval_block(kind, norm, n, &eta[0], &w[0], &dw[0])


cdef struct _Density:
    Py_ssize_t npairs
    const int64_t* pi
    const int64_t* pj
    int kind
    double norm
    const double* x
    const double* H
    const double* m
    const int64_t* lid
    const double* det
    double* rho
    double* wsum
    double* etawsum
    double* moment              # the ideal-H zeroth moment, one node list only, or NULL
    bint scatter
    const unsigned char* ghost  # rows that take no pair sums (blocked passes), or NULL


cdef void _density_loop(const Dim* tag, const Geo* geo, _Density* A) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t k0 = 0, nb, p, k
    cdef int64_t i, j, cur = -1, lidi = 0
    cdef double eta[2 * _BLOCK]         # eta_i, eta_j of pair p at 2p, 2p + 1
    cdef double w[2 * _BLOCK]
    cdef double dw[2 * _BLOCK]
    cdef double mi = 0.0, deti = 0.0, sr = 0.0, sw = 0.0, sew = 0.0
    cdef const int64_t* pi = A.pi
    cdef const int64_t* pj = A.pj
    cdef const double* x = A.x
    cdef const double* H = A.H
    cdef const double* m = A.m
    cdef const int64_t* lid = A.lid
    cdef const double* det = A.det
    cdef double* rho = A.rho
    cdef double* wsum = A.wsum
    cdef double* etawsum = A.etawsum
    cdef double* moment = A.moment
    cdef bint scatter = A.scatter
    cdef const unsigned char* ghost = A.ghost
    cdef double sink[3]                 # node-j sums of rows that take none (never read)
    cdef double* jr
    cdef double* jw
    cdef double* je
    sink[0] = 0.0
    sink[1] = 0.0
    sink[2] = 0.0
    while k0 < A.npairs:
        nb = A.npairs - k0
        if nb > _BLOCK:
            nb = _BLOCK
        _block_geometry(tag, geo, nb, &pi[k0], &pj[k0], x, H, NULL, NULL, eta)
        kernel_eval_block(A.kind, A.norm, 2 * nb, eta, w, dw)
        for p in range(nb):
            k = k0 + p
            i = pi[k]
            j = pj[k]
            if i != cur:
                if cur >= 0:
                    rho[cur] += sr
                    wsum[cur] += sw
                    etawsum[cur] += sew
                cur = i
                mi = m[i]
                deti = det[i]
                lidi = lid[i]
                sr = 0.0
                sw = 0.0
                sew = 0.0
            if ghost != NULL and ghost[j]:
                jr = &sink[0]
                jw = &sink[1]
                je = &sink[2]
            else:
                jr = &rho[j]
                jw = &wsum[j]
                je = &etawsum[j]
            sw += w[2 * p]
            jw[0] += w[2 * p + 1]
            sew += eta[2 * p] * dw[2 * p]
            je[0] += eta[2 * p + 1] * dw[2 * p + 1]
            if moment != NULL:
                # zeroth_moment_sum's additions, in its order (the same pairs and blocks)
                moment[i] += fabs(dw[2 * p])
                if ghost == NULL or not ghost[j]:
                    moment[j] += fabs(dw[2 * p + 1])
            if lidi == lid[j]:
                if scatter:
                    sr += m[j] * w[2 * p + 1] * det[j]
                    jr[0] += mi * w[2 * p] * deti
                else:
                    sr += m[j] * w[2 * p] * deti
                    jr[0] += mi * w[2 * p + 1] * det[j]
        k0 += nb
    if cur >= 0:
        rho[cur] += sr
        wsum[cur] += sw
        etawsum[cur] += sew


cdef struct _DensityJob:
    const _Density* A
    int dim
    bint iso


cdef void _density_block(const void* job, Py_ssize_t k0, Py_ssize_t k1) noexcept nogil:
    # the density loop of the job's dimension and geometry over pairs k0 .. k1 - 1
    cdef const _DensityJob* J = <const _DensityJob*> job
    cdef _Density B = J.A[0]
    B.pi = J.A.pi + k0
    B.pj = J.A.pj + k0
    B.npairs = k1 - k0
    if J.dim == 1:
        _density_loop(<_D1*> NULL, <_Tensor*> NULL, &B)
    elif J.dim == 2:
        if J.iso:
            _density_loop(<_D2*> NULL, <_Iso*> NULL, &B)
        else:
            _density_loop(<_D2*> NULL, <_Tensor*> NULL, &B)
    else:
        if J.iso:
            _density_loop(<_D3*> NULL, <_Iso*> NULL, &B)
        else:
            _density_loop(<_D3*> NULL, <_Tensor*> NULL, &B)


cdef void _det_pass(const Dim* tag, Py_ssize_t n, const double* H, double* out) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t i
    for i in range(n):
        out[i] = _det(&H[i * D * D], D)


def density_sum(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind, double norm,
                const double[:, ::1] x, const double[:, ::1] H, const double[::1] m,
                const int64_t[::1] list_id,
                double[::1] rho, double[::1] wsum, double[::1] etawsum, bint scatter=False,
                bint zero=False, double[::1] det_out=None, blocks=None, ghost_rows=None,
                int nthreads=1, double[::1] moment=None):
    """Pair sums for the SPH density and the grad-h correction (self terms excluded).

    Accumulates ``wsum_i += w(eta_i)``, ``etawsum_i += eta_i w'(eta_i)`` and (same node
    list only) ``rho_i += m_j w(eta_i) detH_i`` into both nodes of each pair, with
    ``eta_i = |H_i r_ij|``; with ``scatter`` the density takes the neighbour's smoothing
    scale instead, ``rho_i += m_j w(eta_j) detH_j`` (Spheral's computeSPHSumMassDensity).
    With ``zero`` the three outputs are set to 0 first (every row, also without pairs).
    ``det_out`` (length n), when given, receives det H of every node (the pass's own
    scratch otherwise), for :func:`density_nodes` to take instead of H.

    With ``blocks`` (``spheral._kernels._pair_blocks.pair_blocks``) the pass runs block by
    block on up to ``nthreads`` threads with the same sums for any thread count; the rows
    flagged in ``ghost_rows`` take no pair sums.

    ``moment`` (length n), when given, also receives the ideal-H zeroth moment of
    :func:`zeroth_moment_sum` from the same kernel values, bit for bit what that pass gives
    (set to 0 first with ``zero``). Only for pairs within one node list: it has no
    cross-list weights.
    """
    cdef Py_ssize_t n = x.shape[0], npairs = pi.shape[0]
    cdef _Density A
    cdef _Sched S
    cdef double* det = NULL
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.density_sum: dim must be 1, 2 or 3, got {dim}")
    _check_rows("pj", pj.shape[0], npairs)
    _check_rows("x", x.shape[0], n, x.shape[1], dim)
    _check_rows("H", H.shape[0], n, H.shape[1], dim * dim)
    for name, arr in (("m", m), ("list_id", list_id), ("rho", rho), ("wsum", wsum),
                      ("etawsum", etawsum)):
        _check_rows(name, arr.shape[0], n)
    if zero and n > 0:
        with nogil:
            memset(&rho[0], 0, n * sizeof(double))
            memset(&wsum[0], 0, n * sizeof(double))
            memset(&etawsum[0], 0, n * sizeof(double))
    if moment is not None:
        _check_rows("moment", moment.shape[0], n)
        if zero and n > 0:
            with nogil:
                memset(&moment[0], 0, n * sizeof(double))
    cdef bint own_det = det_out is None
    if not own_det:
        _check_rows("det_out", det_out.shape[0], n)
    if n == 0 or (npairs == 0 and own_det):
        return
    if own_det:
        det = <double*> malloc(n * sizeof(double))
        if det == NULL:
            raise MemoryError("_sph.density_sum: cannot allocate scratch")
    else:
        det = &det_out[0]
    A.npairs = npairs
    A.pi = &pi[0] if npairs > 0 else NULL
    A.pj = &pj[0] if npairs > 0 else NULL
    A.kind = kind
    A.norm = norm
    A.x = &x[0, 0]
    A.H = &H[0, 0]
    A.m = &m[0]
    A.lid = &list_id[0]
    A.det = det
    A.rho = &rho[0]
    A.wsum = &wsum[0]
    A.etawsum = &etawsum[0]
    A.moment = &moment[0] if moment is not None else NULL
    A.scatter = scatter
    _sched_of(&S, blocks, ghost_rows, nthreads, n, npairs, "_sph.density_sum", &A.ghost)
    cdef _DensityJob J
    J.A = &A
    J.dim = dim
    with nogil:
        J.iso = _isotropic(dim, n, A.H)
        if dim == 1:
            _det_pass(<_D1*> NULL, n, A.H, det)
        elif dim == 2:
            _det_pass(<_D2*> NULL, n, A.H, det)
        else:
            _det_pass(<_D3*> NULL, n, A.H, det)
        _run_blocks(&S, _density_block, &J, npairs)
    if own_det:
        free(det)


cdef enum:
    _EOS_NONE = 0
    _EOS_GAMMA_LAW = 1
    _EOS_ISOTHERMAL = 2


cdef struct _EOSForm:
    int kind
    double a
    double b
    double p_min
    double p_max
    const double* eps       # per internal node of the list, like rho_out
    double* P
    double* cs


cdef inline void _eos_at(const _EOSForm* E, Py_ssize_t ii, double r) noexcept nogil:
    # pressure and sound speed of node ii at density r (the forms in the header)
    cdef double e, p
    if E.kind == _EOS_GAMMA_LAW:
        e = E.eps[ii]
        p = (r * e) * E.a
        if p < E.p_min:
            p = E.p_min
        elif p > E.p_max:
            p = E.p_max
        E.P[ii] = p
        if not (e > 0.0 or e != e):
            e = 0.0
        E.cs[ii] = sqrt(e * E.b)
    else:
        p = r * E.a
        if p < E.p_min:
            p = E.p_min
        elif p > E.p_max:
            p = E.p_max
        E.P[ii] = p
        E.cs[ii] = E.b


cdef void _density_nodes(const Dim* tag, Py_ssize_t start, Py_ssize_t n, double w0,
                         const double* m, const double* H, const double* rho_pairs,
                         const double* wsum, const double* etawsum, double rho_min,
                         double rho_max, bint do_rho, bint do_omega, double* rho_out,
                         double* omega_out, const _EOSForm* E, const double* det) noexcept nogil:
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t ii, i
    cdef double r, om
    cdef bint do_eos = E.kind != _EOS_NONE
    for ii in range(n):
        i = start + ii
        if do_rho:
            if det != NULL:
                r = rho_pairs[i] + m[i] * w0 * det[i]
            else:
                r = rho_pairs[i] + m[i] * w0 * _det(&H[i * D * D], D)
            r = rho_min if r < rho_min else r
            r = rho_max if r > rho_max else r
            rho_out[ii] = r
            if do_eos:
                _eos_at(E, ii, r)
        if do_omega:
            om = -etawsum[i] / (D * (wsum[i] + w0))
            omega_out[ii] = om if om > 1.0e-30 else 1.0


def density_nodes(Py_ssize_t start, Py_ssize_t n, int dim, double w0, const double[::1] m,
                  const double[:, ::1] H, const double[::1] rho_pairs, const double[::1] wsum,
                  const double[::1] etawsum, double rho_min, double rho_max, bint do_rho,
                  bint do_omega, double[::1] rho_out, double[::1] omega_out,
                  eos=None, const double[::1] eps=None, double[::1] P_out=None,
                  double[::1] cs_out=None, const double[::1] det=None):
    """Finish the density and grad-h sums of :func:`density_sum` for ``n`` nodes.

    For flat nodes ``i = start .. start+n-1`` (one node list's internal nodes) writes
    ``rho_out[i - start] = clip(rho_pairs_i + m_i w0 detH_i, rho_min, rho_max)`` (when
    ``do_rho``) and ``omega_out[i - start] = -etawsum_i / (dim (wsum_i + w0))``, or 1
    where that is not above 1e-30 (when ``do_omega``; Spheral's
    computeSPHOmegaGradhCorrection). Disabled outputs may have length 0.

    With ``eos`` = ``(kind, a, b, p_min, p_max)`` (``EquationOfState.fused_form``; needs
    ``do_rho``) it also writes ``P_out`` and ``cs_out`` (length ``n``) from the new density
    and ``eps`` (length ``n``, the list's specific thermal energy), by the forms in this
    module's header. ``det`` (det H of every flat node, :func:`density_sum`'s
    ``det_out``) replaces the determinants of ``H`` (then unused, and may have no rows).
    """
    cdef Py_ssize_t total = start + n
    cdef _EOSForm E
    E.kind = _EOS_NONE
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.density_nodes: dim must be 1, 2 or 3, got {dim}")
    if eos is not None:
        kind, E.a, E.b, E.p_min, E.p_max = eos
        if kind not in (_EOS_GAMMA_LAW, _EOS_ISOTHERMAL):
            raise ValueError(f"_sph.density_nodes: unknown equation-of-state form {kind!r}")
        if not do_rho:
            raise ValueError("_sph.density_nodes: the equation of state needs do_rho")
        if eps is None or P_out is None or cs_out is None:
            raise ValueError("_sph.density_nodes: the equation of state needs eps, P_out and "
                             "cs_out")
        E.kind = kind
    if n <= 0:
        return
    if start < 0:
        raise ValueError(f"_sph.density_nodes: start must be >= 0, got {start}")
    cdef const double* pdet = NULL
    cdef const double* pH = NULL
    if det is None:
        _check_rows("H", H.shape[0], total, H.shape[1], dim * dim)
        pH = &H[0, 0]
    else:
        _check_rows("det", det.shape[0], total)
        pdet = &det[0]
    for name, arr in (("m", m), ("rho_pairs", rho_pairs), ("wsum", wsum), ("etawsum", etawsum)):
        _check_rows(name, arr.shape[0], total)
    if do_rho:
        _check_rows("rho_out", rho_out.shape[0], n)
    if do_omega:
        _check_rows("omega_out", omega_out.shape[0], n)
    if E.kind != _EOS_NONE:
        for name, arr in (("eps", eps), ("P_out", P_out), ("cs_out", cs_out)):
            _check_rows(name, arr.shape[0], n)
        E.eps = &eps[0]
        E.P = &P_out[0]
        E.cs = &cs_out[0]
    cdef double* ro = &rho_out[0] if do_rho else NULL
    cdef double* oo = &omega_out[0] if do_omega else NULL
    with nogil:
        if dim == 1:
            _density_nodes(<_D1*> NULL, start, n, w0, &m[0], pH, &rho_pairs[0], &wsum[0],
                           &etawsum[0], rho_min, rho_max, do_rho, do_omega, ro, oo, &E, pdet)
        elif dim == 2:
            _density_nodes(<_D2*> NULL, start, n, w0, &m[0], pH, &rho_pairs[0], &wsum[0],
                           &etawsum[0], rho_min, rho_max, do_rho, do_omega, ro, oo, &E, pdet)
        else:
            _density_nodes(<_D3*> NULL, start, n, w0, &m[0], pH, &rho_pairs[0], &wsum[0],
                           &etawsum[0], rho_min, rho_max, do_rho, do_omega, ro, oo, &E, pdet)


# == the zeroth moment of the ideal-H update =================================================

cdef struct _Moment:
    Py_ssize_t npairs
    const int64_t* pi
    const int64_t* pj
    int kind
    double norm
    const double* x
    const double* H
    const double* m
    const double* rho
    const int64_t* lid
    double* moment
    const unsigned char* ghost  # rows that take no pair sums (blocked passes), or NULL


cdef void _moment_loop(const Dim* tag, const Geo* geo, const _Moment* A) noexcept nogil:
    cdef Py_ssize_t k0 = 0, nb, p
    cdef int64_t i, j
    cdef double eta[2 * _BLOCK]
    cdef double w[2 * _BLOCK]
    cdef double dw[2 * _BLOCK]
    cdef double gi, gj, f
    cdef Py_ssize_t npairs = A.npairs
    cdef const int64_t* pi = A.pi
    cdef const int64_t* pj = A.pj
    cdef int kind = A.kind
    cdef double norm = A.norm
    cdef const double* x = A.x
    cdef const double* H = A.H
    cdef const double* m = A.m
    cdef const double* rho = A.rho
    cdef const int64_t* lid = A.lid
    cdef double* moment = A.moment
    cdef const unsigned char* ghost = A.ghost
    while k0 < npairs:
        nb = npairs - k0
        if nb > _BLOCK:
            nb = _BLOCK
        _block_geometry(tag, geo, nb, &pi[k0], &pj[k0], x, H, NULL, NULL, eta)
        kernel_eval_block(kind, norm, 2 * nb, eta, w, dw)
        for p in range(nb):
            i = pi[k0 + p]
            j = pj[k0 + p]
            gi = fabs(dw[2 * p])
            gj = fabs(dw[2 * p + 1])
            if lid[i] != lid[j]:
                f = m[j] * rho[i] / (m[i] * rho[j])
                gi = gi * f
                gj = gj / f
            moment[i] += gi
            if ghost == NULL or not ghost[j]:
                moment[j] += gj
        k0 += nb


cdef struct _MomentJob:
    const _Moment* A
    int dim
    bint iso


cdef void _moment_block(const void* job, Py_ssize_t k0, Py_ssize_t k1) noexcept nogil:
    # the moment loop of the job's dimension and geometry over pairs k0 .. k1 - 1
    cdef const _MomentJob* J = <const _MomentJob*> job
    cdef _Moment B = J.A[0]
    B.pi = J.A.pi + k0
    B.pj = J.A.pj + k0
    B.npairs = k1 - k0
    if J.dim == 1:
        _moment_loop(<_D1*> NULL, <_Tensor*> NULL, &B)
    elif J.dim == 2:
        if J.iso:
            _moment_loop(<_D2*> NULL, <_Iso*> NULL, &B)
        else:
            _moment_loop(<_D2*> NULL, <_Tensor*> NULL, &B)
    else:
        if J.iso:
            _moment_loop(<_D3*> NULL, <_Iso*> NULL, &B)
        else:
            _moment_loop(<_D3*> NULL, <_Tensor*> NULL, &B)


def zeroth_moment_sum(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind,
                      double norm, const double[:, ::1] x, const double[:, ::1] H,
                      const double[::1] m, const double[::1] rho, const int64_t[::1] list_id,
                      double[::1] moment, bint zero=False, blocks=None, ghost_rows=None,
                      int nthreads=1):
    """Pair sums of the ideal-H zeroth moment, ``psi_i = sum_j f_ij |w'(eta_i)|``.

    Accumulates into both nodes of each pair, with ``eta_i = |H_i r_ij|`` (each node's
    own smoothing scale) and ``f_ij = 1`` within a node list, ``m_j rho_i / (m_i rho_j)``
    across lists (its inverse for node j): Spheral's SPH ideal-H moment, as
    spheral.physics.smoothing_scale.zeroth_moment computes it. With ``zero`` the moments
    are set to 0 first (every row, also without pairs). ``blocks``, ``ghost_rows`` and
    ``nthreads`` as in :func:`density_sum`.
    """
    cdef Py_ssize_t n = x.shape[0], npairs = pi.shape[0]
    cdef _Moment A
    cdef _Sched S
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.zeroth_moment_sum: dim must be 1, 2 or 3, got {dim}")
    _check_rows("pj", pj.shape[0], npairs)
    _check_rows("x", x.shape[0], n, x.shape[1], dim)
    _check_rows("H", H.shape[0], n, H.shape[1], dim * dim)
    for name, arr in (("m", m), ("rho", rho), ("list_id", list_id), ("moment", moment)):
        _check_rows(name, arr.shape[0], n)
    if zero and n > 0:
        with nogil:
            memset(&moment[0], 0, n * sizeof(double))
    if npairs == 0 or n == 0:
        return
    cdef _MomentJob J
    A.npairs = npairs
    A.pi = &pi[0]
    A.pj = &pj[0]
    A.kind = kind
    A.norm = norm
    A.x = &x[0, 0]
    A.H = &H[0, 0]
    A.m = &m[0]
    A.rho = &rho[0]
    A.lid = &list_id[0]
    A.moment = &moment[0]
    _sched_of(&S, blocks, ghost_rows, nthreads, n, npairs, "_sph.zeroth_moment_sum", &A.ghost)
    J.A = &A
    J.dim = dim
    with nogil:
        J.iso = _isotropic(dim, n, &H[0, 0])
        _run_blocks(&S, _moment_block, &J, npairs)
