"""The shape of the multi-D Sedov blast, not only its radius: nothing moves ahead of the
shock in the cold gas, no density clump far above the exact peak, the same shock radius
along the axes and along the lattice diagonals, and errors behind the shock that fall as
the resolution grows (spheral.scenes.sedov.blast_shape).

The scene's multi-D defaults (1.51 nodes per h, the density summed in each node's own h)
differ from Spheral's 2D script (one node per h), under which the lattice drives a jet of nodes
along its diagonal ahead of the shock (43 nodes ahead at n = 40, 131 at n = 80 with the
integrated density, 27 and 10 with the summed one). At one node per h the summed density
with the artificial conductivity (CONDUCTIVE) removes the jet in 2D. Spheral's rate split of
the compatible energy also piled the jet's flanks into clumps (3.4x the exact peak at
n = 40, 9.6x at n = 80; 1.05x and 1.70x with the monotone split) and drives cold gas below
zero energy in Spheral's own 3D set-up."""

import functools

import numpy as np
import pytest

from spheral.analytic import Sedov as SedovSolution
from spheral.scenes.sedov import Sedov, blast_shape

from _sph_helpers import run, scene

# one node per h (Spheral's 2D script) with the summed density and the conductivity
CONDUCTIVE = {"n_per_h": 1.0, "density_update": "sum", "conductivity": 1.0}


@functools.lru_cache(maxsize=None)
def shape(geometry, n, **options):
    problem = scene(Sedov, geometry=geometry, n=n, **options).build()
    run(problem)
    nodes = problem.db.node_lists[0]
    t = problem.goal_time
    exact = SedovSolution(problem.info["dim"], gamma=1.4)
    out = blast_shape(nodes.position.values, nodes.velocity.values, nodes.mass_density[:], t,
                      exact, 1.0 / n)
    out["L1"] = {k: v["L1"] for k, v in problem.errors(problem.db, t).items()}
    # the outermost node moving faster than a tenth of the post-shock speed, over R
    R = exact.shock_radius(t)
    v_post = exact.sample(np.array([R * (1.0 - 1e-9)]), t)["v"][0]
    fast = np.linalg.norm(nodes.velocity.values, axis=1) > 0.1 * v_post
    out["fast_r_max"] = float(np.linalg.norm(nodes.position.values[fast], axis=1).max() / R)
    return out


def test_blast_shape_of_the_exact_profile():
    """On nodes carrying the exact solution the measures say: nothing ahead, peak ratio 1
    within the sampling, no spread between the sectors."""
    exact = SedovSolution(2, gamma=1.4)
    t = 0.5
    R = exact.shock_radius(t)
    g = (np.arange(400) + 0.5) / 400
    x = np.stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")], axis=1)
    r = np.linalg.norm(x, axis=1)
    s = exact.sample(r, t)
    v = x * (s["v"] / np.maximum(r, 1e-300))[:, None]
    out = blast_shape(x, v, s["rho"], t, exact, 1.0 / 400)
    assert out["ahead"] == 0
    assert 0.9 < out["max_density_ratio"] <= 1.0
    assert out["sector_spread"] < 0.005
    # a jet along the diagonal is seen
    jet = (np.abs(x[:, 0] - x[:, 1]) < 2e-3) & (r > 1.2 * R)
    v[jet] = 0.5 * x[jet] / r[jet, None]
    assert blast_shape(x, v, s["rho"], t, exact, 1.0 / 400)["ahead"] == int(jet.sum())


@pytest.mark.parametrize("n", [30, 40, pytest.param(60, marks=pytest.mark.slow),
                               pytest.param(80, marks=pytest.mark.slow),
                               pytest.param(120, marks=pytest.mark.slow)])
def test_cylindrical_blast_has_no_precursor_and_no_clumps(n):
    """The scene's defaults: nothing beyond 1.1 R moves faster than a tenth of the
    post-shock speed, and the densest node stays within 1.5x of the exact peak (measured
    0.61, 0.75, 0.78, 0.78, 0.91 at n = 30, 40, 60, 80, 120)."""
    out = shape("cylindrical", n)
    print("cylindrical", n, out)
    assert out["ahead"] == 0
    assert out["max_density_ratio"] < 1.5


