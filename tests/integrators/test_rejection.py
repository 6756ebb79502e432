"""Rejected trial stages, retries, the unchecked last try, and atomic failure."""

import numpy as np
import pytest

import spheral as sph
from spheral.errors import NonFiniteError, StepFailedError
from spheral.integrators import MAX_TRIES, TimeStepWarning

from _odes import Decay, Oscillator

T_COLLAPSE = 0.03
DT_BIG = 0.1


def collapsing_vote(t, state):
    """A vote that collapses once a trial stage gets past T_COLLAPSE."""
    return DT_BIG if t < T_COLLAPSE else 1e-3


class Snooper(Decay):
    """Records the state and clock every try starts from."""

    def __init__(self, nl, integ_ref, **kw):
        super().__init__(nl, **kw)
        self.integ_ref = integ_ref
        self.starts = []

    def pre_step_initialize(self, db, state, derivs):
        integ = self.integ_ref[0]
        self.starts.append((integ.current_time, integ.current_cycle,
                            state[self.key].values.copy(),
                            state["position|" + self.nl.name].values.copy()))


def scene(cls, vote, **kw):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    ref = []
    decay = Snooper(nl, ref, lam=2.0, vote=vote, name="Collapser")
    decay.y.values[:] = [1.0, -0.5, 3.0]
    osc = Oscillator(nl, omega=3.0)
    nl.position.values[:, 0] = [0.5, 1.0, -1.0]
    nl.velocity.values[:, 0] = [0.0, 0.2, 0.1]
    integ = cls(db, [decay, osc], **kw)
    ref.append(integ)
    return integ, decay, nl


@pytest.mark.integrators(where=lambda cls: cls.checks_dt)
def test_collapsing_vote_rejects_and_retry_equals_a_clean_smaller_step(integrator_cls):
    integ, decay, nl = scene(integrator_cls, collapsing_vote)
    assert integ.step(1.0) is True
    rejected = integ.stats["rejected_steps"]
    assert rejected >= 1
    assert integ.stats["tries"] == rejected + 1 and integ.stats["steps"] == 1
    assert integ.last_dt == DT_BIG * 0.5 ** rejected
    assert integ.dt_multiplier == 1.0
    # every try started from exactly the beginning state and clock
    t0, c0, y0, x0 = decay.starts[0]
    assert len(decay.starts) == rejected + 1
    for t, c, y, x in decay.starts[1:]:
        assert (t, c) == (t0, c0) == (0.0, 0)
        assert np.array_equal(y, y0) and np.array_equal(x, x0)

    clean, cdecay, cnl = scene(integrator_cls, collapsing_vote, dt_max=integ.last_dt)
    clean.step(1.0)
    assert clean.stats["rejected_steps"] == 0
    assert clean.current_time == integ.current_time
    np.testing.assert_allclose(decay.y.values, cdecay.y.values, rtol=1e-15, atol=0)
    np.testing.assert_allclose(nl.position.values, cnl.position.values, rtol=1e-15, atol=0)
    np.testing.assert_allclose(nl.velocity.values, cnl.velocity.values, rtol=1e-15, atol=0)


@pytest.mark.integrators(where=lambda cls: cls.checks_dt)
def test_no_rejection_when_the_check_is_off(integrator_cls):
    integ, decay, nl = scene(integrator_cls, collapsing_vote, allow_dt_check=False)
    integ.step(1.0)
    assert integ.stats["rejected_steps"] == 0 and integ.last_dt == DT_BIG


@pytest.mark.integrators(where=lambda cls: cls.checks_dt)
def test_the_last_try_runs_unchecked_and_warns_naming_the_package(integrator_cls):
    def vote(t, state):  # collapses at every trial stage, whatever the dt
        return DT_BIG if t == 0.0 else 1e-9

    integ, decay, nl = scene(integrator_cls, vote)
    with pytest.warns(TimeStepWarning, match="'Collapser'"):
        integ.step(1.0)
    assert integ.stats["rejected_steps"] == MAX_TRIES - 1
    assert integ.last_dt == DT_BIG * 0.5 ** (MAX_TRIES - 1)
    assert integ.current_time == integ.last_dt and integ.dt_multiplier == 1.0


