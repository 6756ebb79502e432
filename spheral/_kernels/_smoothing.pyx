# The per-node pass of the smoothing-scale package: ideal H from the zeroth moment, the
# h_min/h_max bounds, and the integrated-H rate, in one sweep over a node list.
#
# Layout. ``H``, ``DvDx``, ``dH`` and ``H_new`` are one node list's internal rows,
# (n, dim*dim) row-major (the fields' own storage reshaped, no copies); ``moment`` is the
# flat array over every fluid node of the DataBase that the zeroth-moment pair pass
# (_sph.zeroth_moment_sum) filled, read at ``start + i``. An output with zero rows is not
# computed: (dH only) is the integrated H, (H_new, moment_out) the ideal H. ``H_new`` may
# be ``H`` itself (the start-up iteration updates H in place): each row is read in full
# before it is written.
#
# The moment table. ``table_n`` is a grid of nodes per smoothing length, uniform in n
# (points that would break strict monotonicity removed, so a subset of a uniform grid),
# and ``table_psi`` the round-shell moment psi(n) at those points, strictly increasing.
# psi -> n is the piecewise-linear inverse over that table, evaluated the way numpy.interp
# evaluates it (bracket table_psi[j] <= psi < table_psi[j+1], then
# table_slope[j] * (psi - table_psi[j]) + table_n[j] with
# table_slope[j] = (table_n[j+1] - table_n[j]) / (table_psi[j+1] - table_psi[j]), as numpy
# precomputes them; clamped to the end values outside the table),
# so the kernel and the numpy reference agree to round-off. The bracket comes from an
# index over the bit patterns of psi: for positive doubles the IEEE bits, read as an
# integer, grow with the value (piecewise linearly in log2 psi), so bins of 2**shift bit
# patterns from those of table_psi[j0] are bins in log psi that need no floating-point
# work to find. ``table_index[b]`` is the bracket of bin b's lower edge, and a bisection
# between the brackets of the bin's two edges (usually the same or adjacent) gives the
# node's -- exactly, as the bin arithmetic is exact. The few moments below table_psi[j0]
# (nodes with hardly a neighbour) are bisected over table[0 .. j0].
#
# Errors (a non-positive or non-finite trace of H, a non-finite moment, a non-finite
# result) cannot raise inside the nogil loop: the first bad node's index is returned and
# the Python layer raises naming the node list and node.

from libc.math cimport fabs, isfinite
from libc.stdint cimport int64_t
from libc.string cimport memcpy
from cython.parallel cimport prange

cdef enum:
    # fewest nodes per thread of the node pass, and most runs of one pass (more threads
    # than that share them)
    _NODES_PER_THREAD = 4096
    _MAX_RUNS = 64


