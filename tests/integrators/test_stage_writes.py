"""Stage snapshots that copy only the fields the packages' hooks declare they write
(``Physics.hook_writes``): the same steps bit for bit as full copies, for every explicit
method on an SPH problem with ghosts, and shared storage for the undeclared fields."""

import numpy as np
import pytest

import spheral as sph
from spheral.field_names import HydroFieldNames as HFN

from _sph_line import sph_line


def _problem():
    return sph_line(5)


_SPH_WRITES = (HFN.mass_density, HFN.pressure, HFN.sound_speed, HFN.omega_gradh)


def _run(cls, steps, declared):
    db, hydro = _problem()
    assert hydro.hook_writes == _SPH_WRITES     # SPH declares its own
    if not declared:
        hydro.hook_writes = None
    integ = cls(db, [hydro], dt_max=2e-3)
    stages = []
    restore = integ.restore_state

    def keep(state, snapshot, **kw):
        stages.append((snapshot, integ._state0))
        return restore(state, snapshot, **kw)

    integ.restore_state = keep
    for _ in range(steps):
        integ.step(1.0)
    nl = db.node_lists[0]
    return integ, stages, {name: f.all_values.copy() for name, f in nl.fields.items()}


@pytest.mark.integrators(where=lambda cls: "implicit" not in cls.__module__)
def test_declared_hook_writes_give_the_same_steps(integrator_cls):
    integ, stages, got = _run(integrator_cls, 4, declared=True)
    _, _, ref = _run(integrator_cls, 4, declared=False)
    assert got.keys() == ref.keys()
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    assert any(nl.n_ghost for nl in integ.db.node_lists)


def test_the_stage_snapshot_shares_only_undeclared_fields():
    from spheral.integrators import SynchronousRK2

    integ, stages, _ = _run(SynchronousRK2, 3, declared=True)
    assert len(stages) == 3
    snap, state0 = stages[-1]
    assert snap is not state0
    shared = {k for k, v in snap._storage.items()
              if isinstance(v, sph.Field) and state0._storage.get(k) is v}
    copied = {k for k, v in snap._storage.items()
              if isinstance(v, sph.Field) and state0._storage.get(k) is not v}
    names = lambda keys: {snap.split_key(k)[0] for k in keys}
    assert names(copied) == set(_SPH_WRITES) & names(snap._storage)
    assert {HFN.position, HFN.velocity, HFN.H, HFN.specific_thermal_energy} <= names(shared)


def test_an_undeclared_package_keeps_the_full_copy():
    from spheral.integrators import SynchronousRK2

    integ, stages, _ = _run(SynchronousRK2, 2, declared=False)
    snap, state0 = stages[-1]
    assert not any(isinstance(v, sph.Field) and state0._storage.get(k) is v
                   for k, v in snap._storage.items())


def test_a_failed_step_restores_with_declared_writes():
    from spheral.integrators import SynchronousRK2

    db, hydro = _problem()
    integ = SynchronousRK2(db, [hydro], dt_max=2e-3)
    integ.step(1.0)
    integ.retry_nonfinite = False   # the spec: the first NaN fails the step
    nl = db.node_lists[0]
    before = {name: f.all_values.copy() for name, f in nl.fields.items()}
    original = type(hydro).evaluate_derivatives
    calls = []

    def poisoned(self, t, dt, db_, state, derivs):
        original(self, t, dt, db_, state, derivs)
        calls.append(1)
        if len(calls) == 2:
            derivs[f"delta velocity hydro|{nl.name}"].values[3] = np.nan

    hydro.evaluate_derivatives = poisoned.__get__(hydro)
    with pytest.raises(sph.StepFailedError, match="NaN"):
        integ.step(1.0)
    for name, v in before.items():
        np.testing.assert_array_equal(nl.fields[name].all_values, v, err_msg=name)


@pytest.mark.parametrize("bad", ["mass density", (1, 2), ("mass_density",)])
def test_hook_writes_must_be_field_names(bad):
    from spheral.integrators import SynchronousRK2

    db, hydro = _problem()
    hydro.hook_writes = bad
    # the contract check when the package is appended ...
    with pytest.raises(sph.ContractError, match="hook_writes"):
        SynchronousRK2(db, [hydro], dt_max=2e-3)
    # ... and the step itself, without that check
    integ = SynchronousRK2(db, [hydro], dt_max=2e-3, check_contracts=False)
    with pytest.raises(sph.StepFailedError, match="hook_writes") as info:
        integ.step(1.0)
    assert isinstance(info.value.__cause__, sph.ValidationError)
    assert "SPH" in str(info.value.__cause__)


