# Shared pieces of the SPH pair loops (_sph_density, _sph_hydro, _sph_nodes).
#
# * Dimension tags: every loop is a fused function over ``Dim`` (_D1, _D2, _D3); inside it
#   ``sizeof(Dim) // sizeof(double)`` is the dimension, a compile-time constant, so the
#   loops over vector and tensor components are fully unrolled and no loop runs over a
#   run-time D.
# * Geometry tags: loops are fused over ``Geo`` too; _Iso is the path for isotropic H.
# * _BLOCK: pairs handled per block by the blocked loops (stage arrays live on the stack).
# * Small helpers on row-major D x D tensors and on scalars. Where a helper replaces a
#   libm call or a branch (``_max``, ``_sgn_nb``, the min in ``_q_term``) it returns the
#   same value for finite inputs: the pair loops run with the default floating-point
#   environment (no -ffast-math), and these forms compile to single instructions, or
#   to code the compiler can pack, instead of calls and data-dependent branches.

from libc.math cimport sqrt, fabs, copysign
from libc.stdint cimport int64_t
from cython.parallel cimport prange


cdef enum:
    _BLOCK = 128


cdef struct _D1:
    double c[1]

cdef struct _D2:
    double c[2]

cdef struct _D3:
    double c[3]

ctypedef fused Dim:
    _D1
    _D2
    _D3


# -- geometry tags: _Iso when every H is a multiple of the identity (SPH's usual case:
#    the ideal and the integrated H stay isotropic), so eta = h^-1 r, |eta| = h^-1 |r|
#    (one square root per pair) and grad W is a multiple of r; _Tensor for general H
cdef struct _Iso:
    char c

cdef struct _Tensor:
    char c

ctypedef fused Geo:
    _Iso
    _Tensor


cdef struct _Sched:
    # the schedule of a blocked pair pass (spheral._kernels._pair_blocks); nb = 0: one pass
    # over every pair, unblocked
    Py_ssize_t nb
    const int64_t* start        # nb + 1 pair offsets of the blocks
    const int64_t* order        # the blocks by colour
    const int64_t* phase        # nphase + 1 offsets of each colour in order
    Py_ssize_t nphase
    int nthreads


ctypedef void (*_block_fn)(const void* job, Py_ssize_t k0, Py_ssize_t k1) noexcept nogil


cdef inline void _run_blocks(const _Sched* S, _block_fn fn, const void* job,
                             Py_ssize_t npairs) noexcept nogil:
    """``fn(job, k0, k1)`` over every pair: once over all of them when unblocked, else
    colour by colour, each colour's blocks on up to ``S.nthreads`` threads."""
    cdef Py_ssize_t ph, t, b
    if S.nb == 0:
        fn(job, 0, npairs)
        return
    for ph in range(S.nphase):
        if S.nthreads > 1:
            for t in prange(S.phase[ph], S.phase[ph + 1], num_threads=S.nthreads,
                            schedule="dynamic", chunksize=1):
                b = S.order[t]
                fn(job, S.start[b], S.start[b + 1])
        else:
            for t in range(S.phase[ph], S.phase[ph + 1]):
                b = S.order[t]
                fn(job, S.start[b], S.start[b + 1])


