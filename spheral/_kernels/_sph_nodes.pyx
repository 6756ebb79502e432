# The per-node completion of the hydrodynamics pass and the compatible-energy pair pass.
#
# Layout as described in _sph.pyx. ``finish_nodes`` runs over one node list's internal
# nodes after the pair pass; ``compatible_energy`` is the pair pass of the compatible
# specific-energy update (node i's share summed in a local over its run of pairs). With one
# node list it also applies the increment eps += multiplier * rate to the internal nodes,
# "check, then write" as spheral._kernels._policy_ops.increment (same expression, so the same
# bits): a first pass sums x - x of every new value in eight independent chains (+0.0 for a
# finite x, NaN otherwise), and only if all are zero does a second pass store, so a
# non-finite result leaves eps as it was. The rate buffer is zeroed by the call itself
# (memset) instead of by a numpy fill before it.

from libc.math cimport sqrt, fabs, isfinite, HUGE_VAL
from libc.stdint cimport int64_t
from libc.string cimport memset
from cython.parallel cimport prange

from spheral._kernels._sph_common cimport (
    Dim, _D1, _D2, _D3, _Sched, _sched_of, _run_blocks, _det, _inverse, _max, _times,
    _check_rows)


cdef inline void _votes_of(const int D, Py_ssize_t i, const double* H, const double* rho,
                           const double* cs, const double* DvDx, const double* DvDt,
                           const double* max_q, double cfl, double* out) noexcept nogil:
    # the four time-step votes of node i, as the node pass defines them (the loop ranks
    # nodes by division-free keys; the winners' votes come from here)
    cdef int a
    cdef double tr = 0.0, divv = 0.0, amag = 0.0, h, rinv, tiny = 1.0e-30
    for a in range(D):
        divv = divv + DvDx[i * D * D + a * D + a]
        tr = tr + H[i * D * D + a * D + a]
        amag = amag + DvDt[i * D + a] * DvDt[i * D + a]
    amag = sqrt(amag)
    h = D / tr
    rinv = 1.0 / rho[i]
    out[0] = cfl * h / _max(cs[i], tiny)
    out[1] = cfl * h / _max(cs[i] + sqrt(_max(max_q[i], 0.0) * rinv), tiny)
    out[2] = cfl / _max(fabs(divv), tiny)
    out[3] = cfl * sqrt(h / _max(amag, tiny))


