"""The implicit integrators' step control: explicit start-up cycles, the explicit fallback
below multiplier 1, and the package data kept between calls (Physics.save_cache)."""

import numpy as np
import pytest

import spheral as sph
from spheral.errors import StepFailedError
from spheral.integrators import BackwardEuler

from _odes import Decay

IMPLICIT = ["BackwardEuler", "CVODEIntegrator"]


def _scene(name, vote=0.01, **kw):
    if name == "CVODEIntegrator":
        pytest.importorskip("sksundae")
    nl = sph.NodeList("line", n=3, dim=1)
    pkg = Decay(nl, lam=1.0, vote=vote)
    cls = getattr(sph.integrators, name)
    return cls(sph.DataBase([nl]), [pkg], **kw), pkg


@pytest.mark.parametrize("name", IMPLICIT)
def test_the_first_cycles_are_explicit_rk2_steps_at_the_explicit_vote(name):
    integ, pkg = _scene(name)
    for _ in range(4):
        integ.step(10.0)
        assert integ.last_dt == 0.01
    assert integ.num_explicit_steps == 4 and integ.num_implicit_steps == 0
    assert integ.stats["derivative_evaluations"] == 8            # two per RK2 step
    y = 1.0 - 0.01 + 0.01 ** 2 / 2                               # RK2 of y' = -y
    np.testing.assert_allclose(pkg.y.values, y ** 4, rtol=1e-14)
    integ.step(10.0)
    assert integ.num_implicit_steps == 1 and integ.num_explicit_steps == 4
    # the multiplier grows from the implicit steps on: x2 per step
    integ.step(10.0)
    assert integ.last_dt == pytest.approx(0.02)


def test_explicit_steps_below_multiplier_one_then_back_to_implicit():
    integ, pkg = _scene("BackwardEuler", explicit_startup_cycles=0, multiplier_hold=0)
    integ._dt_multiplier = 0.5
    integ._after_rejection(1)            # as after a failed try: 0.25, explicit next
    integ.step(10.0)
    assert (integ.num_explicit_steps, integ.num_implicit_steps) == (1, 0)
    assert integ.last_dt == pytest.approx(0.0025)
    integ.step(10.0)
    integ.step(10.0)        # 0.5, then 1: implicit again
    assert (integ.num_explicit_steps, integ.num_implicit_steps) == (2, 1)
    assert integ.dt_multiplier == 2.0


def test_no_explicit_start_up_below_dt_min():
    """An explicit vote below dt_min (a stiff package voting its explicit limit while the
    user asks for long steps) takes the implicit step at once."""
    integ, pkg = _scene("BackwardEuler", vote=1e-4, dt_min=0.05, dt_max=0.05,
                        clamp_dt_min=True)
    integ.step(10.0)
    assert (integ.num_explicit_steps, integ.num_implicit_steps) == (0, 1)
    assert integ.last_dt == 0.05


class Cached(Decay):
    """Keeps what its last evaluation saw (as a package's dt votes are kept), and votes
    from it; restores it through the save_cache hooks when ``hooks``."""

    def __init__(self, *a, hooks=True, **kw):
        super().__init__(*a, **kw)
        self.hooks = hooks
        self.seen = None

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        super().evaluate_derivatives(t, dt, db, state, derivs)
        self.seen = float(np.abs(state[self.key].values).max())

    def dt(self, db, state, derivs, t):
        return (0.01 if self.seen is None else 0.01 * self.seen, "from the last evaluation")

    def save_cache(self):
        return self.seen if self.hooks else None

    def restore_cache(self, saved):
        if self.hooks:
            self.seen = saved


@pytest.mark.parametrize("hooks", [True, False])
def test_a_failed_try_restores_the_package_data_kept_between_calls(hooks):
    """A failed try's evaluations leave the package's kept value where a bad candidate
    put it; with the hooks the retry sees the beginning's value again."""
    nl = sph.NodeList("line", n=1, dim=1)
    pkg = Cached(nl, lam=1.0, hooks=hooks)
    integ = BackwardEuler(sph.DataBase([nl]), [pkg], explicit_startup_cycles=0,
                          explicit_fallback=False)
    integ.step(10.0)
    before = pkg.seen

    original = integ._implicit_step
    calls = []

    def failing_once(max_time, state, derivs):
        calls.append(1)
        if len(calls) == 1:
            # a candidate far from the solution was evaluated, then the solve failed
            state[pkg.key].values[:] = 1e3
            integ.compute_derivatives(integ.current_time, 0.01, state, derivs)
            return False
        return original(max_time, state, derivs)

    integ._implicit_step = failing_once
    m = integ.dt_multiplier
    integ.step(10.0)
    assert integ.stats["rejected_steps"] == 1
    # the retry's dt: the vote from the beginning's value (halved multiplier), or from
    # the bad candidate's, cut only by the growth limit
    good = 0.01 * before * 0.5 * m
    assert (integ.last_dt == pytest.approx(good)) if hooks else (integ.last_dt > 1.5 * good)


