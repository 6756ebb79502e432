"""The AVX2 build of the hydro pair pass (``_sph_hydro_avx2``, the same source compiled
with -mavx2 -mno-fma) gives the baseline build's results bit for bit, on the general loop
(1D, 2D, anisotropic H, every optional feature) and the isotropic lean loop (3D); and
``_sph.select_simd`` switches between them."""

import numpy as np
import pytest

from spheral._kernels import _sph, _sph_hydro
from spheral.kernels import CubicSpline, WendlandC4

avx2 = pytest.importorskip("spheral._kernels._sph_hydro_avx2",
                           reason="the AVX2 build exists on x86-64 only")
if not _sph_hydro.cpu_has_avx2():
    pytest.skip("this processor has no AVX2", allow_module_level=True)


def _problem(dim, n, seed, aniso):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, (n, dim))
    v = rng.normal(size=(n, dim))
    h = 1.2 * n ** (-1.0 / dim) * rng.uniform(0.8, 1.25, n)
    H = np.eye(dim)[None] / h[:, None, None]
    if aniso and dim > 1:
        A = rng.normal(scale=0.2, size=(n, dim, dim))
        H = H + np.einsum("kab,kcb->kac", A, A) / h[:, None, None]
    cols = dict(m=rng.uniform(0.5, 1.5, n), rho=rng.uniform(0.5, 2.0, n),
                P=rng.uniform(-0.2, 1.0, n), cs=rng.uniform(0.5, 1.5, n),
                om=rng.uniform(0.8, 1.2, n))
    lid = (np.arange(n) >= n // 2).astype(np.int64)
    i, j = np.triu_indices(n, 1)
    near = np.linalg.norm(x[i] - x[j], axis=1) < 2.0 * h.max()
    pi = np.ascontiguousarray(i[near], np.int64)
    pj = np.ascontiguousarray(j[near], np.int64)
    G = rng.normal(size=(n, dim * dim))
    fshear = rng.uniform(0.0, 1.0, n)
    return x, v, H.reshape(n, dim * dim), cols, lid, pi, pj, G, fshear


def _run(fn, kernel, prob, full):
    x, v, H, c, lid, pi, pj, G, fshear = prob
    n, D = x.shape
    out = dict(DvDt=np.zeros((n, D)), DepsDt=np.zeros(n), DvDx=np.zeros((n, D * D)),
               M=np.zeros((n, D * D)), rho_sum=np.zeros(n), wsum=np.zeros(n),
               nneigh=np.zeros(n), max_q=np.zeros(n), xsph_dv=np.zeros((n if full else 1, D)),
               xsph_w=np.zeros(n if full else 1), pacc=np.zeros((len(pi), D)))
    bad = fn(pi, pj, D, kernel.kind, kernel.norm, x, v, H, c["m"], c["rho"], c["P"], c["cs"],
             c["om"], lid, 1.0, 1.5, 0.01, full, full, full, fshear if full else np.zeros(1),
             full, G if full else np.zeros((1, D * D)), 0.5, 0.1, 0.3 if full else 0.0, 4.0,
             0.4, full, True, out["DvDt"], out["DepsDt"], out["DvDx"], out["M"],
             out["rho_sum"], out["wsum"], out["nneigh"], out["max_q"], out["xsph_dv"],
             out["xsph_w"], out["pacc"], 0)
    return bad, out


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("aniso", [False, True], ids=["isotropic", "anisotropic"])
@pytest.mark.parametrize("full", [False, True], ids=["lean", "all features"])
def test_avx2_build_gives_the_baseline_bits(dim, aniso, full):
    kernel = (WendlandC4 if dim == 3 else CubicSpline)(dim)
    prob = _problem(dim, {1: 300, 2: 400, 3: 500}[dim], 11 * dim + aniso + 2 * full, aniso)
    bad0, ref = _run(_sph_hydro.sph_pairs, kernel, prob, full)
    bad1, got = _run(avx2.sph_pairs, kernel, prob, full)
    assert bad0 == bad1 == -1
    assert len(prob[5]) > 2 * prob[0].shape[0]
    for name in ref:
        assert np.array_equal(ref[name].view(np.uint64), got[name].view(np.uint64)), name
    assert np.any(ref["DvDt"] != 0.0) and np.any(ref["M"] != 0.0)


def test_select_simd_switches_the_build():
    try:
        assert _sph.select_simd(False) is False
        assert _sph.sph_pairs is _sph_hydro.sph_pairs
        assert _sph.select_simd(True) is True
        assert _sph.sph_pairs is avx2.sph_pairs
    finally:
        _sph.select_simd(True)
