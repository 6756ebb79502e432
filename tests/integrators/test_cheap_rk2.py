"""CheapSynchronousRK2: the predictor reuses last step's midpoint derivatives."""

import numpy as np

import spheral as sph
from spheral.integrators import CheapSynchronousRK2, SynchronousRK2
from spheral.state import IncrementState, ReplaceState

from _odes import Decay


def decay_scene(lam=1.5, dt=0.1):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Decay(nl, lam=lam, vote=dt)
    pkg.y.values[:] = [1.0, 2.0, -0.5]
    return db, pkg


def test_predictor_uses_the_previous_midpoint_derivatives():
    lam, h = 1.5, 0.1
    db, pkg = decay_scene(lam, h)
    integ = CheapSynchronousRK2(db, [pkg])
    y = pkg.y.values.copy()
    # first step: the predictor starts from derivatives at the beginning state
    f_mid = -lam * (y + 0.5 * h * (-lam * y))
    y = y + h * f_mid
    integ.step(10.0)
    np.testing.assert_allclose(pkg.y.values, y, rtol=1e-15)
    for _ in range(3):
        f_mid = -lam * (y + 0.5 * h * f_mid)  # predictor with last step's midpoint f
        y = y + h * f_mid
        integ.step(10.0)
        np.testing.assert_allclose(pkg.y.values, y, rtol=1e-14)
    assert integ.stats["derivative_evaluations"] == 2 + 3
    # and it is not SynchronousRK2
    db2, pkg2 = decay_scene(lam, h)
    rk2 = SynchronousRK2(db2, [pkg2])
    for _ in range(4):
        rk2.step(10.0)
    assert not np.allclose(pkg2.y.values, pkg.y.values, rtol=1e-9, atol=0)


def test_forget_history_evaluates_at_the_beginning_again():
    db, pkg = decay_scene()
    integ = CheapSynchronousRK2(db, [pkg])
    integ.step(10.0)
    integ.step(10.0)
    assert integ.stats["derivative_evaluations"] == 3
    integ.forget_history()
    integ.step(10.0)
    assert integ.stats["derivative_evaluations"] == 5
    integ.current_cycle = 17  # the clock no longer matches the stored history
    integ.step(10.0)
    assert integ.stats["derivative_evaluations"] == 7


def test_restart_state_continues_bit_for_bit():
    db, pkg = decay_scene()
    integ = CheapSynchronousRK2(db, [pkg])
    for _ in range(3):
        integ.step(10.0)
    saved_y = pkg.y.values.copy()
    saved_clock = (integ.current_time, integ.current_cycle, integ.last_dt)
    saved_history = integ.restart_state()
    for _ in range(3):
        integ.step(10.0)
    reference = pkg.y.values.copy()

    def restarted(with_history):
        db2, pkg2 = decay_scene()
        pkg2.y.values[:] = saved_y
        again = CheapSynchronousRK2(db2, [pkg2])
        again.current_time, again.current_cycle, again.last_dt = saved_clock
        if with_history:
            again.restore_restart_state(saved_history)
        for _ in range(3):
            again.step(10.0)
        return pkg2.y.values

    assert np.array_equal(restarted(True), reference)
    assert not np.array_equal(restarted(False), reference)
    assert CheapSynchronousRK2(db, [pkg]).restart_state() == {"has_midpoint": False}


class LoggedReplace(ReplaceState):
    def __init__(self, log):
        super().__init__()
        self.log = log

    def update(self, key, state, derivs, multiplier, t, dt):
        self.log.append(("replace", multiplier))
        super().update(key, state, derivs, multiplier, t, dt)

    def update_as_increment(self, key, state, derivs, multiplier, t, dt):
        self.log.append(("increment", multiplier))
        super().update_as_increment(key, state, derivs, multiplier, t, dt)


class Relaxing(sph.Physics):
    """z replaced by 'new z' = 0.5 z; 'delta z' = -z for predictor increments."""

    def __init__(self, nl, log):
        super().__init__()
        self.nl = nl
        self.z = sph.Field("z", nl, fill=1.0)
        self.new = sph.Field("new z", nl)
        self.dz = sph.Field("delta z", nl)
        self.policy = LoggedReplace(log)

    def register_state(self, db, state):
        state.enroll(self.z, self.policy)

    def register_derivatives(self, db, derivs):
        derivs.enroll(self.new)
        derivs.enroll(self.dz)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        z = state["z|line"].values
        derivs["new z|line"].values[:] = 0.5 * z
        derivs["delta z|line"].values[:] = -z

    def dt(self, db, state, derivs, t):
        return (0.2, "fixed")


