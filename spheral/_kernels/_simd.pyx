# The processor's SIMD level, and the one switch of every kernel that has a SIMD path.
#
# Two kinds of kernel have one today:
#   * the density and hydro pair passes, built twice from one source (``_sph_density`` and
#     ``_sph_density_avx2``, ``_sph_hydro`` and ``_sph_hydro_avx2``, the second with
#     -mavx2 -mno-fma on x86-64); ``spheral._kernels._sph`` hands out one build or the
#     other;
#   * the neighbour search's candidate selection, an AVX2 path compiled into
#     ``_neighbors`` beside the SSE2 / scalar one and picked through function pointers.
# Every path gives the same results bit for bit (tests/kernels/test_avx2_builds.py,
# tests/neighbors/test_neighbor_search.py); the choice only changes the speed.
#
# The processor is asked here, once, in a module compiled for the baseline target
# (importing an AVX2 build on a processor without AVX2 could fault in its module set-up
# already). The environment variable SPHERAL_SIMD picks the level at import: "auto" (or
# unset, or "avx2") uses AVX2 where the processor has it, "baseline" (or "off", "0")
# never does. ``select`` switches every kernel at once at run time.

import os
import warnings

ENV = "SPHERAL_SIMD"
_OFF = ("baseline", "off", "none", "0", "no", "false")
_ON = ("", "auto", "avx2", "1", "yes", "true")

cdef extern from *:
    """
    static int sph_simd_cpu_has_avx2(void) {
    #if defined(__GNUC__) && (defined(__x86_64__) || defined(__i386__))
        __builtin_cpu_init();
        return __builtin_cpu_supports("avx2") ? 1 : 0;
    #else
        return 0;
    #endif
    }
    """
    int sph_simd_cpu_has_avx2() noexcept nogil


def cpu_has_avx2():
    """True if the processor and operating system support AVX2 (x86-64 with GCC or Clang)."""
    return bool(sph_simd_cpu_has_avx2())


def requested():
    """The level SPHERAL_SIMD asks for: True for AVX2 where available (the default), False
    for the baseline paths. An unknown value warns and counts as the default."""
    value = os.environ.get(ENV, "auto").strip().lower()
    if value in _OFF:
        return False
    if value not in _ON:
        from spheral.errors import SpheralWarning

        warnings.warn(f"{ENV}={os.environ[ENV]!r} is not one of 'auto', 'avx2', 'baseline'; "
                      "using 'auto'", SpheralWarning, stacklevel=2)
    return True


def use_avx2(avx2=None):
    """Whether kernels should take their AVX2 path: ``avx2`` (None: what SPHERAL_SIMD
    asks for) and the processor has it."""
    want = requested() if avx2 is None else bool(avx2)
    return want and cpu_has_avx2()


def select(avx2=None):
    """Switch every kernel with a SIMD path to AVX2 (``avx2`` true, where the processor
    has it) or to the baseline (false); None takes SPHERAL_SIMD's choice.

    Returns
    -------
    dict
        ``{"pair passes": bool, "neighbour search": bool}``: whether each now runs AVX2
        (False where that path was not built, as off x86-64).
    """
    from spheral._kernels import _neighbors, _sph

    on = use_avx2(avx2)
    return {"pair passes": _sph.select_simd(on), "neighbour search": _neighbors.select_simd(on)}


def in_use():
    """What :func:`select` returned last, or the choice made at import."""
    from spheral._kernels import _neighbors, _sph

    return {"pair passes": _sph.simd_in_use(), "neighbour search": _neighbors.simd_in_use()}