def snapshot(integ, nls):
    values = [f.all_values.copy() for nl in nls for f in nl.fields.values()]
    return values, (integ.current_time, integ.current_cycle, integ.last_dt, integ.dt_multiplier)


def assert_unchanged(before, integ, nls, extra=()):
    values, clock = snapshot(integ, nls)
    assert clock == before[1]
    for a, b in zip(values, before[0]):
        assert np.array_equal(a, b)


def test_a_method_that_keeps_failing_raises_and_restores(line):
    from spheral.integrators import SynchronousRK2

    class Hopeless(SynchronousRK2):
        def _step(self, max_time, state, derivs):
            super()._step(max_time, state, derivs)  # completes a step, then reports failure
            return False

    nl, db = line
    integ = Hopeless(db, [Oscillator(nl, vote=0.1)], last_dt=0.05)
    nl.position.values[:, 0] = [1.0, 2.0, 3.0]
    before = snapshot(integ, [nl])
    with pytest.raises(StepFailedError, match=f"failed {MAX_TRIES} tries"):
        integ.step(1.0)
    assert_unchanged(before, integ, [nl])
    assert integ.stats["rejected_steps"] == MAX_TRIES and integ.stats["steps"] == 0


class Raiser(Oscillator):
    """Raises in ``hook`` on its ``when``-th call."""

    def __init__(self, nl, hook, when=1, **kw):
        super().__init__(nl, **kw)
        self.hook, self.when, self.calls = hook, when, 0

    def _maybe(self, hook):
        if hook == self.hook:
            self.calls += 1
            if self.calls == self.when:
                raise RuntimeError(f"boom in {hook}")

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        self._maybe("evaluate_derivatives")
        super().evaluate_derivatives(t, dt, db, state, derivs)

    def post_state_update(self, t, dt, db, state, derivs):
        self._maybe("post_state_update")
        return False

    def finalize(self, t, dt, db, state, derivs):
        self._maybe("finalize")


@pytest.mark.parametrize("hook, when", [("evaluate_derivatives", 2), ("post_state_update", 1),
                                        ("finalize", 1)])
def test_a_raising_package_fails_the_step_atomically(integrator_cls, hook, when):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    nl.position.values[:, 0] = [1.0, 2.0, 3.0]
    nl.velocity.values[:, 0] = [0.5, 0.0, -1.0]
    pkg = Raiser(nl, hook, when=None, vote=0.1, name="Fragile")
    integ = integrator_cls(db, [pkg])
    integ.step(1.0)  # a good step first, so the clock is not trivial
    pkg.calls = 0
    per_step = integrator_cls.derivative_evaluations_per_step
    pkg.when = min(when, per_step) if per_step else when
    before = snapshot(integ, [nl])
    with pytest.raises(StepFailedError) as info:
        integ.step(1.0)
    msg = str(info.value)
    assert "'Fragile'" in msg and hook in msg and "restored" in msg
    assert isinstance(info.value.__cause__, RuntimeError)
    assert_unchanged(before, integ, [nl])
    assert integ.stats["steps"] == 1
    integ.step(1.0)  # and the integrator is still usable
    assert integ.current_cycle == 2


class Exploder(Decay):
    """Once armed, returns an infinite derivative from its ``at``-th evaluation on."""

    def __init__(self, nl, **kw):
        super().__init__(nl, **kw)
        self.n = 0
        self.at = None
        self.once = False

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        super().evaluate_derivatives(t, dt, db, state, derivs)
        self.n += 1
        if self.at is not None and (self.n == self.at if self.once else self.n >= self.at):
            derivs[self.dkey].values[0] = np.inf


