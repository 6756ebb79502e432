"""Sod shock tube against the exact Riemann solution (spheral.analytic.ExactRiemann)."""

import numpy as np
import pytest

from spheral.scenes.sod import Sod

from _sph_helpers import explicit_integrators, run, scene

# the accuracy thresholds are for second-order time integration; ForwardEuler (first order)
# reaches L1 = 0.032 here and is exercised by the conservation test instead
SECOND_ORDER = explicit_integrators(min_order=2)


def _plateau(problem):
    """Mean pressure and velocity over the middle of the star region at t = 0.2."""
    prof = problem.profiles(problem.db, problem.goal_time)
    x = prof["x"]
    sel = (x > 0.55) & (x < 0.65)   # between the tail of the fan (~0.49) and the contact (~0.69)
    return float(np.mean(prof["pressure"][0][sel])), float(np.mean(prof["velocity"][0][sel]))


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_sod_400(integrator):
    problem = run(scene(Sod, n=400, integrator=integrator).build())
    err = problem.errors(problem.db, problem.goal_time)
    assert err["mass density"]["L1"] < 0.01
    p, u = _plateau(problem)
    assert abs(p / 0.30313 - 1.0) < 0.03
    assert abs(u / 0.92745 - 1.0) < 0.03


@pytest.mark.parametrize("integrator", explicit_integrators())
def test_sod_conserves_energy_and_momentum(integrator):
    problem = scene(Sod, n=100, integrator=integrator).build()
    nodes = problem.db.node_lists[0]

    def totals():
        m, v, e = nodes.mass[:], nodes.velocity[:, 0], nodes.specific_thermal_energy[:]
        return np.sum(m * (0.5 * v * v + e)), np.sum(m * v)

    E0, p0 = totals()
    run(problem)
    E1, p1 = totals()
    assert abs(E1 / E0 - 1.0) < 1e-12
    # the walls do no work but push with the wall pressures: dp/dt = P(0) - P(1) = 0.9
    assert abs((p1 - p0) / (0.9 * 0.2) - 1.0) < 0.02


def test_sod_convergence():
    """L1(rho) at n = 400, 800, 1600 falls at a rate of at least 0.7 per doubling (measured:
    3.19e-3, 1.64e-3, 9.2e-4, rates 0.96 and 0.83; with the former WendlandC4 / Courant 0.25
    defaults 4.59e-3, 2.58e-3, 1.44e-3; first order is the best a shock tube allows)."""
    errs = []
    for n in (400, 800, 1600):
        problem = run(scene(Sod, n=n).build())
        errs.append(problem.errors(problem.db, problem.goal_time)["mass density"]["L1"])
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    print("Sod L1(rho) for n = 400, 800, 1600:", errs, "rates", rates)
    assert errs[0] < 0.01
    assert np.all(rates >= 0.7), rates


@pytest.mark.parametrize("kernel, limit", [(None, 0.0028), ("WendlandC4", 0.0032)])
def test_sod_on_pysph_setup(kernel, limit):
    """PySPH's Sod set-up: [-0.5, 0.5] (here [0, 1]), 640 + 80 equal-mass nodes, t = 0.15,
    L1 the mean over nodes of |rho - exact|. PySPH's default scheme reaches 0.0028; the
    scene's defaults give 0.0020 (measured 0.00204), the former WendlandC4 / Courant 0.25
    defaults 0.0030 (0.00295)."""
    from spheral.analytic.riemann import ExactRiemann

    opts = {} if kernel is None else {"kernel": kernel, "cfl": 0.25}
    problem = run(scene(Sod, n=640, goal_time=0.15, **opts).build())
    nodes = problem.db.node_lists[0]
    assert nodes.n_internal == 720
    exact = ExactRiemann(1.0, 0.0, 1.0, 0.125, 0.0, 0.1, 1.4, 0.5).sample(
        nodes.position.values[:, 0], 0.15)["rho"]
    assert np.mean(np.abs(nodes.mass_density.values - exact)) < limit