cdef void _finish_loop(const Dim* tag, Py_ssize_t start, Py_ssize_t n, double w0,
                       bint correct_gradient, double min_neighbors, const double* v,
                       const double* H, const double* m, const double* rho, const double* cs,
                       const double* nneigh, const double* Mc, double* DvDx, double* DrhoDt,
                       double* DxDt, bint xsph, const double* xsph_dv, const double* xsph_w,
                       double* rho_sum, bint add_self_density, const double* DvDt,
                       const double* max_q, double* best_key,
                       Py_ssize_t* best_node) noexcept nogil:
    # The votes are ranked by keys that grow as the vote shrinks and need no division:
    # with h = D / tr(H) (tr(H) > 0),
    #   Courant        cfl h / c                 <->  tr c
    #   viscous        cfl h / (c + sqrt(q/rho)) <->  tr (c + sqrt(q/rho))
    #   divergence     cfl / |div v|             <->  |div v|
    #   acceleration   cfl sqrt(h / |a|)         <->  tr^2 |a|^2
    # (each with the same floor as the vote), and only the four winners' votes are
    # computed (_votes_of, by the caller, from best_key / best_node: each key's largest
    # value over these nodes and the first node that has it). Six divisions and two
    # square roots per node would otherwise keep the divider busy for most of the pass.
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t ii, i
    cdef int a
    cdef double Minv[9]
    cdef double s, tr, detH, divv, asq, rinv, key, tiny = 1.0e-30
    cdef double k0 = -HUGE_VAL, k1 = -HUGE_VAL, k2 = -HUGE_VAL, k3 = -HUGE_VAL
    cdef Py_ssize_t w0_ = -1, w1_ = -1, w2_ = -1, w3_ = -1
    cdef double* g
    for ii in range(n):
        i = start + ii
        g = &DvDx[i * D * D]
        detH = _det(&H[i * D * D], D)
        rinv = 1.0 / rho[i]
        if add_self_density:
            rho_sum[i] += m[i] * w0 * detH
        if (correct_gradient and nneigh[i] > min_neighbors
                and _inverse(&Mc[i * D * D], Minv, D, 1.0e-10)):
            _times(g, Minv, D)
        else:
            for a in range(D * D):
                g[a] = g[a] * rinv
        divv = 0.0
        tr = 0.0
        asq = 0.0
        for a in range(D):
            divv = divv + g[a * D + a]
            tr = tr + H[i * D * D + a * D + a]
            asq = asq + DvDt[i * D + a] * DvDt[i * D + a]
        DrhoDt[i] = -rho[i] * divv
        if xsph:
            s = xsph_w[i] + m[i] * rinv * w0 * detH
            for a in range(D):
                DxDt[i * D + a] = v[i * D + a] + xsph_dv[i * D + a] / _max(s, tiny)
        else:
            for a in range(D):
                DxDt[i * D + a] = v[i * D + a]

        # time-step vote keys (first node wins ties, as for the votes)
        key = tr * _max(cs[i], tiny)
        if key > k0:
            k0 = key
            w0_ = i
        key = tr * _max(cs[i] + sqrt(_max(max_q[i], 0.0) * rinv), tiny)
        if key > k1:
            k1 = key
            w1_ = i
        key = _max(fabs(divv), tiny)
        if key > k2:
            k2 = key
            w2_ = i
        key = _max(asq, tiny * tiny) * (tr * tr)
        if key > k3:
            k3 = key
            w3_ = i
    best_key[0], best_key[1], best_key[2], best_key[3] = k0, k1, k2, k3
    best_node[0], best_node[1], best_node[2], best_node[3] = w0_, w1_, w2_, w3_


def finish_nodes(Py_ssize_t start, Py_ssize_t n, int dim, double w0, bint correct_gradient,
                 double min_neighbors, const double[:, ::1] v, const double[:, ::1] H,
                 const double[::1] m, const double[::1] rho, const double[::1] cs,
                 const double[::1] nneigh, const double[:, ::1] Mc, double[:, ::1] DvDx,
                 double[::1] DrhoDt, double[:, ::1] DxDt, bint xsph,
                 const double[:, ::1] xsph_dv, const double[::1] xsph_w,
                 double[::1] rho_sum, bint add_self_density,
                 const double[:, ::1] DvDt, const double[::1] max_q, double cfl,
                 double[::1] dt_out, int64_t[::1] arg_out, int nthreads=1):
    """Per-node completion for internal nodes ``start .. start+n-1`` of one node list.

    Applies the linear velocity-gradient correction (``DvDx M^-1`` where M is well
    conditioned, else ``DvDx / rho``), the continuity equation ``DrhoDt = -rho tr(DvDx)``,
    ``DxDt = v`` (+ the XSPH correction), adds the density self term, and finds the
    smallest time-step votes: ``dt_out[0..3]`` = sound-speed Courant, viscous,
    velocity-divergence and acceleration limits (``arg_out`` the flat node of each).
    ``Mc`` is read only when ``correct_gradient``, ``xsph_dv``/``xsph_w`` only when
    ``xsph``, ``rho_sum`` only when ``add_self_density``.

    Nodes are ranked by division-free keys of the votes (see ``_finish_loop``; they
    assume ``tr(H) > 0``) and each winner's vote is then computed from its formula, so a
    vote is bit for bit the formula's value at the node named; where two nodes' votes
    differ by a rounding error the one named may be either. The nodes are cut into runs
    of at least 4096 on up to ``nthreads`` threads, with the same results on any count.
    """
    cdef FinishPass fp = FinishPass(dim=dim, w0=w0, correct_gradient=correct_gradient,
                                    min_neighbors=min_neighbors, xsph=xsph,
                                    add_self_density=add_self_density, cfl=cfl)
    fp.bind(v, H, m, rho, cs, nneigh, DvDx, DrhoDt, DxDt, DvDt, max_q, Mc=Mc,
            xsph_dv=xsph_dv, xsph_w=xsph_w, rho_sum=rho_sum)
    _finish(fp, start, n, dt_out, arg_out, nthreads)