def test_predictor_runs_time_advance_only_and_replaces_at_the_end():
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])
    log = []
    integ = CheapSynchronousRK2(db, [Relaxing(nl, log)])
    integ.step(10.0)
    integ.step(10.0)
    assert log == [("increment", 0.1), ("replace", 0.2)] * 2
    log.clear()
    nl2 = sph.NodeList("line", n=2, dim=1)
    SynchronousRK2(sph.DataBase([nl2]), [Relaxing(nl2, log)]).step(10.0)
    assert log == [("replace", 0.1), ("replace", 0.2)]


def test_wildcard_increments_are_remembered_per_key():
    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])

    class TwoSources(sph.Physics):
        def __init__(self):
            super().__init__()
            self.a = sph.Field("delta w a", nl)
            self.b = sph.Field("delta w b", nl)
            self.w = sph.Field("w", nl, fill=1.0)

        def register_state(self, db, state):
            state.enroll(self.w, IncrementState(wildcard_derivs=True))

        def register_derivatives(self, db, derivs):
            derivs.enroll(self.a)
            derivs.enroll(self.b)

        def evaluate_derivatives(self, t, dt, db, state, derivs):
            w = state["w|line"].values
            derivs["delta w a|line"].values[:] = -w
            derivs["delta w b|line"].values[:] = 0.5 * w

        def dt(self, db, state, derivs, t):
            return (0.1, "fixed")

    pkg = TwoSources()
    integ = CheapSynchronousRK2(db, [pkg])
    w, h, lam = pkg.w.values.copy(), 0.1, 0.5
    f_mid = -lam * (w + 0.5 * h * (-lam * w))
    w = w + h * f_mid
    for _ in range(3):
        integ.step(10.0)
        f_mid = -lam * (w + 0.5 * h * f_mid)
        w = w + h * f_mid
    integ.step(10.0)
    np.testing.assert_allclose(pkg.w.values, w, rtol=1e-14)


def test_stored_scalars_and_zero_d_arrays_are_recalled():
    """load_internal takes a restored 0-d entry back (restart files store it as a float)."""
    from spheral._kernels._registry import load_internal, save_internal
    from spheral.field import Field

    derivs = sph.StateDerivatives()
    derivs.enroll("scale", np.array(2.5))
    saved = save_internal(derivs, {}, Field)
    restored = {"scale": float(saved["scale"])}
    derivs["scale"][...] = 0.0
    assert load_internal(derivs, restored, Field) == []
    assert float(derivs["scale"]) == 2.5


def test_stored_fields_are_their_internal_rows_refilled_in_place():
    """save_internal keeps each Field's internal rows (ghost rows left out) in the arrays of
    the previous save, refilled in place; load_internal writes them back into the internal
    rows only, and writes nothing when a Field's rows no longer fit what was saved."""
    from spheral._kernels._registry import load_internal, save_internal
    from spheral.field import Field

    nl = sph.FluidNodeList("gas", n=5, dim=2)
    nl.set_ghost_count(2)
    rate, grad = Field("rate", nl), Field("grad", nl, (2, 2))
    rate.all_values[:] = np.arange(7.0)
    grad.all_values[:] = np.arange(28.0).reshape(7, 2, 2)
    derivs = sph.StateDerivatives()
    derivs.enroll(rate)
    derivs.enroll(grad)
    first = save_internal(derivs, {}, Field)
    key_r, key_g = derivs.key(rate), derivs.key(grad)
    assert np.array_equal(first[key_r], np.arange(5.0))
    assert first[key_g].shape == (5, 2, 2)
    rate.all_values[:] = -1.0
    grad.all_values[:] = -2.0
    rate.all_values[5:] = 4.0                          # ghost rows: not saved
    grad.all_values[5:] = 4.0
    second = save_internal(derivs, first, Field)
    assert second[key_r] is first[key_r] and second[key_g] is first[key_g]   # refilled
    assert np.all(second[key_r] == -1.0) and np.all(second[key_g] == -2.0)
    kept = {k: v.copy() for k, v in second.items()}
    rate.all_values[:] = 9.0
    grad.all_values[:] = 9.0
    assert load_internal(derivs, kept, Field) == []
    assert np.all(rate.values == -1.0) and np.all(rate.all_values[5:] == 9.0)
    assert np.all(grad.values == -2.0) and np.all(grad.all_values[5:] == 9.0)
    # one entry that does not fit what is saved: nothing is written, the others neither
    rate.all_values[:] = 3.0
    grad.all_values[:] = 3.0
    wrong = dict(kept, **{key_g: np.zeros((5, 4))})
    assert load_internal(derivs, wrong, Field) is None
    assert np.all(rate.all_values == 3.0) and np.all(grad.all_values == 3.0)
    nl.resize(6)                                       # the saved rows no longer fit
    before = rate.all_values.copy()
    assert load_internal(derivs, kept, Field) is None
    assert np.array_equal(rate.all_values, before)
