"""The shape of the multi-D Sedov blast, not only its radius: nothing moves ahead of the
shock in the cold gas, no density clump far above the exact peak, the same shock radius
along the axes and along the lattice diagonals, and errors behind the shock that fall as
the resolution grows (spheral.scenes.sedov.blast_shape).

With the scene's default integrated density and no conductivity the 2D blast drives a jet
of nodes along the lattice diagonal (43 nodes ahead at n = 40, 108 at n = 80); the summed
density with the artificial conductivity (FIXED) removes it. The tests of FIXED fail
without either option. Spheral's rate split of the compatible energy also piled the jet's
flanks into clumps (3.4x the exact peak at n = 40, 9.6x at n = 80; 1.05x and 1.70x with the
monotone split) and drives cold gas below zero energy in Spheral's own 3D set-up."""

import functools

import numpy as np
import pytest

from spheral.analytic import Sedov as SedovSolution
from spheral.scenes.sedov import Sedov, blast_shape

from _sph_helpers import run, scene

FIXED = {"density_update": "sum", "conductivity": 1.0}


@functools.lru_cache(maxsize=None)
def shape(geometry, n, density_update=FIXED["density_update"],
          conductivity=FIXED["conductivity"], **options):
    problem = scene(Sedov, geometry=geometry, n=n, density_update=density_update,
                    conductivity=conductivity, **options).build()
    run(problem)
    nodes = problem.db.node_lists[0]
    t = problem.goal_time
    exact = SedovSolution(problem.info["dim"], gamma=1.4)
    out = blast_shape(nodes.position.values, nodes.velocity.values, nodes.mass_density[:], t,
                      exact, 1.0 / n)
    out["L1"] = {k: v["L1"] for k, v in problem.errors(problem.db, t).items()}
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


@pytest.mark.parametrize("n", [40, pytest.param(80, marks=pytest.mark.slow)])
def test_cylindrical_blast_has_no_precursor_and_no_clumps(n):
    out = shape("cylindrical", n)
    print("cylindrical", n, out)
    assert out["ahead"] == 0
    assert out["max_density_ratio"] < 1.5


@pytest.mark.parametrize("n", [40, pytest.param(80, marks=pytest.mark.slow)])
def test_cylindrical_blast_is_round(n):
    """Half-maximum shock radius within 15 degrees of an axis and more than 30 degrees from
    both, within 5% of R of each other (measured: 3.1% at n = 40, 0.8% at n = 80)."""
    out = shape("cylindrical", n)
    assert out["sector_spread"] < 0.05


@pytest.mark.slow
def test_cylindrical_errors_fall_with_resolution():
    """L1 of every field behind the shock, n = 40 against n = 80 (measured: density 0.217
    -> 0.178, radial velocity 0.022 -> 0.019, pressure 0.010 -> 0.008)."""
    lo, hi = shape("cylindrical", 40)["L1"], shape("cylindrical", 80)["L1"]
    for field in lo:
        assert hi[field] < 0.9 * lo[field], field


def test_cylindrical_errors_at_n40():
    """Regression band at n = 40 (measured 0.217, 0.022, 0.010; the default integrated
    density without conductivity gives 0.55, 0.044, 0.073)."""
    L1 = shape("cylindrical", 40)["L1"]
    assert L1["mass density"] < 0.24
    assert L1["radial velocity"] < 0.025
    assert L1["pressure"] < 0.012


@pytest.mark.parametrize("options", [{"conductivity": 0.0},
                                     {"density_update": "rigorous_sum", "conductivity": 0.0},
                                     {"density_update": "integrate", "conductivity": 0.0}])
def test_jet_returns_without_the_conductivity(options):
    """The conductivity is what removes the precursor: without it (either summed density,
    or the integrated one, the scene's default) nodes run ahead of the shock along the
    diagonal."""
    out = shape("cylindrical", 40, **options)
    assert out["ahead"] > 10


@pytest.mark.parametrize("weighting", ["monotone", "dudt"])
def test_the_monotone_energy_split_removes_the_clumps_of_the_default_scheme(weighting):
    """The scene's default scheme (integrated density, no conductivity) at n = 40: the
    monotone split keeps the densest node within 1.5x of the exact peak (measured 1.05);
    Spheral's rate split piles the jet's flanks to 3.38x."""
    out = shape("cylindrical", 40, density_update="integrate", conductivity=0.0,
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
    """A Wendland kernel (support one h) with the default n_per_h used to fail at step 0
    with n_per_h = 1 (no neighbours); the scene now picks 4.01 for it and the run is sane."""
    problem = scene(Sedov, geometry="cylindrical", n=20, kernel="WendlandC4").build()
    assert problem.info["n_per_h"] == 4.01
    run(problem)
    nodes = problem.db.node_lists[0]
    assert np.all(np.isfinite(nodes.specific_thermal_energy[:]))


def test_spherical_blast_has_no_clumps_n20():
    """Octant, n = 20 (the default scheme reached 2.3x the exact peak): max density 0.45 of
    the peak with the summed density and the conductivity."""
    out = shape("spherical", 20)
    print("spherical 20", out)
    assert out["max_density_ratio"] < 1.5


@pytest.mark.xfail(strict=True, reason="3D at n = 20: 78 nodes beyond 1.1 R move faster than "
                   "a tenth of the post-shock speed, along the walls, and the axis sector's "
                   "shock leads the diagonal's by 5.0% of R: the summed density and the "
                   "conductivity spread the front over about one h at one node per h")
def test_spherical_blast_has_no_precursor_n20():
    out = shape("spherical", 20)
    assert out["ahead"] == 0 and out["sector_spread"] < 0.05


@pytest.mark.slow
def test_spherical_errors_fall_with_resolution():
    """n = 20 against 30 (measured: density 0.241 -> 0.174, radial velocity 0.056 -> 0.029,
    pressure 0.025 -> 0.014)."""
    lo, hi = shape("spherical", 20)["L1"], shape("spherical", 30)["L1"]
    for field in lo:
        assert hi[field] < 0.9 * lo[field], field