cdef class FinishPass:
    """The per-node completion of the hydro pass (``finish_nodes``) with its arguments
    prepared: options once, arrays when their storage changes (:meth:`bind`); ``run``
    per node list and evaluation. ``Mc``, ``xsph_dv``/``xsph_w`` and ``rho_sum`` are None
    when their feature is off."""

    cdef int dim
    cdef double w0, min_neighbors, cfl
    cdef bint correct_gradient, xsph, add_self_density, bound
    cdef const double[:, ::1] v, H, Mc, xsph_dv, DvDt
    cdef const double[::1] m, rho, cs, nneigh, xsph_w, max_q
    cdef double[:, ::1] DvDx, DxDt
    cdef double[::1] DrhoDt, rho_sum
    cdef object _none1, _none2, _noneD

    def __init__(self, *, int dim, double w0, bint correct_gradient, double min_neighbors,
                 bint xsph, bint add_self_density, double cfl):
        import numpy as np
        self.dim = dim
        self.w0 = w0
        self.correct_gradient = correct_gradient
        self.min_neighbors = min_neighbors
        self.xsph = xsph
        self.add_self_density = add_self_density
        self.cfl = cfl
        self.bound = False
        self._none1 = np.zeros(0)
        self._none2 = np.zeros((0, dim * dim))
        self._noneD = np.zeros((0, dim))

    def options(self):
        """The options as a tuple (what a package compares to know they changed)."""
        return (self.dim, self.w0, self.correct_gradient, self.min_neighbors, self.xsph,
                self.add_self_density, self.cfl)

    def bind(self, v, H, m, rho, cs, nneigh, DvDx, DrhoDt, DxDt, DvDt, max_q, *, Mc=None,
             xsph_dv=None, xsph_w=None, rho_sum=None):
        """Take typed views of the arrays (``H``, ``DvDx`` and ``Mc`` as ``(n, dim*dim)``)."""
        if (self.correct_gradient and Mc is None or self.xsph and (xsph_dv is None or
                                                                  xsph_w is None)
                or self.add_self_density and rho_sum is None):
            self.bound = False
            raise ValueError("FinishPass.bind: an array of a feature that is on is missing")
        self.v = v
        self.H = H
        self.m = m
        self.rho = rho
        self.cs = cs
        self.nneigh = nneigh
        self.DvDx = DvDx
        self.DrhoDt = DrhoDt
        self.DxDt = DxDt
        self.DvDt = DvDt
        self.max_q = max_q
        self.Mc = Mc if Mc is not None else self._none2
        self.xsph_dv = xsph_dv if xsph_dv is not None else self._noneD
        self.xsph_w = xsph_w if xsph_w is not None else self._none1
        self.rho_sum = rho_sum if rho_sum is not None else self._none1
        self.bound = True

    def run(self, Py_ssize_t start, Py_ssize_t n, double[::1] dt_out, int64_t[::1] arg_out,
            int nthreads=1):
        """The per-node completion of internal nodes ``start .. start+n-1`` (``finish_nodes``
        documents it) on up to ``nthreads`` threads."""
        if not self.bound:
            raise ValueError("FinishPass.run: bind the arrays first")
        _finish(self, start, n, dt_out, arg_out, nthreads)


cdef enum:
    # fewest nodes per thread of the per-node completion, and most runs of one pass (more
    # threads than that share them)
    _FINISH_NODES_PER_THREAD = 4096
    _FINISH_MAX_RUNS = 64


cdef struct _FinishJob:
    int dim
    double w0, min_neighbors
    bint correct_gradient, xsph, add_self_density
    const double* v
    const double* H
    const double* m
    const double* rho
    const double* cs
    const double* nneigh
    const double* Mc
    double* DvDx
    double* DrhoDt
    double* DxDt
    const double* xsph_dv
    const double* xsph_w
    double* rho_sum
    const double* DvDt
    const double* max_q


