"""The shape of the multi-D Noh implosion, not only its post-shock mean: the inflow ahead
of the shock undisturbed, no density far above the exact shocked value, the same shock
radius along the axes and the lattice diagonals, and errors that fall as n grows
(spheral.scenes.noh.noh_shape)."""

import functools

import numpy as np
import pytest

from spheral.scenes.noh import Noh, noh_density, noh_shape

from _sph_helpers import run, scene


@functools.lru_cache(maxsize=None)
def shape(geometry, n):
    problem = scene(Noh, geometry=geometry, n=n).build()
    run(problem)
    nodes = problem.db.node_lists[0]
    t = problem.goal_time
    out = noh_shape(nodes.position.values, nodes.velocity.values, nodes.mass_density[:], t,
                    1.0 / n)
    out["L1"] = {k: v["L1"] for k, v in problem.errors(problem.db, t).items()}
    return out


def test_noh_shape_of_the_exact_solution():
    t = 0.6
    g = (np.arange(300) + 0.5) / 300
    x = np.stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")], axis=1)
    r = np.linalg.norm(x, axis=1)
    rs = t / 3.0
    v = np.where((r < rs)[:, None], 0.0, -x / r[:, None])
    out = noh_shape(x, v, noh_density(r, t, 2), t, 1.0 / 300)
    assert out["upstream_disturbed"] == 0
    assert out["max_density_ratio"] == pytest.approx(1.0)
    assert abs(out["sector_radii"]["axis"] - 1.0) < 0.01
    assert out["sector_spread"] < 0.01
    v[r > 1.5 * rs] *= 0.5                       # a slowed inflow is seen
    assert noh_shape(x, v, noh_density(r, t, 2), t, 1.0 / 300)["upstream_disturbed"] > 0


@pytest.mark.parametrize("n", [40, pytest.param(80, marks=pytest.mark.slow)])
def test_cylindrical_implosion_shape(n):
    """Measured: nothing disturbed upstream, max density 0.946 (n = 40) and 0.971 (80) of
    16, shock radii along the axes and the diagonals within 0.3% of each other."""
    out = shape("cylindrical", n)
    print("cylindrical", n, out)
    assert out["upstream_disturbed"] == 0
    assert out["max_density_ratio"] < 1.5
    assert out["sector_spread"] < 0.02


@pytest.mark.slow
def test_cylindrical_errors_fall_with_resolution():
    """L1 of density and radial velocity, n = 40 against 80 (measured 1.76 -> 0.88, 0.114
    -> 0.055)."""
    lo, hi = shape("cylindrical", 40)["L1"], shape("cylindrical", 80)["L1"]
    for field in lo:
        assert hi[field] < 0.75 * lo[field], field


def test_spherical_implosion_shape_n20():
    """Octant, n = 20: max density 0.74 of 64 and shock radii along the axes and the
    diagonals within 1.7% of r_s of each other. The shock leads by a quarter of r_s at
    this size (1.25 r_s), so the inflow just beyond 1.2 r_s is disturbed: not checked."""
    out = shape("spherical", 20)
    print("spherical 20", out)
    assert out["max_density_ratio"] < 1.5
    assert out["sector_spread"] < 0.05


@pytest.mark.slow
def test_spherical_implosion_shape_n30():
    """n = 30 (74 s): nothing disturbed beyond 1.2 r_s, max density 0.82 of 64, and the
    errors lower than at n = 20 (density L1 15.7 -> 12.4, radial velocity 0.29 -> 0.20)."""
    out, coarse = shape("spherical", 30), shape("spherical", 20)
    assert out["upstream_disturbed"] == 0
    assert out["max_density_ratio"] < 1.5
    assert out["sector_spread"] < 0.05
    for field in out["L1"]:
        assert out["L1"][field] < 0.9 * coarse["L1"][field], field
