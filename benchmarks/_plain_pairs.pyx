# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False, nonecheck=False
# The throughput reference of the SPH pair loop: a plain pair loop over the same pairs.
#
# ``plain_pairs`` does the least any SPH pair loop does -- r_ij, eta = H r for both
# nodes, kernel value and gradient for both (``kernel_eval`` of _kernel_eval.pxd), and
# an equal-and-opposite accumulation of m (gW_i + gW_j) into both nodes -- written the
# straightforward way (run-time dimension, memoryview indexing, det H per pair). It is
# not part of the package: benchmarks/_compiled.py builds it on first use (the package's
# compiler directives above, -O3) and benchmarks/bench_sph.py runs it beside
# ``_sph.sph_pairs`` on the same pairs to show what a plain C loop reaches on the same
# machine at the same moment. Layout as in spheral/_kernels/_sph.pyx.

from libc.math cimport sqrt
from libc.stdint cimport int64_t

from spheral._kernels._kernel_eval cimport kernel_eval
from spheral._kernels._sph_common cimport _det


def plain_pairs(const int64_t[::1] pi, const int64_t[::1] pj, int dim, int kind, double norm,
                const double[:, ::1] x, const double[:, ::1] H, const double[::1] m,
                double[:, ::1] acc, double[::1] wsum):
    """``acc_i -= m_j (gW_i + gW_j) / 2``, ``acc_j += m_i (gW_i + gW_j) / 2``, ``wsum += w``.

    ``gW = w'(eta) det H * H eta / |eta|`` with ``eta = H r_ij``; outputs accumulate.
    """
    cdef Py_ssize_t k, npairs = pi.shape[0], n = x.shape[0]
    cdef int64_t i, j
    cdef int a, b, D = dim
    cdef double r[3]
    cdef double ei[3]
    cdef double ej[3]
    cdef double g[3]
    cdef double s, si, sj, emi, emj, wi, dwi, wj, dwj, fi, fj
    if dim < 1 or dim > 3:
        raise ValueError(f"plain_pairs: dim must be 1, 2 or 3, got {dim}")
    if (pj.shape[0] < npairs or x.shape[1] != dim or H.shape[0] < n or H.shape[1] != dim * dim
            or m.shape[0] < n or acc.shape[0] < n or acc.shape[1] != dim or wsum.shape[0] < n):
        raise ValueError("plain_pairs: array shapes do not match the node count")
    with nogil:
        for k in range(npairs):
            i = pi[k]
            j = pj[k]
            for a in range(D):
                r[a] = x[i, a] - x[j, a]
            si = 0.0
            sj = 0.0
            for a in range(D):
                ei[a] = 0.0
                ej[a] = 0.0
                for b in range(D):
                    ei[a] = ei[a] + H[i, a * D + b] * r[b]
                    ej[a] = ej[a] + H[j, a * D + b] * r[b]
                si = si + ei[a] * ei[a]
                sj = sj + ej[a] * ej[a]
            emi = sqrt(si)
            emj = sqrt(sj)
            kernel_eval(kind, norm, emi, &wi, &dwi)
            kernel_eval(kind, norm, emj, &wj, &dwj)
            fi = dwi * _det(&H[i, 0], D) / emi if emi > 0.0 else 0.0
            fj = dwj * _det(&H[j, 0], D) / emj if emj > 0.0 else 0.0
            for a in range(D):
                s = 0.0
                for b in range(D):
                    s = s + fi * H[i, a * D + b] * ei[b] + fj * H[j, a * D + b] * ej[b]
                g[a] = 0.5 * s
                acc[i, a] -= m[j] * g[a]
                acc[j, a] += m[i] * g[a]
            wsum[i] += wi
            wsum[j] += wj
