"""CVODEIntegrator: error-controlled BDF over the serialized state (scikit-sundae's CVODE)."""


import numpy as np
import pytest

import spheral as sph
from spheral.errors import IntegratorError, StepFailedError, ValidationError
from spheral.integrators import CVODEIntegrator, ForwardEuler

from _odes import Decay, Oscillator, advance

pytest.importorskip("sksundae")


def decay_scene(lam=50.0, vote=0.1, **kw):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Decay(nl, lam=lam, vote=vote)
    pkg.y.values[:] = [1.0, -2.0, 0.5]
    kw = {"explicit_startup_cycles": 0, "explicit_fallback": False, "dt_max": vote, **kw}
    return CVODEIntegrator(db, [pkg], **kw), pkg


def test_stiff_decay_follows_the_exact_solution_where_forward_euler_blows_up():
    lam, dt = 50.0, 0.1                                 # lambda dt = 5
    integ, pkg = decay_scene(lam, dt, rtol=1e-8)
    y0 = pkg.y.values.copy()
    for _ in range(10):
        integ.step(10.0)
        exact = y0 * np.exp(-lam * integ.current_time)
        np.testing.assert_allclose(pkg.y.values, exact, rtol=1e-4, atol=0)
    assert integ.stats["rejected_steps"] == 0
    assert integ.rhs_evaluations > 0

    nl = sph.NodeList("line", n=3, dim=1)
    fe_pkg = Decay(nl, lam=lam, vote=dt)
    fe_pkg.y.values[:] = y0
    fe = ForwardEuler(sph.DataBase([nl]), [fe_pkg])
    for _ in range(10):
        fe.step(10.0)
    assert np.max(np.abs(fe_pkg.y.values)) > 1e5     # |1 - lambda dt| = 4 per step


def oscillator_error(rtol, n_steps=40, t_end=2.0, omega=1.5):
    nl = sph.NodeList("springs", n=2, dim=2)
    x0 = np.array([[1.0, -0.5], [0.25, 2.0]])
    v0 = np.array([[0.0, 1.0], [-1.0, 0.5]])
    nl.position.values[:] = x0
    nl.velocity.values[:] = v0
    integ = CVODEIntegrator(sph.DataBase([nl]), [Oscillator(nl, omega=omega)], rtol=rtol,
                            dt_max=t_end / n_steps, explicit_startup_cycles=0)
    advance(integ, t_end)
    c, s = np.cos(omega * t_end), np.sin(omega * t_end)
    return max(np.max(np.abs(nl.position.values - (x0 * c + v0 / omega * s))),
               np.max(np.abs(nl.velocity.values - (-x0 * omega * s + v0 * c))))


def test_the_error_is_set_by_the_tolerance():
    """The accuracy follows rtol (the class is ``adaptive``), not dt."""
    errors = [oscillator_error(r) for r in (1e-4, 1e-6, 1e-8)]
    assert errors[0] < 0.05
    for coarse, fine in zip(errors, errors[1:]):
        assert fine < coarse / 30.0, errors
    assert CVODEIntegrator.adaptive and CVODEIntegrator.implicit


def test_adams_and_dense_variants_agree_with_bdf_gmres():
    results = []
    for kw in ({}, {"method": "Adams"}, {"linsolver": "dense"}):
        integ, pkg = decay_scene(lam=2.0, vote=0.25, rtol=1e-9, **kw)
        advance(integ, 1.0)
        results.append(pkg.y.values.copy())
    exact = np.array([1.0, -2.0, 0.5]) * np.exp(-2.0)
    for r in results:
        np.testing.assert_allclose(r, exact, rtol=1e-6)


def test_non_finite_derivatives_fail_the_step_and_restore_the_state():
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])

    class Blows(Decay):
        def evaluate_derivatives(self, t, dt, db, state, derivs):
            super().evaluate_derivatives(t, dt, db, state, derivs)
            if t > 0.0:
                derivs[self.dkey].values[1] = np.nan

    pkg = Blows(nl, lam=1.0, vote=0.1)
    y0 = pkg.y.values.copy()
    integ = CVODEIntegrator(db, [pkg])
    with pytest.raises(StepFailedError, match="CVODE") as info:
        integ.step(10.0)
    assert "'y|line'" in str(info.value.__cause__)
    assert np.array_equal(pkg.y.values, y0)
    assert (integ.current_time, integ.current_cycle) == (0.0, 0)


def test_options_are_validated(line):
    nl, db = line
    with pytest.raises(ValidationError, match="method"):
        CVODEIntegrator(db, method="RK45")
    with pytest.raises(ValidationError, match="linsolver"):
        CVODEIntegrator(db, linsolver="lu")
    with pytest.raises(ValidationError, match="max_order"):
        CVODEIntegrator(db, max_order=6)
    with pytest.raises(ValidationError, match="max_num_steps"):
        CVODEIntegrator(db, max_num_steps=0)
    assert CVODEIntegrator(db, method="Adams").max_order == 12


def test_missing_scikit_sundae_is_a_clear_error(monkeypatch, line):
    from imports import block_import

    nl, db = line
    block_import(monkeypatch, "sksundae")
    # refused when the integrator is made, not at its first step
    with pytest.raises(IntegratorError, match=r"spheral\[implicit\]"):
        CVODEIntegrator(db, [Decay(nl, vote=0.1)])
