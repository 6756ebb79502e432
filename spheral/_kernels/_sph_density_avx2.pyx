# The density, density-node and zeroth-moment passes compiled for processors with AVX2:
# the source of _sph_density.pyx, included as it is, built by setup.py with -mavx2
# -mno-fma (on x86-64 only). spheral._kernels._sph takes its functions at import when the
# processor has AVX2 (select_simd). FMA stays off, so the results are the same bit for
# bit as the baseline build's (tests/kernels/test_avx2_builds.py).

include "_sph_density.pyx"