cdef void _finish_range(const _FinishJob* J, Py_ssize_t start, Py_ssize_t n, double* keys,
                        Py_ssize_t* nodes) noexcept nogil:
    # _finish_loop of the job's dimension over nodes start .. start + n - 1
    if J.dim == 1:
        _finish_loop(<_D1*> NULL, start, n, J.w0, J.correct_gradient, J.min_neighbors, J.v,
                     J.H, J.m, J.rho, J.cs, J.nneigh, J.Mc, J.DvDx, J.DrhoDt, J.DxDt, J.xsph,
                     J.xsph_dv, J.xsph_w, J.rho_sum, J.add_self_density, J.DvDt, J.max_q,
                     keys, nodes)
    elif J.dim == 2:
        _finish_loop(<_D2*> NULL, start, n, J.w0, J.correct_gradient, J.min_neighbors, J.v,
                     J.H, J.m, J.rho, J.cs, J.nneigh, J.Mc, J.DvDx, J.DrhoDt, J.DxDt, J.xsph,
                     J.xsph_dv, J.xsph_w, J.rho_sum, J.add_self_density, J.DvDt, J.max_q,
                     keys, nodes)
    else:
        _finish_loop(<_D3*> NULL, start, n, J.w0, J.correct_gradient, J.min_neighbors, J.v,
                     J.H, J.m, J.rho, J.cs, J.nneigh, J.Mc, J.DvDx, J.DrhoDt, J.DxDt, J.xsph,
                     J.xsph_dv, J.xsph_w, J.rho_sum, J.add_self_density, J.DvDt, J.max_q,
                     keys, nodes)


