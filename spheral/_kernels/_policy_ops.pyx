# Per-element arithmetic of the standard update policies.
#
# Every function works on flat, C-contiguous float64 views of the internal-node values of one
# field (scalar, vector and tensor fields alike: the update is elementwise, so a field of
# shape (n, d, d) is passed as its n*d*d entries). Each is "check, then write": a first pass
# computes the new values without storing them and stops at the first non-finite one; only if
# all are finite does the second pass write. A failing policy therefore leaves its field as
# it was. The return value is -1 on success, otherwise the flat index of the first
# non-finite result; the Python layer turns that into an error naming field, node list and
# nodes. Both passes read the same data, which is cache-resident for the sizes where the
# overhead matters (the first pass costs no stores).
#
# The checks have no data-dependent branch per element: x - x is +0.0 for every finite x and
# NaN for inf and NaN, and NaN sticks in a sum, so eight independent sums of x - x over the
# array are all zero exactly when every x is finite. The eight chains vectorise without
# reassociating anything (each sum is 0 or NaN in any order); only when some sum is NaN does
# a scalar scan find the first bad index. The clamps are compare-and-select (min/max
# instructions); their inputs were checked finite, where they equal fmin/fmax up to the sign
# of a zero bound.

from libc.math cimport isfinite


cdef inline bint _sum_finite_increment(const double* f, const double* df, double m,
                                       Py_ssize_t n) noexcept nogil:
    # True when every f[i] + m * df[i] is finite (see the header)
    cdef double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, s5 = 0.0, s6 = 0.0, s7 = 0.0
    cdef double x0, x1, x2, x3, x4, x5, x6, x7
    cdef Py_ssize_t i, n8 = n - n % 8
    for i in range(0, n8, 8):
        x0 = f[i] + m * df[i]
        x1 = f[i + 1] + m * df[i + 1]
        x2 = f[i + 2] + m * df[i + 2]
        x3 = f[i + 3] + m * df[i + 3]
        x4 = f[i + 4] + m * df[i + 4]
        x5 = f[i + 5] + m * df[i + 5]
        x6 = f[i + 6] + m * df[i + 6]
        x7 = f[i + 7] + m * df[i + 7]
        s0 = s0 + (x0 - x0)
        s1 = s1 + (x1 - x1)
        s2 = s2 + (x2 - x2)
        s3 = s3 + (x3 - x3)
        s4 = s4 + (x4 - x4)
        s5 = s5 + (x5 - x5)
        s6 = s6 + (x6 - x6)
        s7 = s7 + (x7 - x7)
    for i in range(n8, n):
        x0 = f[i] + m * df[i]
        s0 = s0 + (x0 - x0)
    return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7)) == 0.0


cdef inline bint _sum_finite(const double* a, Py_ssize_t n) noexcept nogil:
    # True when every a[i] is finite (see the header)
    cdef double s0 = 0.0, s1 = 0.0, s2 = 0.0, s3 = 0.0, s4 = 0.0, s5 = 0.0, s6 = 0.0, s7 = 0.0
    cdef Py_ssize_t i, n8 = n - n % 8
    for i in range(0, n8, 8):
        s0 = s0 + (a[i] - a[i])
        s1 = s1 + (a[i + 1] - a[i + 1])
        s2 = s2 + (a[i + 2] - a[i + 2])
        s3 = s3 + (a[i + 3] - a[i + 3])
        s4 = s4 + (a[i + 4] - a[i + 4])
        s5 = s5 + (a[i + 5] - a[i + 5])
        s6 = s6 + (a[i + 6] - a[i + 6])
        s7 = s7 + (a[i + 7] - a[i + 7])
    for i in range(n8, n):
        s0 = s0 + (a[i] - a[i])
    return ((s0 + s1) + (s2 + s3)) + ((s4 + s5) + (s6 + s7)) == 0.0


cdef inline double _clamp(double x, double lo, double hi) noexcept nogil:
    x = lo if x < lo else x
    return hi if x > hi else x


