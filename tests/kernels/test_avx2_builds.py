"""The AVX2 builds (``_sph_hydro_avx2``, ``_sph_density_avx2``: the same sources compiled
with -mavx2 -mno-fma) give the baseline builds' results bit for bit: the hydro pass on the
general loop (1D, 2D, anisotropic H, every optional feature) and the isotropic lean loop
(3D), the density pass (gather and scatter), its node pass with the equation of state, the
zeroth moment and the kernel table; ``_sph.select_simd`` switches between them, and
``_simd.select`` switches them with the neighbour search, at import from SPHERAL_SIMD."""

import os
import subprocess
import sys

import numpy as np
import pytest

from spheral._kernels import _simd, _sph, _sph_density, _sph_hydro
from spheral.eos import GammaLawGas
from spheral.kernels import CubicSpline, NBSpline, WendlandC4

avx2 = pytest.importorskip("spheral._kernels._sph_hydro_avx2",
                           reason="the AVX2 build exists on x86-64 only")
davx2 = pytest.importorskip("spheral._kernels._sph_density_avx2",
                            reason="the AVX2 build exists on x86-64 only")
if not _simd.cpu_has_avx2():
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


def _same_bits(a, b):
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("aniso", [False, True], ids=["isotropic", "anisotropic"])
def test_density_avx2_build_gives_the_baseline_bits(dim, aniso):
    kernel = (NBSpline(5, dim) if dim == 2 else WendlandC4(dim))
    x, v, H, c, lid, pi, pj, G, fshear = _problem(dim, {1: 300, 2: 400, 3: 500}[dim],
                                                 7 * dim + aniso, aniso)
    n = x.shape[0]
    eps = np.random.default_rng(dim).uniform(0.5, 2.0, n)
    outs = []
    for mod in (_sph_density, davx2):
        got = {}
        for scatter in (False, True):
            sums = [np.full(n, np.nan) for _ in range(3)]
            det = np.empty(n)
            mod.density_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, c["m"], lid, *sums,
                            scatter=scatter, zero=True, det_out=det)
            rho, om, P, cs = (np.empty(n) for _ in range(4))
            mod.density_nodes(0, n, dim, 0.7, c["m"], H, *sums, 0.0, np.inf, True, True,
                              rho, om, eos=GammaLawGas(5.0 / 3.0, min_pressure=0.0).fused_form(),
                              eps=eps, P_out=P, cs_out=cs, det=det)
            got.update({f"{scatter}:{k}": a for k, a in
                        zip(("rho", "wsum", "etawsum", "det", "rho_n", "omega", "P", "cs"),
                            (*sums, det, rho, om, P, cs))})
        moment = np.full(n, np.nan)
        mod.zeroth_moment_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, c["m"], c["rho"],
                              lid, moment, zero=True)
        got["moment"] = moment
        eta = np.linspace(0.0, 2.5, 1001)
        w, dw = np.empty_like(eta), np.empty_like(eta)
        mod.kernel_values(kernel.kind, kernel.norm, eta, w, dw)
        got["w"], got["dw"] = w, dw
        outs.append(got)
    ref, new = outs
    for name in ref:
        assert _same_bits(ref[name], new[name]), name
    assert np.all(np.isfinite(ref["True:rho_n"])) and np.any(ref["moment"] != 0.0)


def test_select_simd_switches_the_builds():
    try:
        assert _sph.select_simd(False) is False
        assert _sph.sph_pairs is _sph_hydro.sph_pairs
        assert _sph.density_sum is _sph_density.density_sum
        assert _sph.zeroth_moment_sum is _sph_density.zeroth_moment_sum
        assert _sph.select_simd(True) is True
        assert _sph.sph_pairs is avx2.sph_pairs
        assert _sph.density_sum is davx2.density_sum
        assert _sph.density_nodes is davx2.density_nodes
    finally:
        _sph.select_simd(True)


def test_one_switch_for_every_simd_path():
    from spheral._kernels import _neighbors

    try:
        assert _simd.select(False) == {"pair passes": False, "neighbour search": False}
        assert _sph.sph_pairs is _sph_hydro.sph_pairs
        assert not _neighbors.simd_in_use()
        assert _simd.select(True) == {"pair passes": True, "neighbour search": True}
        assert _sph.sph_pairs is avx2.sph_pairs and _simd.in_use()["neighbour search"]
    finally:
        _simd.select()


@pytest.mark.parametrize("value, expected", [("baseline", False), ("off", False),
                                             ("auto", True), ("avx2", True)])
def test_spheral_simd_chooses_at_import(value, expected):
    code = ("from spheral._kernels import _simd, _sph; import spheral; "
            "print(_simd.in_use(), _sph.sph_pairs.__module__)")
    env = dict(os.environ, SPHERAL_SIMD=value)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout
    assert out.count(str(expected)) == 2, out
    assert out.strip().endswith("_avx2") == expected, out


def test_an_unknown_spheral_simd_value_warns_and_takes_the_default(monkeypatch):
    from spheral.errors import SpheralWarning

    monkeypatch.setenv("SPHERAL_SIMD", "sse9")
    with pytest.warns(SpheralWarning, match="SPHERAL_SIMD='sse9'"):
        assert _simd.requested() is True