# -- restores before a full update skip what the update overwrites -----------------------------

def _run_restores(cls, steps, skip):
    db, hydro = _problem()
    integ = cls(db, [hydro], dt_max=2e-3)
    skipped = []
    restore = integ.restore_state

    def spy(state, snapshot, before_update=False):
        if before_update and skip:
            skipped.append(state.overwritten_keys())
        return restore(state, snapshot, before_update=before_update and skip)

    integ.restore_state = spy
    for _ in range(steps):
        integ.step(1.0)
    nl = db.node_lists[0]
    return skipped, {name: f.all_values.copy() for name, f in nl.fields.items()}


@pytest.mark.integrators(where=lambda cls: "implicit" not in cls.__module__)
def test_restores_that_skip_overwritten_fields_give_the_same_steps(integrator_cls):
    skipped, got = _run_restores(integrator_cls, 4, skip=True)
    _, ref = _run_restores(integrator_cls, 4, skip=False)
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    if skipped:
        # the ideal-H replacement of the smoothing scale overwrites H, the EOS policies
        # pressure and sound speed
        assert all({f"{HFN.H}|gas", f"{HFN.pressure}|gas"} <= keys for keys in skipped)


def test_overwritten_keys_follow_the_policies():
    from spheral.state.policies import (IncrementState, MaxReplaceState, PureReplaceState,
                                        ReplaceBoundedState, ReplaceState)

    assert PureReplaceState.overwrites and ReplaceState.overwrites
    assert ReplaceBoundedState.overwrites
    assert not MaxReplaceState.overwrites and not IncrementState.overwrites
    db, hydro = _problem()
    state = sph.State(db, [hydro] + hydro.post_subpackages())
    keys = state.overwritten_keys()
    assert {f"{HFN.H}|gas", f"{HFN.pressure}|gas", f"{HFN.sound_speed}|gas"} <= keys
    assert f"{HFN.position}|gas" not in keys and f"{HFN.velocity}|gas" not in keys


def test_a_policy_that_claims_to_overwrite_but_reads_changes_the_result():
    # the flag is a promise: a policy that reads its old value must leave it False (this
    # is what makes the default False)
    from spheral.integrators import SynchronousRK2
    from spheral.state.policies import UpdatePolicyBase

    class Accumulate(UpdatePolicyBase):
        def update(self, key, state, derivs, multiplier, t, dt):
            state[key].values[:] += 1.0

    class Counter(sph.Physics):
        def __init__(self, nl, overwrites):
            super().__init__()
            self.nl, self.flag = nl, overwrites

        def register_state(self, db, state):
            p = Accumulate()
            p.overwrites = self.flag
            state.enroll(self.nl.mass, p)

        def register_derivatives(self, db, derivs):
            pass

        def evaluate_derivatives(self, t, dt, db, state, derivs):
            pass

        def dt(self, db, state, derivs, t):
            return 0.1, "fixed"

        def label(self):
            return "Counter"

    out = []
    for flag in (False, True):
        nl = sph.NodeList("line", n=3, dim=1)
        db = sph.DataBase([nl])
        integ = SynchronousRK2(db, [Counter(nl, flag)])
        integ.step(10.0)
        out.append(nl.mass.values.copy())
    np.testing.assert_array_equal(out[0], 1.0)   # restored, then one full update
    np.testing.assert_array_equal(out[1], 2.0)   # the half update's +1 was kept


@pytest.mark.parametrize("density_update, gradh, expected", [
    ("rigorous_sum", True, _SPH_WRITES),
    ("rigorous_sum", False, (HFN.mass_density, HFN.pressure, HFN.sound_speed)),
    ("integrate", True, (HFN.omega_gradh,)),
    ("sum", False, ()),
])
def test_sph_declares_what_its_initialize_writes(density_update, gradh, expected):
    from spheral.physics.hydro import SPH

    db, _ = _problem()
    hydro = SPH(db, sph.kernels.CubicSpline(1), density_update=density_update, gradh=gradh)
    assert hydro.hook_writes == expected
    assert hydro.requires_reinitialize_ghosts == bool(expected)
