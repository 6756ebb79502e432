# Per-node passes of the built-in equations of state (spheral.eos), for contiguous float64
# arrays of one shape. Each computes exactly the numpy expression of its Python method, in
# the same order of operations, so the results are the same bit for bit:
#
#   gamma_law_pressure     P = clip((rho * eps) * (gamma - 1), p_min, p_max)   (NaN stays NaN)
#   gamma_law_sound_speed  c = sqrt(max(eps, 0) * gamma (gamma - 1))           (NaN stays NaN)
#
# One pass instead of two or three numpy passes (and their temporaries).

from libc.math cimport sqrt


def gamma_law_pressure(const double[::1] rho, const double[::1] eps, double gm1, double p_min,
                       double p_max, double[::1] out):
    """out = clip((rho * eps) * gm1, p_min, p_max), NaN propagated as np.clip does."""
    cdef Py_ssize_t n = out.shape[0], i
    cdef double p
    if rho.shape[0] != n or eps.shape[0] != n:
        raise ValueError("gamma_law_pressure: size mismatch")
    with nogil:
        for i in range(n):
            p = (rho[i] * eps[i]) * gm1
            if p < p_min:
                p = p_min
            elif p > p_max:
                p = p_max
            out[i] = p


def gamma_law_sound_speed(const double[::1] eps, double c2, double[::1] out):
    """out = sqrt(max(eps, 0) * c2), NaN propagated as np.maximum does."""
    cdef Py_ssize_t n = out.shape[0], i
    cdef double e
    if eps.shape[0] != n:
        raise ValueError("gamma_law_sound_speed: size mismatch")
    with nogil:
        for i in range(n):
            e = eps[i]
            if not (e > 0.0 or e != e):
                e = 0.0
            out[i] = sqrt(e * c2)


# == the forms the physics packages evaluate in their own passes ==========================
#
# ``EquationOfState.fused_form`` names one of these (kind, a, b, p_min, p_max); the SPH
# density pass (_sph_density.density_nodes) evaluates the same expressions per node:
#
#   GAMMA_LAW   P = clip((rho * eps) * a, p_min, p_max)   c = sqrt(max(eps, 0) * b)
#   ISOTHERMAL  P = clip(rho * a, p_min, p_max)           c = b

cdef enum:
    _GAMMA_LAW = 1
    _ISOTHERMAL = 2

GAMMA_LAW = _GAMMA_LAW
ISOTHERMAL = _ISOTHERMAL


# The update policies' passes: "check, then write", as spheral._kernels._policy_ops. A first
# pass computes every value without storing it and sums x - x in eight independent chains
# (+0.0 for a finite x, NaN otherwise, NaN sticks); only when the sums are all zero does the
# second pass compute again and store. The field is left as it was if any value is not
# finite, with two reads of rho/eps and one write instead of the three streams of
# compute-into-scratch, check the scratch, copy. The sound speed's check needs no square
# root: sqrt(x) of x = max(eps, 0) * b >= 0 (or NaN) is finite exactly when x is.

cdef inline double _clip(double p, double p_min, double p_max) noexcept nogil:
    # compare-and-select (p_min <= p_max): the if/elif of gamma_law_pressure, NaN kept
    p = p_min if p < p_min else p
    return p_max if p > p_max else p


cdef inline double _p_of(int kind, double r, double e, double a, double p_min,
                         double p_max) noexcept nogil:
    if kind == _GAMMA_LAW:
        return _clip((r * e) * a, p_min, p_max)
    return _clip(r * a, p_min, p_max)


cdef inline double _c2_of(double e, double b) noexcept nogil:
    # the square root's argument of the gamma-law sound speed: max(e, 0) * b with NaN kept
    # and -0.0 taken to +0.0, as a select
    return (0.0 if e <= 0.0 else e) * b