cdef Py_ssize_t _first_bad_increment(const double* f, const double* df, double m,
                                     Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t i
    if _sum_finite_increment(f, df, m, n):
        return -1
    for i in range(n):
        if not isfinite(f[i] + m * df[i]):
            return i
    return -1


def first_bad_increment(const double[::1] f, const double[::1] df, double m):
    """Flat index of the first non-finite ``f + m * df``, or -1 (nothing is written)."""
    cdef Py_ssize_t n = f.shape[0], bad = -1
    if df.shape[0] != n:
        raise ValueError("first_bad_increment: size mismatch")
    if n == 0:
        return -1
    with nogil:
        bad = _first_bad_increment(&f[0], &df[0], m, n)
    return bad


cdef Py_ssize_t _first_bad(const double* a, Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t i
    if _sum_finite(a, n):
        return -1
    for i in range(n):
        if not isfinite(a[i]):
            return i
    return -1


cdef Py_ssize_t apply_op(int op, double* f, const double* src, double m, double lo,
                         double hi, Py_ssize_t n) noexcept nogil:
    """The op on ``n`` entries, check then write: -1, or the first index whose result is
    not finite (then nothing is written)."""
    cdef Py_ssize_t i, bad
    if n == 0:
        return -1
    if op == OP_INCREMENT or op == OP_INCREMENT_BOUNDED:
        bad = _first_bad_increment(f, src, m, n)
    else:
        bad = _first_bad(src, n)
    if bad >= 0:
        return bad
    if op == OP_INCREMENT:
        for i in range(n):
            f[i] += m * src[i]
    elif op == OP_INCREMENT_BOUNDED:
        for i in range(n):
            f[i] = _clamp(f[i] + m * src[i], lo, hi)
    elif op == OP_REPLACE:
        for i in range(n):
            f[i] = src[i]
    elif op == OP_REPLACE_BOUNDED:
        for i in range(n):
            f[i] = _clamp(src[i], lo, hi)
    else:
        for i in range(n):
            # fmax(f, new) for a finite new: a NaN f is replaced too
            f[i] = src[i] if (src[i] > f[i] or f[i] != f[i]) else f[i]
    return -1


cdef Py_ssize_t _op(int op, double[::1] f, const double[::1] src, double m, double lo,
                    double hi, str name) except? -2:
    cdef Py_ssize_t n = f.shape[0], bad
    if src.shape[0] != n:
        raise ValueError(f"{name}: size mismatch")
    if n == 0:
        return -1
    with nogil:
        bad = apply_op(op, &f[0], &src[0], m, lo, hi, n)
    return bad


def increment(double[::1] f, const double[::1] df, double m):
    """f += m * df, unless some result is non-finite. Returns -1 or the first bad index."""
    return _op(OP_INCREMENT, f, df, m, 0.0, 0.0, "increment")


def accumulate(double[::1] acc, const double[::1] df):
    """acc += df (no finiteness check; used to sum wildcard derivatives)."""
    cdef Py_ssize_t n = acc.shape[0], i
    if df.shape[0] != n:
        raise ValueError("accumulate: size mismatch")
    with nogil:
        for i in range(n):
            acc[i] += df[i]


def increment_bounded(double[::1] f, const double[::1] df, double m, double lo, double hi):
    """f = clamp(f + m * df, lo, hi). Returns -1 or the first bad index."""
    return _op(OP_INCREMENT_BOUNDED, f, df, m, lo, hi, "increment_bounded")


def first_nonfinite(const double[::1] a):
    """Flat index of the first NaN/inf in ``a``, or -1."""
    cdef Py_ssize_t n = a.shape[0], bad = -1
    if n == 0:
        return -1
    with nogil:
        bad = _first_bad(&a[0], n)
    return bad


def replace(double[::1] f, const double[::1] new):
    """f = new, unless ``new`` has a non-finite entry. Returns -1 or the first bad index."""
    return _op(OP_REPLACE, f, new, 0.0, 0.0, 0.0, "replace")


def replace_bounded(double[::1] f, const double[::1] new, double lo, double hi):
    """f = clamp(new, lo, hi). Returns -1 or the first bad index."""
    return _op(OP_REPLACE_BOUNDED, f, new, 0.0, lo, hi, "replace_bounded")


def max_replace(double[::1] f, const double[::1] new):
    """f = max(f, new). Returns -1 or the first bad index."""
    return _op(OP_MAX_REPLACE, f, new, 0.0, 0.0, 0.0, "max_replace")


def clamp_to_domain(double[::1] v, double lo, double hi, double tol):
    """Hold ``v`` to ``[lo, hi]`` within round-off: values outside by at most ``tol`` times
    the scale of ``v`` (its largest magnitude) are set to the edge; if any is outside by
    more, nothing is written.

    Returns
    -------
    (int, int)
        How many values were set to an edge, and the index of the first value outside by
        more than the tolerance (-1 if none).
    """
    cdef Py_ssize_t n = v.shape[0], i, clamped = 0, bad = -1
    cdef double scale = 0.0, a, slack
    with nogil:
        for i in range(n):
            a = v[i] if v[i] >= 0.0 else -v[i]
            if a > scale:
                scale = a
        slack = tol * scale
        for i in range(n):
            if v[i] < lo - slack or v[i] > hi + slack:
                bad = i
                break
            if v[i] < lo or v[i] > hi:
                clamped += 1
        if bad < 0 and clamped:
            for i in range(n):
                if v[i] < lo:
                    v[i] = lo
                elif v[i] > hi:
                    v[i] = hi
    return clamped, bad