cdef int _finish(FinishPass p, Py_ssize_t start, Py_ssize_t n, double[::1] dt_out,
                 int64_t[::1] arg_out, int nthreads=1) except -1:
    cdef int dim = p.dim
    cdef double w0 = p.w0, min_neighbors = p.min_neighbors, cfl = p.cfl
    cdef bint correct_gradient = p.correct_gradient, xsph = p.xsph
    cdef bint add_self_density = p.add_self_density
    cdef const double[:, ::1] v = p.v, H = p.H, Mc = p.Mc, xsph_dv = p.xsph_dv, DvDt = p.DvDt
    cdef const double[::1] m = p.m, rho = p.rho, cs = p.cs, nneigh = p.nneigh
    cdef const double[::1] xsph_w = p.xsph_w, max_q = p.max_q
    cdef double[:, ::1] DvDx = p.DvDx, DxDt = p.DxDt
    cdef double[::1] DrhoDt = p.DrhoDt, rho_sum = p.rho_sum
    cdef Py_ssize_t total = start + n
    cdef Py_ssize_t DD = dim * dim
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.finish_nodes: dim must be 1, 2 or 3, got {dim}")
    if n <= 0:
        return 0
    if start < 0:
        raise ValueError(f"_sph.finish_nodes: start must be >= 0, got {start}")
    for name, arr in (("v", v), ("DxDt", DxDt), ("DvDt", DvDt)):
        _check_rows(name, arr.shape[0], total, arr.shape[1], dim)
    for name, arr in (("H", H), ("DvDx", DvDx)):
        _check_rows(name, arr.shape[0], total, arr.shape[1], DD)
    for name, arr in (("m", m), ("rho", rho), ("cs", cs), ("nneigh", nneigh),
                      ("DrhoDt", DrhoDt), ("max_q", max_q)):
        _check_rows(name, arr.shape[0], total)
    if correct_gradient:
        _check_rows("Mc", Mc.shape[0], total, Mc.shape[1], DD)
    if xsph:
        _check_rows("xsph_dv", xsph_dv.shape[0], total, xsph_dv.shape[1], dim)
        _check_rows("xsph_w", xsph_w.shape[0], total)
    if add_self_density:
        _check_rows("rho_sum", rho_sum.shape[0], total)
    _check_rows("dt_out", dt_out.shape[0], 4)
    _check_rows("arg_out", arg_out.shape[0], 4)
    cdef const double* pM = &Mc[0, 0] if correct_gradient else NULL
    cdef const double* pxv = &xsph_dv[0, 0] if xsph else NULL
    cdef const double* pxw = &xsph_w[0] if xsph else NULL
    cdef double* prs = &rho_sum[0] if add_self_density else NULL
    cdef Py_ssize_t nch = n // _FINISH_NODES_PER_THREAD, c, q, i0, i1
    cdef double keys[4 * _FINISH_MAX_RUNS]
    cdef Py_ssize_t nodes[4 * _FINISH_MAX_RUNS]
    cdef double vote[4]
    cdef double best
    cdef Py_ssize_t winner
    nch = nch if nch < nthreads else nthreads
    nch = nch if nch < _FINISH_MAX_RUNS else _FINISH_MAX_RUNS
    nch = nch if nch > 1 else 1
    cdef _FinishJob J
    J.dim = dim
    J.w0 = w0
    J.correct_gradient = correct_gradient
    J.min_neighbors = min_neighbors
    J.v = &v[0, 0]
    J.H = &H[0, 0]
    J.m = &m[0]
    J.rho = &rho[0]
    J.cs = &cs[0]
    J.nneigh = &nneigh[0]
    J.Mc = pM
    J.DvDx = &DvDx[0, 0]
    J.DrhoDt = &DrhoDt[0]
    J.DxDt = &DxDt[0, 0]
    J.xsph = xsph
    J.xsph_dv = pxv
    J.xsph_w = pxw
    J.rho_sum = prs
    J.add_self_density = add_self_density
    J.DvDt = &DvDt[0, 0]
    J.max_q = &max_q[0]
    with nogil:
        if nch > 1:
            for c in prange(nch, num_threads=nch, schedule="static", chunksize=1):
                i0 = start + (c * n) // nch
                i1 = start + ((c + 1) * n) // nch
                _finish_range(&J, i0, i1 - i0, keys + 4 * c, nodes + 4 * c)
        else:
            _finish_range(&J, start, n, keys, nodes)
        # each key's largest value over the runs in node order, the first node on ties (as
        # one run over the nodes finds it), then the winners' votes
        for q in range(4):
            best = keys[q]
            winner = nodes[q]
            for c in range(1, nch):
                if keys[4 * c + q] > best:
                    best = keys[4 * c + q]
                    winner = nodes[4 * c + q]
            if winner >= 0:
                _votes_of(dim, winner, &H[0, 0], &rho[0], &cs[0], &DvDx[0, 0], &DvDt[0, 0],
                          &max_q[0], cfl, vote)
                if vote[q] < dt_out[q]:
                    dt_out[q] = vote[q]
                    arg_out[q] = winner
    return 0


cdef enum:
    # pairs whose work and weights are computed together, ahead of their sums
    _WCHUNK = 128