cdef inline int _sched_of(_Sched* S, object blocks, object ghost_rows, int nthreads,
                          Py_ssize_t n, Py_ssize_t npairs, str owner,
                          const unsigned char** ghost) except -1:
    """Fill ``S`` (and ``ghost``, the per-row flags or NULL) from a pass's optional
    ``blocks`` (the schedule array of pair_blocks) and ``ghost_rows`` arguments, checked
    against its ``n`` rows and pairs. The caller keeps both arrays alive."""
    cdef const int64_t[::1] b
    cdef const unsigned char[::1] g
    cdef Py_ssize_t nb, nc
    S.nb = 0
    S.start = NULL
    S.order = NULL
    S.phase = NULL
    S.nphase = 0
    S.nthreads = nthreads if nthreads > 1 else 1
    ghost[0] = NULL
    if blocks is None:
        return 0
    if ghost_rows is None:
        raise ValueError(f"{owner}: blocks need ghost_rows")
    b = blocks
    g = ghost_rows
    if g.shape[0] != n:
        raise ValueError(f"{owner}: ghost_rows has {g.shape[0]} rows, expected {n}")
    if b.shape[0] < 2:
        raise ValueError(f"{owner}: the blocks do not cover the {npairs} pairs")
    nb = b[0]
    nc = b[1]
    if (nb < 1 or nc < 1 or b.shape[0] != 4 + 2 * nb + nc or b[2] != 0
            or b[2 + nb] != npairs or b[3 + 2 * nb] != 0 or b[3 + 2 * nb + nc] != nb):
        raise ValueError(f"{owner}: the blocks do not cover the {npairs} pairs")
    cdef Py_ssize_t k
    for k in range(nb):                 # the starts grow, the order is in range
        if b[3 + k] < b[2 + k] or b[3 + nb + k] < 0 or b[3 + nb + k] >= nb:
            raise ValueError(f"{owner}: the blocks are not a schedule of pair_blocks")
    for k in range(nc):
        if b[4 + 2 * nb + k] < b[3 + 2 * nb + k]:
            raise ValueError(f"{owner}: the blocks are not a schedule of pair_blocks")
    S.nb = nb
    S.start = &b[2]
    S.order = &b[3 + nb]
    S.phase = &b[3 + 2 * nb]
    S.nphase = nc
    ghost[0] = &g[0] if n else NULL
    return 0


cdef inline double _det(const double* h, int D) noexcept nogil:
    if D == 1:
        return h[0]
    if D == 2:
        return h[0] * h[3] - h[1] * h[2]
    return (h[0] * (h[4] * h[8] - h[5] * h[7])
            - h[1] * (h[3] * h[8] - h[5] * h[6])
            + h[2] * (h[3] * h[7] - h[4] * h[6]))


cdef inline int _inverse(const double* a, double* out, int D, double tol) noexcept nogil:
    """out = a^-1 for a D x D row-major matrix; returns 0 if |det a| <= tol."""
    cdef double d = _det(a, D)
    if not (fabs(d) > tol):
        return 0
    cdef double r = 1.0 / d
    if D == 1:
        out[0] = r
    elif D == 2:
        out[0] = a[3] * r
        out[1] = -a[1] * r
        out[2] = -a[2] * r
        out[3] = a[0] * r
    else:
        out[0] = (a[4] * a[8] - a[5] * a[7]) * r
        out[1] = (a[2] * a[7] - a[1] * a[8]) * r
        out[2] = (a[1] * a[5] - a[2] * a[4]) * r
        out[3] = (a[5] * a[6] - a[3] * a[8]) * r
        out[4] = (a[0] * a[8] - a[2] * a[6]) * r
        out[5] = (a[2] * a[3] - a[0] * a[5]) * r
        out[6] = (a[3] * a[7] - a[4] * a[6]) * r
        out[7] = (a[1] * a[6] - a[0] * a[7]) * r
        out[8] = (a[0] * a[4] - a[1] * a[3]) * r
    return 1


cdef inline void _times(double* g, const double* m, int D) noexcept nogil:
    """g = g m for D x D row-major tensors (g overwritten): the linear velocity-gradient
    correction DvDx M^-1 with m = M^-1."""
    cdef int a, b, c
    cdef double s
    cdef double tmp[9]
    for a in range(D):
        for b in range(D):
            s = 0.0
            for c in range(D):
                s = s + g[a * D + c] * m[c * D + b]
            tmp[a * D + b] = s
    for a in range(D * D):
        g[a] = tmp[a]


cdef inline void _matvec(const double* h, const double* r, double* out, int D) noexcept nogil:
    """out = h r for a D x D row-major h."""
    cdef int a, b
    cdef double s
    for a in range(D):
        s = 0.0
        for b in range(D):
            s = s + h[a * D + b] * r[b]
        out[a] = s


