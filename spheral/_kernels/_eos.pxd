# The equation-of-state passes of the update policies on raw buffers, for other kernels (the
# compiled policy ops of _update.pyx).

cdef Py_ssize_t pressure_into(tuple form, const double* rho, const double* eps, double* out,
                              Py_ssize_t n) except -2
cdef Py_ssize_t sound_speed_into(tuple form, const double* eps, double* out,
                                 Py_ssize_t n) except -2