cdef extern from *:
    """
    #include <math.h>
    #include <stddef.h>
    /* Node i's shares w[t] of n pairs' work du[t]: the Du/Dt weighting (Spheral's
       SpecificThermalEnergyPolicy.cc) from the rates ri, rj, and with the energies ui, uj
       (ui != NULL) the monotone split of the pair's work m_i du dt blended with it by
       chi = |u_i - u_j| / (|u_i| + |u_j|) (the monotonic weighting of Spheral's 2004
       SpecificThermalEnergyPolicy.cc): the colder node takes heating and the hotter one
       cooling until the two energies meet, the rest is shared by mass. Every case is
       computed and then selected, without branches, so that the divisions of several
       pairs run in one instruction; GCC if-converts the selections only when it may
       assume that floating-point operations do not trap, which changes no result. */
    #if defined(__GNUC__) && !defined(__clang__)
    __attribute__((optimize("no-trapping-math")))
    #endif
    static void sph_pair_weights(ptrdiff_t n, const double* restrict du,
                                 const double* restrict ri, const double* restrict rj,
                                 const double* restrict ui, const double* restrict uj,
                                 const double* restrict mi, const double* restrict mj,
                                 double dt, double* restrict w) {
        const double eps = 2.220446049250313e-16;
        ptrdiff_t t;
        if (ui == NULL) {
            for (t = 0; t < n; t++) {
                double sg = copysign(1.0, du[t]);
                double wgi = ri[t] * sg, wgj = rj[t] * sg;
                wgi = wgi > eps ? wgi : eps;
                wgj = wgj > eps ? wgj : eps;
                w[t] = wgi / (wgi + wgj);
            }
            return;
        }
        for (t = 0; t < n; t++) {
            double d = du[t], u_i = ui[t], u_j = uj[t], m_i = mi[t], m_j = mj[t];
            double sg = copysign(1.0, d);
            double wgi = ri[t] * sg, wgj = rj[t] * sg;
            wgi = wgi > eps ? wgi : eps;
            wgj = wgj > eps ? wgj : eps;
            double wd = wgi / (wgi + wgj);
            double uji = u_j - u_i, dE = m_i * d * dt, s = fabs(u_i) + fabs(u_j);
            int heat = uji * dE >= 0.0;
            double A = (heat ? uji * m_i : (-uji) * m_j) / dE;
            A = A < 0.0 ? 0.0 : A;
            A = A > 1.0 ? 1.0 : A;
            double B = (heat ? m_i : m_j) / (m_i + m_j);
            double wm = heat ? A + B * (1.0 - A) : (1.0 - A) * (1.0 - B);
            double chi = fabs(uji) / s;
            double r = chi * wm + (1.0 - chi) * wd;
            /* no work, or both energies zero: the Du/Dt weighting alone */
            w[t] = ((dE == 0.0) | (s == 0.0)) ? wd : r;
        }
    }
    """
    void _weights "sph_pair_weights"(Py_ssize_t n, const double* du, const double* ri,
                                     const double* rj, const double* ui, const double* uj,
                                     const double* mi, const double* mj, double dt,
                                     double* w) noexcept nogil


cdef void _compatible_loop(const Dim* tag, Py_ssize_t npairs, const int64_t* pi,
                           const int64_t* pj, const double* m, const double* v,
                           const double* a_tot, const double* DepsDt0, const double* pacc,
                           const signed char* local, double hdt, double* DepsDt,
                           const unsigned char* ghost, const double* u0,
                           double dt) noexcept nogil:
    # _WCHUNK pairs at a time: their work du and weights first (the weights in one
    # vectorised loop), then their sums in pair order, as one loop over the pairs would
    # add them
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t k, k0, k1, t
    cdef int64_t i, j, cur = -1, row = -1
    cdef int a
    cdef double vhi[3]
    cdef double mi = 0.0, si = 0.0
    cdef double du, wi
    cdef double dub[_WCHUNK]
    cdef double rib[_WCHUNK]
    cdef double rjb[_WCHUNK]
    cdef double uib[_WCHUNK]
    cdef double ujb[_WCHUNK]
    cdef double mib[_WCHUNK]
    cdef double mjb[_WCHUNK]
    cdef double wb[_WCHUNK]
    for a in range(3):
        vhi[a] = 0.0
    k0 = 0
    while k0 < npairs:
        k1 = k0 + _WCHUNK if k0 + _WCHUNK < npairs else npairs
        for k in range(k0, k1):
            t = k - k0
            i = pi[k]
            j = pj[k]
            if i != row:
                row = i
                for a in range(D):
                    vhi[a] = v[i * D + a] + hdt * a_tot[i * D + a]
            du = 0.0
            if local[k]:
                for a in range(D):
                    du = du - vhi[a] * pacc[k * D + a]
            else:
                for a in range(D):
                    du = du + ((v[j * D + a] + hdt * a_tot[j * D + a]) - vhi[a]) * pacc[k * D + a]
            dub[t] = du
            rib[t] = DepsDt0[i]
            rjb[t] = DepsDt0[j]
            if u0 != NULL:
                mib[t] = m[i]
                mjb[t] = m[j]
                uib[t] = u0[i]
                ujb[t] = u0[j]
        _weights(k1 - k0, dub, rib, rjb, uib if u0 != NULL else NULL, ujb, mib, mjb, dt, wb)
        for k in range(k0, k1):
            t = k - k0
            i = pi[k]
            j = pj[k]
            if i != cur:
                if cur >= 0:
                    DepsDt[cur] += si
                cur = i
                mi = m[i]
                si = 0.0
            du = dub[t]
            if local[k]:
                si += du
                continue
            wi = wb[t]
            si += wi * du
            if ghost == NULL or not ghost[j]:
                DepsDt[j] += (1.0 - wi) * du * mi / m[j]
        k0 = k1
    if cur >= 0:
        DepsDt[cur] += si