cdef bint _pressure_finite(int kind, Py_ssize_t n, const double* rho, const double* eps,
                           double a, double p_min, double p_max) noexcept nogil:
    cdef double s[8]
    cdef double x
    cdef Py_ssize_t i, k, n8 = n - n % 8
    for k in range(8):
        s[k] = 0.0
    for i in range(0, n8, 8):
        for k in range(8):
            x = _p_of(kind, rho[i + k], eps[i + k], a, p_min, p_max)
            s[k] = s[k] + (x - x)
    for i in range(n8, n):
        x = _p_of(kind, rho[i], eps[i], a, p_min, p_max)
        s[0] = s[0] + (x - x)
    return ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7])) == 0.0


cdef bint _c2_finite(Py_ssize_t n, const double* eps, double b) noexcept nogil:
    cdef double s[8]
    cdef double x
    cdef Py_ssize_t i, k, n8 = n - n % 8
    for k in range(8):
        s[k] = 0.0
    for i in range(0, n8, 8):
        for k in range(8):
            x = _c2_of(eps[i + k], b)
            s[k] = s[k] + (x - x)
    for i in range(n8, n):
        x = _c2_of(eps[i], b)
        s[0] = s[0] + (x - x)
    return ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7])) == 0.0


def _form(tuple form):
    kind, a, b, p_min, p_max = form
    if kind not in (_GAMMA_LAW, _ISOTHERMAL):
        raise ValueError(f"unknown equation-of-state form {kind!r}")
    return kind, a, b, p_min, p_max


cdef Py_ssize_t pressure_into(tuple form, const double* rho, const double* eps, double* out,
                              Py_ssize_t n) except -2:
    """out = P(rho, eps) of ``form`` over ``n`` entries unless a value is not finite (out
    then unchanged): -1, or the index of the first non-finite pressure."""
    cdef Py_ssize_t i, bad = -1
    cdef int kind
    cdef double a, b, p_min, p_max, x
    kind, a, b, p_min, p_max = _form(form)
    if n == 0:
        return -1
    with nogil:
        if _pressure_finite(kind, n, rho, eps, a, p_min, p_max):
            for i in range(n):
                out[i] = _p_of(kind, rho[i], eps[i], a, p_min, p_max)
        else:
            for i in range(n):
                x = _p_of(kind, rho[i], eps[i], a, p_min, p_max)
                if x - x != 0.0:
                    bad = i
                    break
    return bad


cdef Py_ssize_t sound_speed_into(tuple form, const double* eps, double* out,
                                 Py_ssize_t n) except -2:
    """out = c(eps) of ``form`` over ``n`` entries unless a value is not finite (out then
    unchanged): -1, or the index of the first non-finite sound speed."""
    cdef Py_ssize_t i, bad = -1
    cdef int kind
    cdef double a, b, p_min, p_max, x
    kind, a, b, p_min, p_max = _form(form)
    if n == 0:
        return -1
    with nogil:
        if kind == _ISOTHERMAL:
            if b - b != 0.0:
                bad = 0
            else:
                for i in range(n):
                    out[i] = b
        elif _c2_finite(n, eps, b):
            for i in range(n):
                out[i] = sqrt(_c2_of(eps[i], b))
        else:
            for i in range(n):
                x = _c2_of(eps[i], b)
                if x - x != 0.0:
                    bad = i
                    break
    return bad


def update_pressure(tuple form, const double[::1] rho, const double[::1] eps,
                    double[::1] out):
    """out = P(rho, eps) of ``form`` unless a value is not finite (out then unchanged).

    Returns -1, or the index of the first non-finite pressure.
    """
    cdef Py_ssize_t n = out.shape[0]
    if rho.shape[0] != n or eps.shape[0] != n:
        _form(form)
        raise ValueError("update_pressure: size mismatch")
    if n == 0:
        _form(form)
        return -1
    return pressure_into(form, &rho[0], &eps[0], &out[0], n)


def update_sound_speed(tuple form, const double[::1] eps, double[::1] out):
    """out = c(eps) of ``form`` unless a value is not finite (out then unchanged).

    Returns -1, or the index of the first non-finite sound speed.
    """
    cdef Py_ssize_t n = out.shape[0]
    if eps.shape[0] != n:
        _form(form)
        raise ValueError("update_sound_speed: size mismatch")
    if n == 0:
        _form(form)
        return -1
    return sound_speed_into(form, &eps[0], &out[0], n)
