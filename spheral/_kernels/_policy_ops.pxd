# The check-then-write element loops of the standard update policies, for other kernels
# (the compiled policy ops of _update.pyx) to call on raw buffers.

cdef enum:
    OP_INCREMENT = 1          # f + m * src
    OP_INCREMENT_BOUNDED = 2  # clamp(f + m * src, lo, hi)
    OP_REPLACE = 3            # src
    OP_REPLACE_BOUNDED = 4    # clamp(src, lo, hi)
    OP_MAX_REPLACE = 5        # max(f, src), a NaN f replaced

cdef Py_ssize_t apply_op(int op, double* f, const double* src, double m, double lo,
                         double hi, Py_ssize_t n) noexcept nogil
