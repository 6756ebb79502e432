"""BackwardEuler: stable on stiff decay, Newton-Krylov solve, implicit dt and multiplier."""

import numpy as np
import pytest

import spheral as sph
from spheral.errors import StepFailedError, ValidationError
from spheral.integrators import BackwardEuler, ForwardEuler, ImplicitIntegrator
from spheral.state import IncrementState

from _odes import Decay, Oscillator


# the method itself, at the package's dt: no explicit start-up, no growth past the vote
PURE = {"explicit_startup_cycles": 0, "explicit_fallback": False}


def stiff_scene(cls, lam=1000.0, dt=0.1, **kw):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Decay(nl, lam=lam, vote=dt)
    pkg.y.values[:] = [1.0, -2.0, 0.5]
    if getattr(cls, "implicit", False):
        kw = {**PURE, "dt_max": dt, **kw}
    return cls(db, [pkg], **kw), pkg


def test_a_poor_explicit_guess_is_not_used_as_newton_start():
    # Crank-Nicolson's estimate of this stiff quadratic step is far off (y ~ -404); started
    # there, Newton converges to the other root of y - 1 + 10 y^2 = 0, y = -0.370
    nl = sph.NodeList("line", n=1, dim=1)
    pkg = Quadratic(nl, k=50.0, vote=0.2)
    integ = BackwardEuler(sph.DataBase([nl]), [pkg], **PURE)
    integ.step(10.0)
    assert integ.stats["rejected_steps"] == 0
    assert pkg.y.values[0] == pytest.approx((-1.0 + np.sqrt(41.0)) / 20.0, rel=1e-9)


def test_stiff_decay_is_stable_where_forward_euler_blows_up():
    lam, dt, n = 1000.0, 0.1, 10  # lambda dt = 100
    integ, pkg = stiff_scene(BackwardEuler, lam, dt)
    y0 = pkg.y.values.copy()
    history = []
    for _ in range(n):
        integ.step(10.0)
        history.append(pkg.y.values.copy())
    expected = y0 * (1.0 / (1.0 + lam * dt)) ** np.arange(1, n + 1)[:, None]
    np.testing.assert_allclose(np.array(history), expected, rtol=1e-8, atol=0)
    assert integ.stats["rejected_steps"] == 0
    assert np.all(np.abs(np.diff(np.abs(history), axis=0)) >= 0)

    fe, fpkg = stiff_scene(ForwardEuler, lam, dt)
    for _ in range(n):
        fe.step(10.0)
    np.testing.assert_allclose(fpkg.y.values, y0 * (1.0 - lam * dt) ** n, rtol=1e-12)
    assert np.max(np.abs(fpkg.y.values)) > 1e15


def test_a_step_costs_several_residual_evaluations():
    integ, pkg = stiff_scene(BackwardEuler)
    integ.step(10.0)
    # beginning, Crank-Nicolson predictor, and at least one Newton iteration
    assert integ.stats["derivative_evaluations"] >= 3
    assert integ.stats["phase_seconds"]["solver"] >= 0.0


@pytest.mark.parametrize("predictor", ["crank-nicolson", "forward-euler", "none"])
def test_every_predictor_reaches_the_same_solution(predictor):
    integ, pkg = stiff_scene(BackwardEuler, predictor=predictor)
    y0 = pkg.y.values.copy()
    integ.step(10.0)
    np.testing.assert_allclose(pkg.y.values, y0 / 101.0, rtol=1e-9)


class Quadratic(sph.Physics):
    """y' = -k y^2 (exact y0 / (1 + k y0 t)); backward Euler is a quadratic per node."""

    def __init__(self, nl, k, vote):
        super().__init__()
        self.nl, self.k, self.vote = nl, k, vote
        self.y = sph.Field("y", nl, fill=1.0)
        self.dy = sph.Field("delta y", nl)

    def register_state(self, db, state):
        state.enroll(self.y, IncrementState())

    def register_derivatives(self, db, derivs):
        derivs.enroll(self.dy)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        y = state["y|line"].values
        derivs["delta y|line"].values[:] = -self.k * y * y

    def dt(self, db, state, derivs, t):
        return (self.vote, "fixed")


def test_nonlinear_step_solves_the_backward_euler_equation():
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])
    pkg = Quadratic(nl, k=50.0, vote=0.2)
    pkg.y.values[:] = [1.0, 3.0]
    y0 = pkg.y.values.copy()
    # a strongly nonlinear step from a poor start: more Newton iterations than the default
    integ = BackwardEuler(db, [pkg], max_iterations=50, **PURE)
    integ.step(10.0)
    a = 50.0 * 0.2  # y = y0 - a y^2  ->  y = (-1 + sqrt(1 + 4 a y0)) / (2 a)
    np.testing.assert_allclose(pkg.y.values, (-1.0 + np.sqrt(1.0 + 4.0 * a * y0)) / (2.0 * a),
                               rtol=1e-9)


