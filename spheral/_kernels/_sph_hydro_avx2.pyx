# The hydrodynamics pair pass compiled for processors with AVX2: the source of
# _sph_hydro.pyx, included as it is, built by setup.py with -mavx2 -mno-fma (on x86-64
# only). spheral._kernels._sph takes its sph_pairs at import when spheral._kernels._simd says
# the processor has AVX2. FMA stays off, so no multiply-add is contracted and the results are
# the same bit for bit as the baseline build's (tests/kernels/test_avx2_builds.py);
# the 256-bit registers only widen the loops the compiler already packs.

include "_sph_hydro.pyx"