cdef struct _CompatibleJob:
    int dim
    const int64_t* pi
    const int64_t* pj
    const double* m
    const double* v
    const double* a_tot
    const double* DepsDt0
    const double* pacc
    const signed char* local
    double hdt
    double* DepsDt
    const unsigned char* ghost
    const double* u0
    double dt


cdef void _compatible_block(const void* job, Py_ssize_t k0, Py_ssize_t k1) noexcept nogil:
    # the compatible-energy loop of the job's dimension over pairs k0 .. k1 - 1
    cdef const _CompatibleJob* J = <const _CompatibleJob*> job
    cdef int D = J.dim
    if D == 1:
        _compatible_loop(<_D1*> NULL, k1 - k0, J.pi + k0, J.pj + k0, J.m, J.v, J.a_tot,
                         J.DepsDt0, J.pacc + k0 * D, J.local + k0, J.hdt, J.DepsDt, J.ghost,
                         J.u0, J.dt)
    elif D == 2:
        _compatible_loop(<_D2*> NULL, k1 - k0, J.pi + k0, J.pj + k0, J.m, J.v, J.a_tot,
                         J.DepsDt0, J.pacc + k0 * D, J.local + k0, J.hdt, J.DepsDt, J.ghost,
                         J.u0, J.dt)
    else:
        _compatible_loop(<_D3*> NULL, k1 - k0, J.pi + k0, J.pj + k0, J.m, J.v, J.a_tot,
                         J.DepsDt0, J.pacc + k0 * D, J.local + k0, J.hdt, J.DepsDt, J.ghost,
                         J.u0, J.dt)


cdef bint _increment_finite(const double* f, const double* df, double m,
                            Py_ssize_t n) noexcept nogil:
    # True when every f[i] + m * df[i] is finite (see the header)
    cdef double s[8]
    cdef double x
    cdef Py_ssize_t i, k, n8 = n - n % 8
    for k in range(8):
        s[k] = 0.0
    for i in range(0, n8, 8):
        for k in range(8):
            x = f[i + k] + m * df[i + k]
            s[k] = s[k] + (x - x)
    for i in range(n8, n):
        x = f[i] + m * df[i]
        s[0] = s[0] + (x - x)
    return ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7])) == 0.0


cdef Py_ssize_t _increment(double* f, const double* df, double m, Py_ssize_t n) noexcept nogil:
    # f += m * df unless some result is not finite; -1 or the first bad index
    cdef Py_ssize_t i
    if _increment_finite(f, df, m, n):
        for i in range(n):
            f[i] += m * df[i]
        return -1
    for i in range(n):
        if not isfinite(f[i] + m * df[i]):
            return i
    return -1