def test_failed_solves_are_retried_then_reported():
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])
    pkg = Quadratic(nl, k=50.0, vote=0.2)
    integ = BackwardEuler(db, [pkg], max_iterations=1, predictor="none", **PURE)
    y0 = pkg.y.values.copy()
    with pytest.raises(StepFailedError, match="nonlinear solve"):
        integ.step(10.0)
    assert integ.stats["rejected_steps"] == 10
    assert np.array_equal(pkg.y.values, y0)
    assert (integ.current_time, integ.current_cycle, integ.dt_multiplier) == (0.0, 0, 1.0)


def test_implicit_vote_bounds_the_growing_multiplier():
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])

    class Votes(Decay):
        def dt_implicit(self, db, state, derivs, t):
            return (0.0105, "implicit bound")

    pkg = Votes(nl, lam=1.0, vote=0.01)
    integ = BackwardEuler(db, [pkg], dt_law="spheral", **PURE)
    dts = []
    for _ in range(8):
        integ.step(10.0)
        dts.append(integ.last_dt)
    expected = [min(0.01 * 1.01 ** k, 0.0105) for k in range(8)]
    np.testing.assert_allclose(dts, expected, rtol=1e-14)
    assert integ.dt_reason == "implicit vote: implicit bound"
    # the cap is kept (Spheral's selectDt multiplies by min(1, dtImp/dt)): the multiplier
    # is the capped 1.05 grown once
    assert integ.dt_multiplier == pytest.approx(1.05 * 1.01)


def test_the_default_law_reaches_the_implicit_vote_in_a_few_steps():
    """dt_law="grow": x2 per accepted step up to the implicit vote (a true cap), x1/2 per
    failed try; Spheral's law would need 231 steps to grow by 10."""
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])

    class Votes(Decay):
        def dt_implicit(self, db, state, derivs, t):
            return (0.1, "implicit bound")

    integ = BackwardEuler(db, [Votes(nl, lam=1.0, vote=0.01)], **PURE)
    dts = []
    for _ in range(6):
        integ.step(10.0)
        dts.append(integ.last_dt)
    np.testing.assert_allclose(dts, [0.01, 0.02, 0.04, 0.08, 0.1, 0.1], rtol=1e-14)
    assert integ.dt_reason == "implicit vote: implicit bound"
    integ._after_rejection(1)
    assert integ.dt_multiplier == pytest.approx(0.5 * 20.0)


def test_theta_and_options_are_validated(line):
    nl, db = line
    with pytest.raises(ValidationError, match="beta"):
        BackwardEuler(db, beta=0.0)
    with pytest.raises(ValidationError, match="max_iterations"):
        BackwardEuler(db, max_iterations=0)
    with pytest.raises(ValidationError, match="predictor"):
        BackwardEuler(db, predictor="parabolic")
    with pytest.raises(ValidationError, match="rtol"):
        BackwardEuler(db, rtol=-1.0)


def test_serialization_round_trip(line):
    nl, db = line
    nl.position.values[:, 0] = [1.0, 2.0, 3.0]
    nl.velocity.values[:, 0] = [-1.0, 0.0, 4.0]
    osc = Oscillator(nl)
    integ = BackwardEuler(db, [osc], **PURE)
    state = sph.State(db, [osc])
    derivs = sph.StateDerivatives(db, [osc])
    osc.evaluate_derivatives(0.0, 0.1, db, state, derivs)
    x = integ.serialize_independent(state)
    assert x.tolist() == [1.0, 2.0, 3.0, -1.0, 0.0, 4.0]  # position then velocity
    f = integ.serialize_derivatives(state, derivs)
    assert f.tolist() == [-1.0, 0.0, 4.0, -1.0, -2.0, -3.0]
    integ.deserialize_independent(state, x[::-1].copy())
    assert nl.position.values[:, 0].tolist() == [4.0, 0.0, -1.0]
    assert isinstance(integ, ImplicitIntegrator)


def test_residuals_need_package_support(line):
    nl, db = line
    integ = BackwardEuler(db, [Decay(nl)], **PURE)
    state = sph.State(db, integ.packages)
    with pytest.raises(sph.PhysicsError, match="Decay"):
        integ.compute_residuals(state, state)
