# The compiled ghost refresh: every field of every node list through every boundary in one
# call.
#
# When ghosts are (re)created, spheral.boundaries._plan builds for each node list one gather
# table over all boundaries, in boundary order: the control row and the ghost row of every
# ghost, cut into segments (one per boundary that has ghosts there). A later boundary's
# controls may be an earlier boundary's ghosts (corners and edges chain that way), so the
# segments run in order and each reads rows the previous ones have written.
#
# Each segment maps values by an operation chosen per value shape when the plan first sees
# that shape:
#   COPY    scalars, the identity operator, values that are not tensors over space;
#   SIGNS   an operator diagonal with entries +-1 (a mirror through an axis-aligned plane):
#           each component times its sign, plus +0.0 as the contraction's accumulator gives
#           it, except for a single 1D value (one ghost in 1D), which numpy's dot multiplies
#           as two scalars;
#   TENSOR  any other operator R, contracted with every axis of the value in turn, first
#           axis first (R v, R T R^T, ...): the order Boundary._apply_plan uses;
# and positions by the boundary's affine map:
#   MIRROR  x' = x - (2 d) n with d = sum_k (x_k - p_k) n_k (ReflectingBoundary);
#   OFFSET  x' = x + o_g, a translation per ghost (PeriodicBoundary).
# SIGNS, COPY, MIRROR (for axis-aligned planes) and OFFSET give the numpy path's values bit
# for bit. TENSOR sums its products in index order where numpy's dot may order or fuse them
# otherwise, so for planes not aligned with the axes the two agree to round-off.
#
# Fields are read through the buffer protocol (any rank, C-contiguous rows of ncomp
# entries), so the loop over fields creates no array views and calls no Python code; a
# field the plan cannot take (another node list, another node count, a value shape larger
# than the plan supports) is returned to the caller, which runs the Python path for it.

from cpython.buffer cimport PyBUF_C_CONTIGUOUS, PyBUF_WRITABLE, PyBuffer_Release, PyObject_GetBuffer
from libc.string cimport memset

cdef enum:
    OP_COPY = 0
    OP_SIGNS = 1
    OP_TENSOR = 2
    OP_MIRROR = 3
    OP_OFFSET = 4
    OP_NONE = 5
    MAX_COMP = 81       # a rank-4 tensor in 3D


cdef class ShapeOps:
    """Per-segment operations for values of one shape on one node list."""
    cdef public int[::1] op            # per segment
    cdef public double[:, ::1] coef     # per segment: signs (ncomp) or R (dim*dim) or p,n (2 dim)
    cdef public Py_ssize_t ncomp
    cdef public int rank
    cdef public int dim

    def __init__(self, op, coef, Py_ssize_t ncomp, int rank, int dim):
        self.op = op
        self.coef = coef
        self.ncomp = ncomp
        self.rank = rank
        self.dim = dim


cdef class NodePlan:
    """The gather table of one node list: control and ghost rows over all boundaries."""
    cdef public long long[::1] control
    cdef public long long[::1] ghost
    cdef public long long[::1] seg          # segment k covers rows seg[k]:seg[k+1]
    cdef public double[:, ::1] offset       # per ghost row (OFFSET segments; zeros elsewhere)
    cdef public Py_ssize_t n_internal
    cdef public Py_ssize_t num_nodes
    cdef public object node_list
    cdef public ShapeOps positions
    cdef public dict shapes                 # value shape -> ShapeOps
    cdef public object make_ops             # callable(shape) -> ShapeOps (plan side)

    def __init__(self, node_list, control, ghost, seg, offset, Py_ssize_t n_internal,
                 Py_ssize_t num_nodes, ShapeOps positions, make_ops):
        self.node_list = node_list
        self.control = control
        self.ghost = ghost
        self.seg = seg
        self.offset = offset
        self.n_internal = n_internal
        self.num_nodes = num_nodes
        self.positions = positions
        self.shapes = {}
        self.make_ops = make_ops