def compatible_energy(const int64_t[::1] pi, const int64_t[::1] pj, int dim,
                      const double[::1] m, const double[:, ::1] v, const double[:, ::1] a_tot,
                      const double[::1] DepsDt0, const double[:, ::1] pacc,
                      const signed char[::1] local, double hdt, double[::1] DepsDt,
                      bint zero=False, double[::1] eps=None, double multiplier=0.0,
                      blocks=None, ghost_rows=None, int nthreads=1,
                      const double[::1] u=None):
    """Owen (2014) compatible specific-energy rate from stored pair accelerations.

    With time-centred velocities ``v^{1/2} = v + hdt a`` and ``du_ij = (v_j^{1/2} -
    v_i^{1/2}) . a_ij``, node i receives ``w_i du_ij`` and node j ``(1 - w_i) du_ij m_i/m_j``
    where, without ``u``, ``w_i = s_i / (s_i + s_j)``, ``s = max(eps, DepsDt0 sgn(du_ij))``
    (Spheral's Du/Dt weighting, src/Hydro/SpecificThermalEnergyPolicy.cc), so that the
    pair's kinetic-energy change ``-m_i du_ij`` is returned exactly as thermal energy.

    With ``u`` (the specific thermal energies at the beginning of the update, every row)
    the weight is ``chi w_mono + (1 - chi) w_i``, ``chi = |u_i - u_j| / (|u_i| + |u_j|)``,
    where ``w_mono`` gives the pair's work ``m_i du_ij dt`` (``dt = 2 hdt``) to the colder
    node when heating and to the hotter one when cooling until their specific energies
    meet, and shares the rest in proportion to the masses (the monotonic weighting of
    Spheral's 2004 SpecificThermalEnergyPolicy.cc). A cold node next to a hot one is then
    not cooled below its neighbour's energy by its half of the pair's work.

    Pairs flagged in ``local`` (a ghost partner whose boundary image pair is absent) give
    node i the work done on it, ``-a_ij . v_i^{1/2}``, and nothing to the ghost, so the
    energy of the internal nodes is conserved for them too.

    With ``zero`` the rates ``DepsDt`` are set to 0 first (else they are added to). With
    ``eps`` (the internal nodes ``0 .. len(eps)-1`` of a single node list) the increment
    ``eps += multiplier * DepsDt`` follows, unless some result is not finite, in which case
    ``eps`` is left unchanged.

    With ``blocks`` (``spheral._kernels._pair_blocks.pair_blocks``) the pair pass runs
    block by block on up to ``nthreads`` threads with the same rates for any thread count;
    the rows flagged in ``ghost_rows`` take no pair sums.

    Returns
    -------
    int
        -1, or the index of the first node whose new ``eps`` is not finite.
    """
    cdef Py_ssize_t n = m.shape[0], npairs = pi.shape[0], bad = -1
    cdef _Sched S
    cdef const unsigned char* ghost = NULL
    if dim < 1 or dim > 3:
        raise ValueError(f"_sph.compatible_energy: dim must be 1, 2 or 3, got {dim}")
    _sched_of(&S, blocks, ghost_rows, nthreads, n, npairs, "_sph.compatible_energy", &ghost)
    _check_rows("pj", pj.shape[0], npairs)
    _check_rows("local", local.shape[0], npairs)
    _check_rows("pacc", pacc.shape[0], npairs, pacc.shape[1], dim)
    for name, arr in (("v", v), ("a_tot", a_tot)):
        _check_rows(name, arr.shape[0], n, arr.shape[1], dim)
    for name, arr in (("DepsDt0", DepsDt0), ("DepsDt", DepsDt)):
        _check_rows(name, arr.shape[0], n)
    if u is not None:
        _check_rows("u", u.shape[0], n)
    cdef Py_ssize_t n_eps = 0 if eps is None else eps.shape[0]
    if n_eps > n:
        raise ValueError(f"_sph.compatible_energy: eps has {n_eps} rows, more than the {n} "
                         "nodes")
    if zero and n > 0:
        with nogil:
            memset(&DepsDt[0], 0, n * sizeof(double))
    cdef _CompatibleJob J
    if npairs > 0 and n > 0:
        J.dim = dim
        J.pi = &pi[0]
        J.pj = &pj[0]
        J.m = &m[0]
        J.v = &v[0, 0]
        J.a_tot = &a_tot[0, 0]
        J.DepsDt0 = &DepsDt0[0]
        J.pacc = &pacc[0, 0]
        J.local = &local[0]
        J.hdt = hdt
        J.DepsDt = &DepsDt[0]
        J.ghost = ghost
        J.u0 = NULL if u is None else &u[0]
        J.dt = 2.0 * hdt
        with nogil:
            _run_blocks(&S, _compatible_block, &J, npairs)
    if n_eps > 0:
        with nogil:
            bad = _increment(&eps[0], &DepsDt[0], multiplier, n_eps)
    return bad