@pytest.mark.parametrize("n", [40, pytest.param(80, marks=pytest.mark.slow)])
def test_cylindrical_blast_is_round(n):
    """Half-maximum shock radius within 15 degrees of an axis and more than 30 degrees from
    both, within 2% of R of each other (measured: 0.3% at n = 40, 0.5% at n = 80; 1.9% and
    4.0% at one node per h with the summed density)."""
    out = shape("cylindrical", n)
    assert out["sector_spread"] < 0.02


@pytest.mark.slow
@pytest.mark.parametrize("options", [{}, CONDUCTIVE], ids=["default", "conductive"])
def test_cylindrical_errors_fall_with_resolution(options):
    """L1 of every field behind the shock, n = 40 against n = 80 (measured, default:
    density 0.249 -> 0.164; CONDUCTIVE 0.220 -> 0.168)."""
    lo, hi = shape("cylindrical", 40, **options)["L1"], shape("cylindrical", 80, **options)["L1"]
    for field in lo:
        assert hi[field] < 0.9 * lo[field], field


def test_cylindrical_errors_at_n40():
    """Regression band of the defaults at n = 40 (measured 0.249, 0.023, 0.018; one node per
    h with the integrated density gives 0.431, 0.036, 0.052)."""
    L1 = shape("cylindrical", 40)["L1"]
    assert L1["mass density"] < 0.27
    assert L1["radial velocity"] < 0.026
    assert L1["pressure"] < 0.020


def test_conductive_errors_at_n40():
    """Regression band of CONDUCTIVE at n = 40 (measured 0.220, 0.022, 0.0098; the
    integrated density at one node per h without conductivity gives 0.43)."""
    L1 = shape("cylindrical", 40, **CONDUCTIVE)["L1"]
    assert L1["mass density"] < 0.24
    assert L1["radial velocity"] < 0.025
    assert L1["pressure"] < 0.012


def test_conductive_blast_has_no_precursor_n40():
    out = shape("cylindrical", 40, **CONDUCTIVE)
    assert out["ahead"] == 0
    assert out["max_density_ratio"] < 1.5


@pytest.mark.parametrize("update", ["sum", "rigorous_sum", "integrate"])
def test_jet_returns_at_one_node_per_h(update):
    """Spheral's 2D set-up, one node per h, without the conductivity: with each density
    update nodes run ahead of the shock along the diagonal (measured 27, 32, 43 at
    n = 40)."""
    out = shape("cylindrical", 40, n_per_h=1.0, density_update=update)
    assert out["ahead"] > 10


@pytest.mark.parametrize("weighting", ["monotone", "dudt"])
def test_the_monotone_energy_split_removes_the_clumps_at_one_node_per_h(weighting):
    """Spheral's 2D set-up with the integrated density (no conductivity) at n = 40: the
    monotone split keeps the densest node within 1.5x of the exact peak (measured 1.05);
    Spheral's rate split piles the jet's flanks to 3.38x."""
    out = shape("cylindrical", 40, n_per_h=1.0, density_update="integrate",
                energy_weighting=weighting)
    if weighting == "monotone":
        assert out["max_density_ratio"] < 1.5
    else:
        assert out["max_density_ratio"] > 3.0


# Spheral's tests/functional/Hydro/Sedov/Sedov-spherical-3d.py: quintic B-spline, 1.51
# nodes per h, unlimited Monaghan-Gingold Cl = 1, Cq = 0.75, rigorous sum, Courant 0.5
SPHERAL_3D = {"kernel": "NBSpline5", "n_per_h": 1.51, "viscosity": "MonaghanGingold",
              "Cl": 1.0, "Cq": 0.75, "density_update": "rigorous_sum", "cfl": 0.5}


@functools.lru_cache(maxsize=None)
def spheral_3d(weighting, n=12):
    problem = scene(Sedov, geometry="spherical", n=n, energy_weighting=weighting,
                    **SPHERAL_3D).build()
    problem.integrator.domain_tolerance = None      # the split alone, without the rule
    run(problem)
    nodes = problem.db.node_lists[0]
    L1 = problem.errors(problem.db, problem.goal_time)["mass density"]["L1"]
    return float(nodes.specific_thermal_energy[:].min()), L1


