"""Snapshots kept from step to step: refilled in place, the same steps bit for bit as
snapshots taken new every step, for every explicit method on an SPH problem with ghosts."""

import numpy as np
import pytest

import spheral as sph
from spheral.integrators.base import Integrator

from _sph_line import sph_line


def _problem():
    return sph_line(3)


def _run(cls, steps, fresh):
    db, hydro = _problem()
    integ = cls(db, [hydro], dt_max=2e-3)
    if fresh:   # the reference: a new owned copy for every snapshot
        integ._reused_snapshot = lambda slot, reg: reg.copy().copy_state()
    storage = []
    for _ in range(steps):
        integ.step(1.0)
        storage.append({(slot, k): id(v) for slot, snap in integ._snapshots.items()
                        for k, v in snap._storage.items() if isinstance(v, sph.Field)})
    nl = db.node_lists[0]
    return integ, storage, {name: f.all_values.copy() for name, f in nl.fields.items()}


@pytest.mark.integrators(where=lambda cls: "implicit" not in cls.__module__)
def test_reused_snapshots_give_the_same_steps(integrator_cls):
    integ, storage, got = _run(integrator_cls, 4, fresh=False)
    _, _, ref = _run(integrator_cls, 4, fresh=True)
    assert got.keys() == ref.keys()
    for name in ref:
        np.testing.assert_array_equal(got[name], ref[name], err_msg=name)
    # the fields of every snapshot are the same objects from the second step on
    assert storage[1] and storage[1] == storage[2] == storage[3]
    assert any(nl.n_ghost for nl in integ.db.node_lists)


def test_a_failed_step_restores_from_a_reused_snapshot():
    from spheral.integrators import SynchronousRK2

    db, hydro = _problem()
    integ = SynchronousRK2(db, [hydro], dt_max=2e-3)
    integ.step(1.0)
    integ.retry_nonfinite = False   # the spec: the first NaN fails the step
    nl = db.node_lists[0]
    before = {name: f.values.copy() for name, f in nl.fields.items()}
    clock = (integ.current_time, integ.current_cycle)
    original = type(hydro).evaluate_derivatives
    calls = []

    def poisoned(self, t, dt, db_, state, derivs):
        original(self, t, dt, db_, state, derivs)
        calls.append(1)
        if len(calls) == 2:   # the midpoint evaluation: the live state is mid-step
            derivs[f"delta velocity hydro|{nl.name}"].values[3] = np.nan

    hydro.evaluate_derivatives = poisoned.__get__(hydro)
    with pytest.raises(sph.StepFailedError, match="NaN"):
        integ.step(1.0)
    assert len(calls) == 2
    assert (integ.current_time, integ.current_cycle) == clock
    for name, v in before.items():
        np.testing.assert_array_equal(nl.fields[name].values, v, err_msg=name)