def test_every_failed_solve_restores_the_state_and_the_last_names_the_residual():
    """A solve that cannot converge (one Newton iteration allowed on a stiff nonlinear
    step): ten tries, each from the restored beginning, the multiplier halving; the error
    names the solve."""
    from _odes import Decay as _D  # noqa: F401  (the ODE packages' module)
    nl = sph.NodeList("line", n=2, dim=1)

    class Quad(Decay):
        def evaluate_derivatives(self, t, dt, db, state, derivs):
            y = state[self.key].values
            derivs[self.dkey].values[:] = -50.0 * y * y

    pkg = Quad(nl, vote=0.2)
    pkg.y.values[:] = [1.0, 3.0]
    integ = BackwardEuler(sph.DataBase([nl]), [pkg], max_iterations=1, predictor="none",
                          explicit_startup_cycles=0, explicit_fallback=False)
    starts = []
    original = integ._implicit_step

    def watch(max_time, state, derivs):
        starts.append((state[pkg.key].values.copy(), integ.dt_multiplier))
        return original(max_time, state, derivs)

    integ._implicit_step = watch
    with pytest.raises(StepFailedError, match="nonlinear solve did not reach"):
        integ.step(10.0)
    assert len(starts) == 10
    for y, _ in starts:
        assert np.array_equal(y, [1.0, 3.0])
    np.testing.assert_allclose([m for _, m in starts], 0.5 ** np.arange(10))
    assert np.array_equal(pkg.y.values, [1.0, 3.0]) and integ.dt_multiplier == 1.0


def test_an_explicit_vote_below_dt_min_at_the_midpoint_is_only_a_check():
    """The explicit start-up step's midpoint vote below dt_min does not turn the try into an
    implicit step started from the midpoint: the step stays explicit, from its beginning."""
    nl = sph.NodeList("line", n=3, dim=1)
    pkg = Decay(nl, lam=1.0, vote=lambda t, s: 0.01 if t == 0.0 else 1e-4)
    integ = BackwardEuler(sph.DataBase([nl]), [pkg], dt_min=1e-3, clamp_dt_min=True)
    starts = []
    original = integ._implicit_step

    def watch(max_time, state, derivs):
        starts.append(integ.current_time)
        return original(max_time, state, derivs)

    integ._implicit_step = watch
    integ.step(10.0)
    assert all(t == 0.0 for t in starts)
    t = integ.current_time
    np.testing.assert_allclose(pkg.y.values, np.exp(-t), rtol=1e-3)


def test_the_multiplier_is_the_one_the_step_used():
    """With no implicit vote and dt_max below the grown step, the multiplier stays at what
    dt_max allows (it does not double forever), so a failed try halves the step it took."""
    integ, pkg = _scene("BackwardEuler", dt_max=0.05, explicit_startup_cycles=0)
    for _ in range(30):
        integ.step(100.0)
    assert integ.last_dt == 0.05
    assert integ.dt_multiplier <= 2 * 0.05 / 0.01
    integ._after_rejection(1)
    assert integ.dt_multiplier * 0.01 <= 0.05


def test_an_implicit_vote_below_the_explicit_one_keeps_the_steps_implicit():
    """A cap under the explicit vote takes the multiplier below 1 without any failure: the
    steps stay implicit and within the vote (no explicit fallback above it)."""
    nl = sph.NodeList("line", n=2, dim=1)

    class Votes(Decay):
        def dt_implicit(self, db, state, derivs, t):
            return (0.004, "implicit bound")

    integ = BackwardEuler(sph.DataBase([nl]), [Votes(nl, lam=1.0, vote=0.01)])
    dts = []
    for _ in range(10):
        integ.step(10.0)
        dts.append(integ.last_dt)
    assert max(dts) <= 0.004 * (1 + 1e-14)
    assert integ.num_explicit_steps == 4 and integ.num_implicit_steps == 6


def test_after_a_failed_try_the_multiplier_holds_for_a_few_steps():
    """dt_law="grow": the multiplier stays where it succeeded for multiplier_hold accepted
    implicit steps after a failed try, then doubles again; Spheral's law has no hold."""
    integ, pkg = _scene("BackwardEuler", explicit_startup_cycles=0, multiplier_hold=3)
    integ.step(10.0)
    integ._after_rejection(1)                  # 2 -> 1, as a failed try
    ms = []
    for _ in range(5):
        integ.step(10.0)
        ms.append(integ.dt_multiplier)
    assert ms == [1.0, 1.0, 1.0, 2.0, 4.0]
    spheral_law, _ = _scene("BackwardEuler", explicit_startup_cycles=0, dt_law="spheral")
    spheral_law._after_rejection(1)
    spheral_law.step(10.0)
    assert spheral_law.dt_multiplier == pytest.approx(0.95 * 1.01)
