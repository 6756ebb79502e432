"""VelocityDamping inside every integrator registered with spheral."""

import numpy as np
import pytest

import spheral.plugins
from spheral import DataBase, NodeList
from spheral_damping import VelocityDamping

from test_damping_package import Mover

INTEGRATORS = spheral.plugins.names("spheral.integrators")
# methods whose accuracy is set by a tolerance rather than by dt (CVODE)
ADAPTIVE = {n for n in INTEGRATORS
            if getattr(spheral.plugins.load("spheral.integrators", n), "adaptive", False)}
FIXED_DT = [n for n in INTEGRATORS if n not in ADAPTIVE]


def run(name, accel, tau, dt, t_end, **options):
    nl = NodeList("gas", n=3, dim=2)
    nl.position.values[...] = [[1.0, 2.0], [3.0, 4.0], [5.0, 6.5]]
    nl.velocity.values[...] = [[2.0, 1.0], [1.5, 3.0], [4.0, 2.5]]
    x0, v0 = nl.position.values.copy(), nl.velocity.values.copy()
    cls = spheral.plugins.load("spheral.integrators", name)
    if getattr(cls, "implicit", False):
        # the method itself: no explicit start-up cycles (implicit integrators take four)
        options.setdefault("explicit_startup_cycles", 0)
    integ = cls(DataBase([nl]), [Mover(accel), VelocityDamping(tau)], dt_min=dt, dt_max=dt,
                **options)
    while integ.current_time < t_end * (1 - 1e-12):
        integ.step(t_end)
    return nl, x0, v0, integ


@pytest.mark.parametrize("name", INTEGRATORS)
def test_velocity_relaxes_exactly_to_the_terminal_velocity(name):
    """dv/dt = a - v/tau with constant a: v = a tau + (v0 - a tau) exp(-t/tau), every method.

    The damped update composes exactly over any staging, so even first-order methods are
    exact here, with a step 2.5 times the damping time (beyond explicit stability). An
    adaptive method integrates the policy's serialized rate instead, to its tolerance.
    """
    a, tau = np.array([0.5, -2.0]), 0.04
    adaptive = name in ADAPTIVE
    nl, x0, v0, integ = run(name, a, tau, dt=0.1, t_end=1.0,
                            **({"rtol": 1e-10} if adaptive else {}))
    t = integ.current_time
    exact = a * tau + (v0 - a * tau) * np.exp(-t / tau)
    tol = 1e-7 if adaptive else 1e-12
    np.testing.assert_allclose(nl.velocity.values, exact, rtol=tol,
                               atol=tol * np.max(np.abs(v0)) if adaptive else tol)


@pytest.mark.parametrize("name", FIXED_DT)
def test_position_converges_at_the_integrators_order(name):
    """x = x0 + v0 tau (1 - exp(-t/tau)) for a = 0; the error falls like dt^order."""
    order = spheral.plugins.load("spheral.integrators", name).order or 1
    tau, t_end = 0.5, 0.5
    errors = []
    for dt in (0.05, 0.025):
        nl, x0, v0, integ = run(name, (0.0, 0.0), tau, dt, t_end)
        exact = x0 + v0 * tau * (1 - np.exp(-integ.current_time / tau))
        errors.append(np.abs(nl.position.values - exact).max())
    assert errors[1] < errors[0] / 2 ** order * 1.25, errors