cdef void _apply(double* v, Py_ssize_t nc, NodePlan p, ShapeOps ops) noexcept nogil:
    cdef Py_ssize_t s, k, q, j, a, c, g, stride, block, lo, hi, i0, i1, i2
    cdef Py_ssize_t nseg = p.seg.shape[0] - 1
    cdef int op, dim = ops.dim, rank = ops.rank
    cdef double d, acc
    cdef double tmp[MAX_COMP]
    cdef double out[MAX_COMP]
    cdef double* vg
    cdef double* vc
    for s in range(nseg):
        op = ops.op[s]
        lo = p.seg[s]
        hi = p.seg[s + 1]
        if op == OP_NONE:
            continue
        for k in range(lo, hi):
            c = p.control[k]
            g = p.ghost[k]
            vc = v + c * nc
            vg = v + g * nc
            if op == OP_COPY:
                for q in range(nc):
                    vg[q] = vc[q]
            elif op == OP_SIGNS:
                if dim == 1 and hi - lo == 1:
                    for q in range(nc):
                        vg[q] = vc[q] * ops.coef[s, q]
                else:
                    for q in range(nc):
                        vg[q] = vc[q] * ops.coef[s, q] + 0.0
            elif op == OP_TENSOR:
                for q in range(nc):
                    tmp[q] = vc[q]
                # contract axis a (0 = first value axis) with R: stride of that axis
                stride = nc
                for a in range(rank):
                    stride = stride // dim
                    block = stride * dim
                    for q in range(nc):
                        # q = i0 * block + i1 * stride + i2, i1 the index on axis a
                        i0 = q // block
                        i1 = (q // stride) % dim
                        i2 = q % stride
                        acc = 0.0
                        for j in range(dim):
                            acc = acc + ops.coef[s, i1 * dim + j] * tmp[i0 * block + j * stride + i2]
                        out[q] = acc
                    for q in range(nc):
                        tmp[q] = out[q]
                for q in range(nc):
                    vg[q] = tmp[q]
            elif op == OP_MIRROR:
                d = 0.0
                for q in range(nc):
                    d = d + (vc[q] - ops.coef[s, q]) * ops.coef[s, nc + q]
                d = 2.0 * d
                for q in range(nc):
                    vg[q] = vc[q] - d * ops.coef[s, nc + q]
            elif op == OP_OFFSET:
                for q in range(nc):
                    vg[q] = vc[q] + p.offset[k, q]


cdef bint _refresh_one(object arr, NodePlan p, ShapeOps ops) except -1:
    cdef Py_buffer view
    cdef Py_ssize_t n, nc
    PyObject_GetBuffer(arr, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE)
    try:
        n = view.len // sizeof(double)
        if p.num_nodes == 0 or n % p.num_nodes != 0:
            return False
        nc = n // p.num_nodes
        if nc != ops.ncomp or nc > MAX_COMP:
            return False
        with nogil:
            _apply(<double*>view.buf, nc, p, ops)
    finally:
        PyBuffer_Release(&view)
    return True


def refresh(dict plans, fields, type field_type, type field_list_type, str position_name):
    """Fill the ghost rows of ``fields`` (an iterable of Fields and FieldLists, other
    entries skipped).

    Parameters
    ----------
    plans : dict
        ``id(node_list)`` -> :class:`NodePlan`.
    fields : iterable
        Fields and FieldLists (other objects are skipped); each Field is refreshed once.
    field_type, field_list_type : type
        :class:`spheral.Field` and :class:`spheral.FieldList`.
    position_name : str
        The name of the position fields (mapped by the affine map).

    Returns
    -------
    list
        The Fields the plan could not refresh (the caller takes them through the
        boundaries' own methods).
    """
    cdef list left = []
    cdef set seen = set()
    cdef object entry, f
    for entry in fields:
        if isinstance(entry, field_type):
            _refresh_field(entry, plans, position_name, seen, left)
        elif isinstance(entry, field_list_type):
            for f in entry._fields:
                _refresh_field(f, plans, position_name, seen, left)
    return left


cdef int _refresh_field(object f, dict plans, str position_name, set seen,
                        list left) except -1:
    cdef NodePlan p
    cdef ShapeOps ops
    cdef object nl, shape
    if id(f) in seen:
        return 0
    seen.add(id(f))
    nl = f._node_list
    p = plans.get(id(nl))
    if p is None or p.node_list is not nl:
        left.append(f)
        return 0
    if nl._n_internal != p.n_internal or nl._n_internal + nl._n_ghost != p.num_nodes:
        left.append(f)
        return 0
    if p.seg.shape[0] <= 1:
        return 0            # no ghost rows on this list
    if f._zero_pending:
        f._zeroed()
    if f._name == position_name:
        ops = p.positions
    else:
        shape = f._shape
        ops = p.shapes.get(shape)
        if ops is None:
            ops = p.make_ops(shape)
            p.shapes[shape] = ops
    if not _refresh_one(f._data, p, ops):
        left.append(f)
    return 0


def resize_ghost_rows(list refs, Py_ssize_t n_total):
    """Set the row count of the Fields behind ``refs`` (weak references) to ``n_total``
    where only the ghost rows change and the field's buffer has room: ``Field._resize``'s
    common case (ghosts are recreated every cycle within the spare rows), new rows 0.

    Returns
    -------
    list
        The live Fields whose buffer is too small, for ``Field._resize``.
    """
    cdef list left = []
    cdef object ref, f, buf
    cdef Py_ssize_t n_old
    for ref in refs:
        f = ref()
        if f is None:
            continue
        n_old = f._data.shape[0]
        if n_old == n_total:
            continue
        buf = f._buffer
        if n_total > buf.shape[0]:
            left.append(f)
            continue
        f._data = buf[:n_total]
        if n_total > n_old:
            _zero_rows(buf, n_old, n_total)
    return left


cdef int _zero_rows(object buf, Py_ssize_t lo, Py_ssize_t hi) except -1:
    # buf[lo:hi] = 0.0 for a C-contiguous float64 buffer (memset: +0.0 in every entry)
    cdef Py_buffer view
    cdef Py_ssize_t rows = buf.shape[0], row_bytes
    PyObject_GetBuffer(buf, &view, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE)
    try:
        if rows > 0:
            row_bytes = view.len // rows
            memset(<char*>view.buf + lo * row_bytes, 0, (hi - lo) * row_bytes)
    finally:
        PyBuffer_Release(&view)
    return 0


def zero_ghost_rows(list refs, Py_ssize_t n_internal):
    """Set every row from ``n_internal`` on to 0.0 in the Fields behind ``refs`` (weak
    references), keeping their row counts and arrays: the values a zeroed and regrown
    ghost count gives (``resize_ghost_rows``), for ghosts made anew in the rows they had."""
    cdef object ref, f
    cdef Py_ssize_t n_total
    for ref in refs:
        f = ref()
        if f is None:
            continue
        n_total = f._data.shape[0]
        if n_total > n_internal:
            _zero_rows(f._data, n_internal, n_total)