cdef inline double _matvec_norm(const double* h, const double* r, double* out,
                                int D) noexcept nogil:
    """out = h r for a D x D row-major h; returns |out|."""
    cdef int a, b
    cdef double s, mag2 = 0.0
    for a in range(D):
        s = 0.0
        for b in range(D):
            s = s + h[a * D + b] * r[b]
        out[a] = s
        mag2 = mag2 + s * s
    return sqrt(mag2)


cdef inline void _pair_geometry(Py_ssize_t nb, const int64_t* pi, const int64_t* pj,
                                const double* x, const double* H, double* r, double* hr,
                                double* eta, int D) noexcept nogil:
    """Stage 1 of a block of ``nb`` pairs in the general (tensor H) form: for pair p,
    r = x_i - x_j at ``r[3p]``, H_i r and H_j r at ``hr[6p]`` and ``hr[6p + 3]``, and their
    norms |H_i r|, |H_j r| at ``eta[2p]`` and ``eta[2p + 1]``."""
    cdef Py_ssize_t p
    cdef int64_t i, j
    cdef int a
    for p in range(nb):
        i = pi[p]
        j = pj[p]
        for a in range(D):
            r[3 * p + a] = x[i * D + a] - x[j * D + a]
        eta[2 * p] = _matvec_norm(&H[i * D * D], &r[3 * p], &hr[6 * p], D)
        eta[2 * p + 1] = _matvec_norm(&H[j * D * D], &r[3 * p], &hr[6 * p + 3], D)


cdef inline void _block_geometry(const Dim* tag, const Geo* geo, Py_ssize_t nb,
                                 const int64_t* pi, const int64_t* pj, const double* x,
                                 const double* H, double* r, double* hr,
                                 double* eta) noexcept nogil:
    """Stage 1 of a block of ``nb`` pairs, the one form of every pair pass: for pair p,
    |H_i r|, |H_j r| (r = x_i - x_j) at ``eta[2p]``, ``eta[2p + 1]``; r itself at
    ``r[3p]`` and, with tensor H, H_i r and H_j r at ``hr[6p]``, ``hr[6p + 3]``. A pass
    that needs only |eta| (density, moments) passes NULL for both: nothing else is stored
    (isotropic H: |eta| = h_i^-1 |r|, one square root per pair, and ``hr`` is never
    written)."""
    cdef int D = sizeof(Dim) // sizeof(double)
    cdef Py_ssize_t p
    cdef int64_t i, j
    cdef int a
    cdef double e
    cdef double rl[3]
    cdef double* rp = rl
    if Geo is _Tensor:
        if hr != NULL:
            _pair_geometry(nb, pi, pj, x, H, r, hr, eta, D)
            return
    for p in range(nb):
        i = pi[p]
        j = pj[p]
        if r != NULL:
            rp = &r[3 * p]
        for a in range(D):
            rp[a] = x[i * D + a] - x[j * D + a]
        if Geo is _Iso:
            e = _norm(rp, D)
            eta[2 * p] = H[i * D * D] * e
            eta[2 * p + 1] = H[j * D * D] * e
        else:
            eta[2 * p] = _hr_norm(&H[i * D * D], rp, D)
            eta[2 * p + 1] = _hr_norm(&H[j * D * D], rp, D)


cdef inline double _norm(const double* r, int D) noexcept nogil:
    """|r|."""
    cdef int a
    cdef double mag2 = 0.0
    if D == 1:
        return fabs(r[0])
    for a in range(D):
        mag2 = mag2 + r[a] * r[a]
    return sqrt(mag2)


cdef inline double _hr_norm(const double* h, const double* r, int D) noexcept nogil:
    """|h r| for a D x D row-major h (exactly |h r| of _matvec_norm: sqrt(s^2) = |s|)."""
    cdef int a, b
    cdef double s, mag2 = 0.0
    if D == 1:
        return fabs(h[0] * r[0])
    for a in range(D):
        s = 0.0
        for b in range(D):
            s = s + h[a * D + b] * r[b]
        mag2 = mag2 + s * s
    return sqrt(mag2)