def test_non_finite_values_fail_the_step_with_the_policy_error(integrator_cls):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Exploder(nl, vote=0.1)
    integ = integrator_cls(db, [pkg])
    integ.step(1.0)
    # explode at the last evaluation of the next step (after trial updates where there are)
    pkg.n, pkg.at = 0, 1 if integrator_cls.derivative_evaluations_per_step == 1 else 2
    before = snapshot(integ, [nl])
    y_before = pkg.y.values.copy()
    with pytest.raises(StepFailedError) as info:
        integ.step(1.0)
    assert isinstance(info.value.__cause__, NonFiniteError)
    assert "y|line" in str(info.value)
    assert_unchanged(before, integ, [nl])
    assert np.array_equal(pkg.y.values, y_before)


def test_a_passing_non_finite_value_is_a_failed_try(integrator_cls):
    """One infinite derivative, at the last evaluation of a step: that try fails, the next
    one (half the multiplier, from the beginning state) completes the step."""
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Exploder(nl, vote=0.1)
    integ = integrator_cls(db, [pkg])
    integ.step(1.0)
    assert integ.retry_nonfinite
    pkg.n, pkg.at, pkg.once = 0, 1 if integrator_cls.derivative_evaluations_per_step == 1 else 2, True
    rejected = integ.stats["rejected_steps"]
    integ.step(1.0)
    assert integ.current_cycle == 2
    assert integ.stats["rejected_steps"] == rejected + 1
    assert np.all(np.isfinite(pkg.y.values))


@pytest.mark.integrators(where=lambda cls: not cls.implicit)
def test_without_retry_the_first_non_finite_value_fails_the_step(integrator_cls):
    """retry_nonfinite = False is the spec's rule: the step fails at the first NaN/inf."""
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Exploder(nl, vote=0.1)
    integ = integrator_cls(db, [pkg])
    integ.retry_nonfinite = False
    integ.step(1.0)
    pkg.n, pkg.at, pkg.once = 0, 1 if integrator_cls.derivative_evaluations_per_step == 1 else 2, True
    tries = integ.stats["tries"]
    with pytest.raises(StepFailedError, match="y|line"):
        integ.step(1.0)
    assert integ.stats["tries"] == tries + 1


class GrowingGhosts:
    """A boundary that creates one more ghost (an image of node 0) at every ghost set-up."""

    def __init__(self):
        self.k = 0

    def set_ghost_nodes(self, db):
        self.k += 1
        for nl in db.node_lists:
            nl.set_ghost_count(nl.n_ghost + self.k)

    def update_ghost_nodes(self, db):
        for nl in db.node_lists:
            nl.position.ghost_values[...] = nl.position.values[0] - 10.0
            nl.H.ghost_values[...] = nl.H.values[0]

    def apply_ghost_boundary(self, field):
        if field.name not in ("position", "H"):
            field.ghost_values[...] = field.values[0]

    def finalize_ghost_boundary(self):
        pass

    def set_violation_nodes(self, db):
        pass

    def enforce_boundary(self, state):
        pass


class NeedsPairs(Snooper):
    """Requires connectivity and checks that the map numbers the current ghosts."""

    requires_connectivity = True

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        cm = db.connectivity_map
        assert int(cm.offsets[-1]) == sum(nl.num_nodes for nl in db.node_lists), \
            "connectivity map is stale: it numbers another ghost count"
        super().evaluate_derivatives(t, dt, db, state, derivs)


@pytest.mark.integrators(where=lambda cls: cls.checks_dt)
def test_retry_after_rejection_uses_this_steps_ghosts_and_connectivity(integrator_cls):
    nl = sph.NodeList("line", n=3, dim=1)
    nl.position.values[:, 0] = [0.5, 1.0, -1.0]
    db = sph.DataBase([nl])
    ref = []
    pkg = NeedsPairs(nl, ref, lam=2.0, vote=collapsing_vote, name="Collapser")
    pkg.append_boundary(GrowingGhosts())
    integ = integrator_cls(db, [pkg, Oscillator(nl, omega=3.0)])
    ref.append(integ)
    assert integ.step(1.0) and integ.step(1.0)  # the second step rebuilds ghosts, then rejects
    assert integ.stats["rejected_steps"] >= 1
    assert int(db.connectivity_map.offsets[-1]) == nl.num_nodes