cdef inline Py_ssize_t _bracket(const double* tp, const int64_t* index, Py_ssize_t j0,
                                int64_t base, int shift, double psi) noexcept nogil:
    """j with tp[j] <= psi < tp[j+1], for tp[0] <= psi < tp[m-1] (tp strictly increasing)."""
    cdef int64_t bits
    cdef Py_ssize_t b, lo, hi, mid
    if psi < tp[j0]:
        lo = 0
        hi = j0
    else:
        memcpy(&bits, &psi, sizeof(double))
        b = <Py_ssize_t> ((bits - base) >> shift)
        lo = index[b]
        hi = index[b + 1] + 1
        if hi - lo <= 2:                # the bin holds at most one table point: no search
            return lo + (tp[lo + 1] <= psi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if tp[mid] <= psi:
            lo = mid
        else:
            hi = mid
    return lo


cdef inline Py_ssize_t _nodes(const int D, Py_ssize_t n, const double* H, const double* DvDx,
                              const double* moment, const double* tn, const double* tp,
                              const double* slope, Py_ssize_t m, const int64_t* index,
                              Py_ssize_t j0, int shift, double n_per_h,
                              double h_min, double h_max, double relaxation, double* dH,
                              double* H_new, double* moment_out, bint measure,
                              double* max_change) noexcept nogil:
    # inline, and called with a literal D: the small loops over components unroll
    cdef Py_ssize_t i, j, bad = -1
    cdef int a, DD = D * D
    cdef double tr, inv_tr, trn, divv, psi, n_now, q, q2, q3, x1, x3, num, den
    cdef double h0, h1, f, c
    cdef double change = 0.0, inv_n_per_h = 1.0 / n_per_h, ca = 0.4 * relaxation
    cdef double row[9]
    cdef int64_t base = 0
    if H_new != NULL:
        memcpy(&base, &tp[j0], sizeof(double))
    for i in range(n):
        tr = 0.0
        for a in range(DD):
            row[a] = H[i * DD + a]
        for a in range(D):
            tr += row[a * (D + 1)]
        if not (tr > 0.0 and isfinite(tr)):
            if bad < 0:
                bad = i
            continue
        if dH != NULL:
            # dH/dt = -H div(v) / dim (Spheral's SPHSmoothingScale::evaluateDerivatives)
            divv = 0.0
            for a in range(D):
                divv += DvDx[i * DD + a * (D + 1)]
            divv = divv / D
            for a in range(DD):
                dH[i * DD + a] = -row[a] * divv
            if not isfinite(divv) and bad < 0:
                bad = i
        if H_new == NULL:
            continue
        psi = moment[i]
        if not isfinite(psi):
            if bad < 0:
                bad = i
            continue
        if psi > 0.0:
            if psi >= tp[m - 1]:
                n_now = tn[m - 1]
            elif psi < tp[0]:
                n_now = tn[0]
            else:
                j = _bracket(tp, index, j0, base, shift, psi)
                n_now = slope[j] * (psi - tp[j]) + tn[j]
        else:
            n_now = 0.5 * n_per_h            # an isolated node
        # the update rule of ideal_h with one division on the chain. With q = 1/s =
        # n_now / n_target (clamped to [1/4, 4]), a = 0.4 (1 + s^2) for q >= 1 and
        # a = 0.4 (1 + q^3) below (ideal_h's a1/a2 choice: a1 <= a2 exactly when q^5 >= 1),
        # and unless a bound binds H_new = H f with f = 1/g, g = 1 - a + a s, i.e.
        #   q >= 1:  f = q^3 / (q^3 - 0.4 (q^2 + 1)(q - 1))
        #   q <  1:  f = q / (q - 0.4 (1 + q^3)(q - 1))
        # (equal to ideal_h's factor within a few roundings). Both branches are one
        # expression, f = u / (u - 0.4 X (q - 1)) with u = max(q, q^3) and
        # X = min(q^2 + 1, q^3 + 1) (q^3 >= q and q^3 >= q^2 exactly when q >= 1), so that
        # no branch fails half the time around q = 1. A relaxation r < 1 takes the fraction
        # r of the rule's change of h, g = 1 + r a (s - 1): 0.4 becomes 0.4 r.
        q = n_now * inv_n_per_h
        q = q if q > 0.25 else 0.25
        q = q if q < 4.0 else 4.0
        q2 = q * q
        q3 = q2 * q
        num = q3 if q3 > q else q
        x1 = q2 + 1.0
        x3 = q3 + 1.0
        x1 = x1 if x1 < x3 else x3
        den = num - ca * x1 * (q - 1.0)
        f = num / den
        # h1 = h0 / f with h0 = D / tr; the bounds (rarely binding) in multiplications
        if D < h_min * tr * f or D > h_max * tr * f:
            inv_tr = 1.0 / tr
            h0 = D * inv_tr
            h1 = h0 / f
            h1 = h1 if h1 > h_min else h_min
            h1 = h1 if h1 < h_max else h_max
            f = h0 / h1
        trn = 0.0
        for a in range(DD):
            H_new[i * DD + a] = row[a] * f
        for a in range(D):
            trn += row[a * (D + 1)] * f
        # change = max |trn / tr - 1|: a node is measured (one division) only when it
        # may raise the maximum, and only when the caller wants the maximum. The gate
        # compares |trn - tr| with change tr, the measure rounds differently (by up to a
        # few units of 1e-16), so the gate gives way by 1e-15: every node whose measure
        # exceeds the running maximum is measured, and the maximum is that of all nodes,
        # whatever their order or the runs they are cut into
        if measure and fabs(trn - tr) >= (change - 1.0e-15) * tr:
            c = fabs(trn * (1.0 / tr) - 1.0)
            change = c if c > change else change
        if moment_out != NULL:
            moment_out[i] = psi
        if not isfinite(f) and bad < 0:
            bad = i
    max_change[0] = change
    return bad


cdef Py_ssize_t _first_outside(const int64_t[::1] index, int64_t low, int64_t top) noexcept:
    cdef Py_ssize_t b
    for b in range(index.shape[0]):
        if index[b] < low or index[b] > top:
            return b
    return -1


cdef Py_ssize_t _bin(const double* psi, const double* base, int shift) noexcept:
    cdef int64_t a, b
    memcpy(&a, psi, sizeof(double))
    memcpy(&b, base, sizeof(double))
    return <Py_ssize_t> ((a - b) >> shift)


cdef inline int _check(str name, Py_ssize_t rows, Py_ssize_t need, Py_ssize_t cols,
                       Py_ssize_t ncol) except -1:
    if rows != need or (ncol >= 0 and cols != ncol):
        want = f"({need},)" if ncol < 0 else f"({need}, {ncol})"
        got = f"({rows},)" if ncol < 0 else f"({rows}, {cols})"
        raise ValueError(f"_smoothing.smoothing_nodes: array {name!r} must have shape "
                         f"{want} or no rows, got {got}")
    return 0


cdef Py_ssize_t _nodes_of(int dim, Py_ssize_t i0, Py_ssize_t n, const double* H,
                          const double* DvDx, const double* moment, const double* tn,
                          const double* tp, const double* slope, Py_ssize_t m,
                          const int64_t* index, Py_ssize_t j0, int shift, double n_per_h,
                          double h_min, double h_max, double relaxation, double* dH,
                          double* H_new, double* moment_out, bint measure,
                          double* max_change) noexcept nogil:
    # _nodes over nodes i0 .. i0 + n - 1 of the arrays (NULL ones stay NULL), with a
    # literal dimension; the first bad node is counted from i0
    cdef Py_ssize_t DD = dim * dim
    H = H + i0 * DD
    DvDx = DvDx + i0 * DD if DvDx != NULL else NULL
    moment = moment + i0 if moment != NULL else NULL
    dH = dH + i0 * DD if dH != NULL else NULL
    H_new = H_new + i0 * DD if H_new != NULL else NULL
    moment_out = moment_out + i0 if moment_out != NULL else NULL
    if dim == 1:
        return _nodes(1, n, H, DvDx, moment, tn, tp, slope, m, index, j0, shift, n_per_h,
                      h_min, h_max, relaxation, dH, H_new, moment_out, measure, max_change)
    if dim == 2:
        return _nodes(2, n, H, DvDx, moment, tn, tp, slope, m, index, j0, shift, n_per_h,
                      h_min, h_max, relaxation, dH, H_new, moment_out, measure, max_change)
    return _nodes(3, n, H, DvDx, moment, tn, tp, slope, m, index, j0, shift, n_per_h,
                  h_min, h_max, relaxation, dH, H_new, moment_out, measure, max_change)


def smoothing_nodes(Py_ssize_t start, Py_ssize_t n, int dim, const double[:, ::1] H,
                    const double[:, ::1] DvDx, const double[::1] moment,
                    const double[::1] table_n, const double[::1] table_psi,
                    const double[::1] table_slope, const int64_t[::1] table_index,
                    Py_ssize_t table_j0, int table_shift,
                    double n_per_h, double h_min, double h_max, double[:, ::1] dH,
                    double[:, ::1] H_new, double[::1] moment_out, bint measure_change=True,
                    double relaxation=1.0, int nthreads=1):
    """One node list's smoothing-scale pass: ``dH``, the ideal ``H_new`` and its moment.

    For internal nodes ``i = 0 .. n-1`` with flat index ``start + i``: writes
    ``dH[i] = -H[i] tr(DvDx[i]) / dim`` when ``dH`` has rows, and when ``H_new`` has rows
    the ideal H of spheral.physics.smoothing_scale.ideal_h from ``psi = moment[start + i]``
    (``moment_out[i] = psi`` when it has rows), its change of h scaled by ``relaxation``
    (1: the full rule). Arrays with zero rows are skipped. The nodes are cut into runs
    of at least 4096 on up to ``nthreads`` threads; each node's result is its own, so
    every count gives the same arrays.
    ``table_index[b]`` is the bracket of the double whose bits are those of
    ``table_psi[table_j0]`` plus ``b << table_shift``, for every ``b`` up to the bin of
    ``table_psi[m-1]`` plus one (spheral.physics.smoothing_scale._MomentTable builds it).

    Returns
    -------
    (bad, max_change) : (int, float)
        ``bad`` is the first node whose H trace, moment or result is not finite and
        positive (-1 if none; its outputs are unspecified), ``max_change`` the largest
        ``|tr(H_new)/tr(H) - 1|`` (0 without ``H_new``, or when not ``measure_change``:
        the derivative evaluation does not use it, and measuring costs a compare per
        node and a division per new maximum).
    """
    if dim < 1 or dim > 3:
        raise ValueError(f"_smoothing.smoothing_nodes: dim must be 1, 2 or 3, got {dim}")
    if not (0.0 < relaxation <= 1.0):
        raise ValueError(f"_smoothing.smoothing_nodes: relaxation must be in (0, 1], got "
                         f"{relaxation}")
    if start < 0 or n < 0:
        raise ValueError(f"_smoothing.smoothing_nodes: start and n must be >= 0, got {start}, {n}")
    cdef Py_ssize_t DD = dim * dim, m = table_n.shape[0], b
    _check("H", H.shape[0], n, H.shape[1], DD)
    cdef bint do_dh = dH.shape[0] > 0, do_ideal = H_new.shape[0] > 0
    cdef bint do_moment = moment_out.shape[0] > 0
    if do_dh:
        _check("dH", dH.shape[0], n, dH.shape[1], DD)
        _check("DvDx", DvDx.shape[0], n, DvDx.shape[1], DD)
    if do_ideal:
        _check("H_new", H_new.shape[0], n, H_new.shape[1], DD)
        if moment.shape[0] < start + n:
            raise ValueError(f"_smoothing.smoothing_nodes: 'moment' needs {start + n} rows, "
                             f"got {moment.shape[0]}")
        if m < 2 or table_psi.shape[0] != m or table_slope.shape[0] != m - 1:
            raise ValueError("_smoothing.smoothing_nodes: the moment table needs m >= 2 points "
                             "in table_n and table_psi and m - 1 in table_slope, got "
                             f"{m}, {table_psi.shape[0]} and {table_slope.shape[0]}")
        if not (0 <= table_j0 <= m - 2 and 0 <= table_shift < 63):
            raise ValueError(f"_smoothing.smoothing_nodes: table_j0 must be in 0..{m - 2} and "
                             f"table_shift in 0..62, got {table_j0} and {table_shift}")
        if table_index.shape[0] < _bin(&table_psi[m - 1], &table_psi[table_j0], table_shift) + 2:
            raise ValueError("_smoothing.smoothing_nodes: table_index does not reach the bin "
                             f"of table_psi[-1] plus one ({table_index.shape[0]} entries)")
        b = _first_outside(table_index, table_j0, m - 2)
        if b >= 0:
            raise ValueError(f"_smoothing.smoothing_nodes: table_index[{b}] = "
                             f"{table_index[b]} is outside {table_j0}..{m - 2}")
    if do_moment:
        if not do_ideal:
            raise ValueError("_smoothing.smoothing_nodes: 'moment_out' needs 'H_new'")
        _check("moment_out", moment_out.shape[0], n, -1, -1)
    cdef double change = 0.0
    cdef Py_ssize_t bad = -1
    if n == 0 or not (do_dh or do_ideal):
        return -1, 0.0
    cdef const double* dvdx = &DvDx[0, 0] if do_dh else NULL
    cdef double* dhp = &dH[0, 0] if do_dh else NULL
    cdef double* hn = &H_new[0, 0] if do_ideal else NULL
    cdef const double* mp = &moment[start] if do_ideal else NULL
    cdef const double* tn = &table_n[0] if do_ideal else NULL
    cdef const double* tp = &table_psi[0] if do_ideal else NULL
    cdef const double* sl = &table_slope[0] if do_ideal else NULL
    cdef double* mo = &moment_out[0] if do_moment else NULL
    cdef const int64_t* idx = &table_index[0] if do_ideal else NULL
    cdef Py_ssize_t nch = n // _NODES_PER_THREAD, c, i0, i1
    cdef Py_ssize_t cbad[_MAX_RUNS]
    cdef double cchange[_MAX_RUNS]
    nch = nch if nch < nthreads else nthreads
    nch = nch if nch < _MAX_RUNS else _MAX_RUNS
    nch = nch if nch > 1 else 1
    with nogil:
        if nch > 1:
            for c in prange(nch, num_threads=nch, schedule="static", chunksize=1):
                i0 = (c * n) // nch
                i1 = ((c + 1) * n) // nch
                cchange[c] = 0.0
                cbad[c] = _nodes_of(dim, i0, i1 - i0, &H[0, 0], dvdx, mp, tn, tp, sl, m, idx,
                                    table_j0, table_shift, n_per_h, h_min, h_max, relaxation,
                                    dhp, hn, mo, measure_change, &cchange[c])
        else:
            cchange[0] = 0.0
            cbad[0] = _nodes_of(dim, 0, n, &H[0, 0], dvdx, mp, tn, tp, sl, m, idx, table_j0,
                                table_shift, n_per_h, h_min, h_max, relaxation, dhp, hn, mo,
                                measure_change, &cchange[0])
        # the first bad node, and the largest change (exact in any order)
        for c in range(nch):
            if bad < 0 and cbad[c] >= 0:
                bad = (c * n) // nch + cbad[c]
            if cchange[c] > change:
                change = cchange[c]
    return bad, change
    with nogil:
        if dim == 1:
            bad = _nodes(1, n, &H[0, 0], dvdx, mp, tn, tp, sl, m, idx, table_j0, table_shift,
                         n_per_h, h_min, h_max, relaxation, dhp, hn, mo, measure_change,
                         &change)
        elif dim == 2:
            bad = _nodes(2, n, &H[0, 0], dvdx, mp, tn, tp, sl, m, idx, table_j0, table_shift,
                         n_per_h, h_min, h_max, relaxation, dhp, hn, mo, measure_change,
                         &change)
        else:
            bad = _nodes(3, n, &H[0, 0], dvdx, mp, tn, tp, sl, m, idx, table_j0, table_shift,
                         n_per_h, h_min, h_max, relaxation, dhp, hn, mo, measure_change,
                         &change)
    return bad, change