cdef inline double _limiter_van_leer(double x) noexcept nogil:
    # van Leer (1974) limiter in the symmetric form Spheral uses
    # (src/ArtificialViscosity/LimitedMonaghanGingoldViscosity.cc): phi(x) = 4x/(1+x)^2, x > 0.
    if x > 0.0:
        return 4.0 * x / ((1.0 + x) * (1.0 + x))
    return 0.0


cdef inline double _sgn(double x) noexcept nogil:
    # -1 for x < 0, else 1
    return -1.0 if x < 0.0 else 1.0


cdef inline double _sgn_nb(double x) noexcept nogil:
    # the sign bit of x as -1 or 1 without a branch (-1 for -0.0: use where x = 0 is moot)
    return copysign(1.0, x)


cdef inline double _max(double a, double b) noexcept nogil:
    # a if a > b else b: one max instruction, no data-dependent branch
    return a if a > b else b


cdef inline double _q_term(double mu, double c, double Cl, double Cq, bint linear,
                           bint quadratic) noexcept nogil:
    """Monaghan-Gingold viscous energy term of one node for the pair (before / rho)."""
    cdef double q, mneg = 0.5 * (mu - fabs(mu))     # min(mu, 0): exact, and no branch
    if linear:
        q = -Cl * c * mu
    else:
        q = -Cl * c * mneg
    if quadratic:
        q = q - Cq * _sgn_nb(mu) * mu * mu
    else:
        q = q + Cq * mneg * mneg
    return q


cdef inline bint _isotropic(int D, Py_ssize_t n, const double* H) noexcept nogil:
    """True if every D x D tensor H_i (row-major) is exactly H_i[0, 0] times the identity."""
    cdef Py_ssize_t i
    cdef int a, b
    cdef const double* h
    if D == 1:
        return False           # nothing to gain: the tensor path is already scalar
    for i in range(n):
        h = &H[i * D * D]
        for a in range(D):
            for b in range(D):
                if a == b:
                    if h[a * D + a] != h[0]:
                        return False
                elif h[a * D + b] != 0.0:
                    return False
    return True


cdef inline int _check_rows(str name, Py_ssize_t rows, Py_ssize_t need, Py_ssize_t cols=-1,
                            Py_ssize_t ncol=-1) except -1:
    """Raise ValueError unless an array has at least ``need`` rows (and ``ncol`` columns)."""
    if rows < need or (ncol >= 0 and cols != ncol):
        shape = f"({need},)" if ncol < 0 else f"({need}, {ncol})"
        got = f"({rows},)" if ncol < 0 else f"({rows}, {cols})"
        raise ValueError(f"_sph: array {name!r} must have shape {shape} or more rows, got {got}")
    return 0


cdef inline int _check_pairs(str owner, const int64_t[::1] pi, const int64_t[::1] pj,
                             Py_ssize_t n) except -1:
    """Raise ValueError unless ``pi`` and ``pj`` have one length and every index is in
    ``0..n-1`` (``owner`` names the pass in the message)."""
    cdef Py_ssize_t k, npairs = pi.shape[0]
    cdef int64_t lo = 0, hi = 0
    if pj.shape[0] != npairs:
        raise ValueError(f"_sph.{owner}: pi and pj differ in length ({npairs} and "
                         f"{pj.shape[0]})")
    for k in range(npairs):
        lo = pi[k] if pi[k] < lo else lo
        lo = pj[k] if pj[k] < lo else lo
        hi = pi[k] if pi[k] > hi else hi
        hi = pj[k] if pj[k] > hi else hi
    if npairs and (lo < 0 or hi >= n):
        raise ValueError(f"_sph.{owner}: pair indices must be in 0..{n - 1}, got {lo}..{hi}")
    return 0