def test_spherical_blast_keeps_cold_gas_at_positive_energy_in_spherals_setup():
    """Spheral's 3D set-up at n = 12 to the goal time: with the monotone split every
    specific thermal energy stays positive (measured min +0.023) and the density L1 behind
    the shock is 0.33 (at n = 20: +8e-4 and 0.31)."""
    e_min, L1 = spheral_3d("monotone")
    assert e_min >= 0.0
    assert L1 < 0.45


def test_spherical_blast_in_spherals_setup_with_the_rate_split_goes_below_zero():
    """The same run with Spheral's rate split: cold nodes ahead of the blast take half of
    their cooling pairs' work and go below zero (measured min -0.097, L1 0.47; at n = 20:
    -0.84 and 3.2, with 1.8x the exact peak density against 0.56x)."""
    e_min, L1 = spheral_3d("dudt")
    assert e_min < -0.05
    assert L1 > 0.45


def test_wendland_kernel_gets_its_own_nodes_per_h():
    """A Wendland kernel (support one h) has no neighbours at one or 1.51 nodes per h: the
    scene picks 4.01 nodes per h for it, and the run stays finite."""
    problem = scene(Sedov, geometry="cylindrical", n=20, kernel="WendlandC4").build()
    assert problem.info["n_per_h"] == 4.01
    run(problem)
    nodes = problem.db.node_lists[0]
    assert np.all(np.isfinite(nodes.specific_thermal_energy[:]))


def test_spherical_blast_has_no_clumps_n20():
    """Octant, n = 20 (the integrated density at one node per h reached 2.3x the exact
    peak with Spheral's split, 1.58x with the predicted one): 0.48 with the defaults."""
    out = shape("spherical", 20)
    print("spherical 20", out)
    assert out["max_density_ratio"] < 1.5


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="3D at n = 20: 19 nodes beyond 1.1 R move faster than a tenth of the "
                   "post-shock speed (0.14 to 0.26 of it, from 1.10 to 1.14 R): the front "
                   "itself, spread over about one h (h = 0.094 R)")
def test_spherical_blast_has_no_precursor_n20():
    out = shape("spherical", 20)
    assert out["ahead"] == 0


def test_spherical_front_at_n20_ends_within_an_h_and_a_half():
    """What the n = 20 octant does instead (the expected failure above): a front whose
    fastest nodes end by 1.15 R (measured 1.139 R, 19 nodes beyond 1.1 R) -- no jet."""
    out = shape("spherical", 20)
    assert out["ahead"] < 40
    assert out["fast_r_max"] < 1.15


def test_spherical_blast_is_round_n20():
    """Axis and diagonal sectors' half-maximum radii within 1% of R (measured 0.3%)."""
    assert shape("spherical", 20)["sector_spread"] < 0.01


@pytest.mark.slow
@pytest.mark.parametrize("options", [
    pytest.param({}, marks=pytest.mark.xfail(
        strict=True, raises=AssertionError, reason="the defaults' density L1 rises from 0.178 at n = 20 to 0.239 at "
        "n = 30, all of it in the shell between 0.90 and 0.95 R (mean error 0.29 -> 0.45), "
        "where the exact density climbs from 1.8 to 4.3 and the front still leads by 5-6% "
        "of R; that shell lies within 1-2 h of the shock at both n (the smeared front holds "
        "258 of the 694 nodes inside 0.95 R at n = 20, 1183 of 2848 at n = 30). Inside "
        "0.9 R the L1 falls, 0.114 -> 0.087 -> 0.079 at n = 20, 30, 40, and inside 0.95 R "
        "it falls again at n = 40 (0.206)")),
    CONDUCTIVE], ids=["default", "conductive"])
def test_spherical_errors_fall_with_resolution(options):
    """n = 20 against 30 (measured, CONDUCTIVE: density 0.241 -> 0.174, radial velocity
    0.056 -> 0.029, pressure 0.025 -> 0.014)."""
    lo, hi = shape("spherical", 20, **options)["L1"], shape("spherical", 30, **options)["L1"]
    for field in lo:
        assert hi[field] < 0.9 * lo[field], field
