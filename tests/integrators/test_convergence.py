"""Measured order of convergence on smooth ODE packages, for every registered method.

Successive halvings of dt; the measured order (log2 of successive error ratios) must be
within 0.15 of the class's declared order. Methods whose class sets ``adaptive`` (their
accuracy is set by a tolerance, not by dt) have tests of their own.
"""

import numpy as np
import pytest

import spheral as sph

from _odes import Decay, Oscillator, advance, measured_orders

TOLERANCE = 0.15


def pure(cls):
    """The method alone: an implicit integrator without its explicit start-up steps."""
    return ({"explicit_startup_cycles": 0, "explicit_fallback": False}
            if getattr(cls, "implicit", False) else {})


def decay_error(cls, n_steps, t_end=1.0, lam=1.0):
    nl = sph.NodeList("line", n=4, dim=1)
    db = sph.DataBase([nl])
    y0 = np.array([1.0, 2.0, 0.5, -1.0])
    pkg = Decay(nl, lam=lam)
    pkg.y.values[:] = y0
    integ = cls(db, [pkg], dt_max=t_end / n_steps, **pure(cls))
    advance(integ, t_end)
    assert integ.current_time == t_end
    return np.max(np.abs(pkg.y.values - y0 * np.exp(-lam * t_end)))


def oscillator_error(cls, n_steps, t_end=2.0, omega=1.5):
    nl = sph.NodeList("springs", n=2, dim=2)
    db = sph.DataBase([nl])
    x0 = np.array([[1.0, -0.5], [0.25, 2.0]])
    v0 = np.array([[0.0, 1.0], [-1.0, 0.5]])
    nl.position.values[:] = x0
    nl.velocity.values[:] = v0
    pkg = Oscillator(nl, omega=omega)
    integ = cls(db, [pkg], dt_max=t_end / n_steps, **pure(cls))
    advance(integ, t_end)
    c, s = np.cos(omega * t_end), np.sin(omega * t_end)
    x = x0 * c + v0 / omega * s
    v = -x0 * omega * s + v0 * c
    return max(np.max(np.abs(nl.position.values - x)), np.max(np.abs(nl.velocity.values - v)))


@pytest.mark.parametrize("problem, steps", [
    (decay_error, (20, 40, 80)),
    (oscillator_error, (40, 80, 160)),
], ids=["decay", "oscillator"])
@pytest.mark.integrators(where=lambda cls: not getattr(cls, "adaptive", False))
def test_order_of_convergence(integrator_cls, problem, steps):
    errors = [problem(integrator_cls, n) for n in steps]
    orders = measured_orders(errors)
    for p in orders:
        assert abs(p - integrator_cls.order) < TOLERANCE, (integrator_cls.name, errors, orders)


def test_crank_nicolson_variant_of_backward_euler_is_second_order():
    from spheral.integrators import BackwardEuler

    class CN(BackwardEuler):
        name = "CN-test"

        def __init__(self, db, packages=(), **kw):
            super().__init__(db, packages, beta=0.5, **kw)

    errors = [decay_error(CN, n) for n in (20, 40, 80)]
    for p in measured_orders(errors):
        assert abs(p - 2.0) < TOLERANCE, errors
