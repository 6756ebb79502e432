"""The isotropic lean path of the hydro pair pass (3D, packed node records) against the
numpy reference (1e-12), and its fallbacks: anisotropic H, a density to report, any pair
order, the scratch block kept between calls. The 2D cases run the same checks through
the general loop, which 2D takes."""

import sys
from pathlib import Path

import numpy as np
import pytest

from spheral._kernels import _sph
from spheral.kernels import CubicSpline, WendlandC4

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "physics"))
from _sph_reference import sph_pairs_reference  # noqa: E402

OUTPUTS = ("DvDt", "DepsDt", "DvDx", "M", "rho_sum", "wsum", "nneigh", "max_q", "pacc")


def _problem(dim, n, seed, aniso_node=None):
    """Random nodes with isotropic H (one node anisotropic if ``aniso_node``), and the
    pairs within twice the largest support, sorted by i then j."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, (n, dim))
    v = rng.normal(size=(n, dim))
    h = 0.5 * n ** (-1.0 / dim) * rng.uniform(0.8, 1.25, n)
    H = np.eye(dim)[None] / h[:, None, None]
    if aniso_node is not None:
        H[aniso_node, 0, dim - 1] = H[aniso_node, dim - 1, 0] = 0.1 / h[aniso_node]
    m = rng.uniform(0.5, 1.5, n)
    rho = rng.uniform(0.5, 2.0, n)
    P = rng.uniform(-0.2, 1.0, n)
    cs = rng.uniform(0.5, 1.5, n)
    om = rng.uniform(0.8, 1.2, n)
    lid = (np.arange(n) >= n // 2).astype(np.int64)
    i, j = np.triu_indices(n, 1)
    near = np.linalg.norm(x[i] - x[j], axis=1) < 2.0 * h.max()
    pi = np.ascontiguousarray(i[near], np.int64)
    pj = np.ascontiguousarray(j[near], np.int64)
    return x, v, H, m, rho, P, cs, om, lid, pi, pj


def _call(kernel, prob, *, with_M=True, with_rho=True, linear=False, quadratic=False,
          fill=0.0, n_positive=0):
    x, v, H, m, rho, P, cs, om, lid, pi, pj = prob
    n, D = x.shape
    z = lambda *shape: np.full(shape, fill)
    out = dict(DvDt=z(n, D), DepsDt=z(n), DvDx=z(n, D * D), M=z(n if with_M else 0, D * D),
               rho_sum=z(n if with_rho else 0), wsum=z(n), nneigh=z(n), max_q=z(n),
               xsph_dv=z(1, D), xsph_w=z(1), pacc=z(len(pi), D))
    bad = _sph.sph_pairs(pi, pj, D, kernel.kind, kernel.norm, x, v, H.reshape(n, D * D), m, rho,
                         P, cs, om, lid, 1.0, 1.5, 0.01, linear, quadratic, False, np.zeros(1),
                         False, np.zeros((1, D * D)), 0.5, 0.1, 0.0, 4.0, 0.4, False, True,
                         out["DvDt"], out["DepsDt"], out["DvDx"], out["M"], out["rho_sum"],
                         out["wsum"], out["nneigh"], out["max_q"], out["xsph_dv"], out["xsph_w"],
                         out["pacc"], n_positive)
    return bad, out


def _reference(kernel, prob):
    x, v, H, m, rho, P, cs, om, lid, pi, pj = prob
    return sph_pairs_reference(kernel, pi, pj, x, v, H, m, rho, P, cs, 1.0 / om, lid, 1.0, 1.5,
                               0.01)


def _assert_close(out, ref, keys=OUTPUTS, tol=1e-12):
    for k in keys:
        a, b = out[k].reshape(ref[k].shape), ref[k]
        scale = max(np.abs(b).max(), 1e-300)
        assert np.abs(a - b).max() <= tol * scale, k


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kernel_cls", [WendlandC4, CubicSpline])
def test_isotropic_lean_path_matches_reference(dim, kernel_cls):
    kernel = kernel_cls(dim)
    prob = _problem(dim, 150, 11 + dim)
    ref = _reference(kernel, prob)
    assert ref["nneigh"].mean() > 4 and np.abs(ref["M"]).max() > 0 and np.abs(ref["max_q"]).max() > 0
    bad, out = _call(kernel, prob, fill=np.nan)          # every output overwritten
    assert bad == -1
    _assert_close(out, ref)
    M = out["M"].reshape(-1, dim, dim)
    np.testing.assert_array_equal(M, np.swapaxes(M, 1, 2))   # mirrored: exactly symmetric


@pytest.mark.parametrize("dim", [2, 3])
def test_isotropic_lean_path_optional_outputs_and_viscosity_forms(dim):
    """Without rows for M and rho_sum those are not computed; the other outputs still
    match the reference."""
    kernel = WendlandC4(dim)
    prob = _problem(dim, 120, 21 + dim)
    ref = _reference(kernel, prob)
    _, out = _call(kernel, prob, with_M=False, with_rho=False, fill=np.nan)
    assert out["M"].shape[0] == 0 and out["rho_sum"].shape[0] == 0
    _assert_close(out, ref, keys=("DvDt", "DepsDt", "DvDx", "wsum", "nneigh", "max_q", "pacc"))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("linear,quadratic", [(True, False), (False, True), (True, True)])
def test_isotropic_lean_path_viscosity_forms_match_general_loop(dim, linear, quadratic):
    """The linear / quadratic expansions of the viscosity: the lean path against the
    general loop's isotropic path (taken when a feature is switched on with no effect:
    the tensile correction with a factor of 0 is off, so use Balsara with f = 1)."""
    kernel = WendlandC4(dim)
    prob = _problem(dim, 120, 31 + dim)
    x, v, H, m, rho, P, cs, om, lid, pi, pj = prob
    n, D = x.shape
    _, lean = _call(kernel, prob, linear=linear, quadratic=quadratic)
    full = {k: np.zeros_like(val) for k, val in lean.items()}
    _sph.sph_pairs(pi, pj, D, kernel.kind, kernel.norm, x, v, H.reshape(n, D * D), m, rho, P,
                   cs, om, lid, 1.0, 1.5, 0.01, linear, quadratic, True, np.ones(n), False,
                   np.zeros((1, D * D)), 0.5, 0.1, 0.0, 4.0, 0.4, False, True, full["DvDt"],
                   full["DepsDt"], full["DvDx"], full["M"], full["rho_sum"], full["wsum"],
                   full["nneigh"], full["max_q"], full["xsph_dv"], full["xsph_w"], full["pacc"])
    assert np.abs(full["max_q"]).max() > 0
    _assert_close(lean, full)


@pytest.mark.parametrize("dim", [2, 3])
def test_isotropic_lean_path_any_pair_order_and_kept_scratch(dim):
    """Shuffled pairs give the same sums; a call after a larger and a smaller problem
    (the kept scratch regrown, then reused) gives the same bits as the first."""
    kernel = WendlandC4(dim)
    prob = _problem(dim, 100, 41 + dim)
    _, a = _call(kernel, prob)
    x, v, H, m, rho, P, cs, om, lid, pi, pj = prob
    perm = np.random.default_rng(5).permutation(len(pi))
    shuffled = prob[:9] + (np.ascontiguousarray(pi[perm]), np.ascontiguousarray(pj[perm]))
    _, b = _call(kernel, shuffled, fill=np.nan)
    b["pacc"][perm] = b["pacc"].copy()
    for k in OUTPUTS:
        scale = max(np.abs(a[k]).max(), 1e-300)
        assert np.abs(a[k] - b[k]).max() <= 1e-13 * scale, k
    _call(kernel, _problem(dim, 400, 3))
    _call(kernel, _problem(dim, 30, 4))
    _, c = _call(kernel, prob, fill=7.0)
    for k in OUTPUTS:
        np.testing.assert_array_equal(a[k], c[k])


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("where", [0, 57, 99])
def test_anisotropic_node_takes_the_general_path(dim, where):
    """One anisotropic H anywhere stops the record pass; the general loop's result
    matches the reference."""
    kernel = WendlandC4(dim)
    prob = _problem(dim, 100, 51 + dim, aniso_node=where)
    ref = _reference(kernel, prob)
    bad, out = _call(kernel, prob, fill=np.nan)
    assert bad == -1
    _assert_close(out, ref)


@pytest.mark.parametrize("dim", [2, 3])
def test_isotropic_lean_path_density_check(dim):
    """A non-positive (or NaN) density below n_positive is reported as in the general
    loop: its index returned, the outputs zeroed, the pairs skipped; nodes from
    n_positive on are not checked."""
    kernel = WendlandC4(dim)
    prob = list(_problem(dim, 60, 61 + dim))
    good_bad, good = _call(kernel, tuple(prob))
    assert good_bad == -1
    for k, value in ((7, 0.0), (31, -1.0), (12, np.nan)):
        rho = prob[4].copy()
        rho[k] = value
        rho[k + 3] = value
        p = tuple(prob[:4] + [rho] + prob[5:])
        bad, out = _call(kernel, p, fill=np.nan, n_positive=60)
        assert bad == k
        for name in ("DvDt", "DepsDt", "DvDx", "M", "rho_sum", "wsum", "nneigh", "max_q"):
            assert np.all(out[name] == 0.0), name
        bad, _ = _call(kernel, p, n_positive=k)
        assert bad == -1


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_prepared_pass_gives_sph_pairs_results_and_the_reference(dim):
    """HydroPass (options once, arrays bound once, run per evaluation) against the
    42-argument entry point, bit for bit, and against the numpy reference; a second run
    after the inputs change in place reads the new values through the same views."""
    kernel = WendlandC4(dim) if dim > 1 else CubicSpline(1)
    prob = _problem(dim, 60, 40 + dim)
    x, v, H, m, rho, P, cs, om, lid, pi, pj = prob
    n, D = x.shape
    bad, direct = _call(kernel, prob)
    hp = _sph.HydroPass(dim=D, kind=kernel.kind, norm=kernel.norm, Cl=1.0, Cq=1.5, eps2=0.01,
                        linear_in_expansion=False, quadratic_in_expansion=False,
                        balsara=False, limiter=False, eta_crit=0.5, eta_fold=0.1,
                        eps_tensile=0.0, n_tensile=4.0, WnPerh=0.4, xsph=False,
                        compatible=True)
    out = {k: np.zeros_like(val) for k, val in direct.items()}
    with pytest.raises(ValueError, match="bind"):
        hp.run()
    hp.bind(pi, pj, lid, x, v, H.reshape(n, D * D), m, rho, P, cs, om, out["DvDt"],
            out["DepsDt"], out["DvDx"], out["wsum"], out["nneigh"], out["max_q"], Mc=out["M"],
            rho_sum=out["rho_sum"])
    hp.set_pacc(out["pacc"])
    assert hp.run() == bad == -1
    for k in OUTPUTS:
        assert out[k].tobytes() == direct[k].tobytes(), k
    _assert_close(out, _reference(kernel, prob))
    v *= 0.5                                  # in place: the bound views see it
    assert hp.run() == -1
    _assert_close(out, _reference(kernel, prob))
    # a feature that is on needs its arrays
    xs = _sph.HydroPass(dim=D, kind=kernel.kind, norm=kernel.norm, Cl=1.0, Cq=1.5, eps2=0.01,
                        linear_in_expansion=False, quadratic_in_expansion=False,
                        balsara=False, limiter=False, eta_crit=0.5, eta_fold=0.1,
                        eps_tensile=0.0, n_tensile=4.0, WnPerh=0.4, xsph=True,
                        compatible=False)
    with pytest.raises(ValueError, match="missing"):
        xs.bind(pi, pj, lid, x, v, H.reshape(n, D * D), m, rho, P, cs, om, out["DvDt"],
                out["DepsDt"], out["DvDx"], out["wsum"], out["nneigh"], out["max_q"])
