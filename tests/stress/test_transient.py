"""Transients: an event in the middle of a step that the dt check exists for, and a Courant
factor above stable, whose blow-up is reported and never written out as a result."""

import json
import warnings

import numpy as np
import pytest
from _problems import Injector, total_energy, tube, walled_hydro
from lattices import lattice_gas

import spheral as sph
from spheral.cli import main
from spheral.errors import StepFailedError
from spheral.integrators import TimeStepWarning

Q, T_EVENT, T_AFTER = 1000.0, 0.0301, 0.05
HEATED = [48, 49, 50, 51]


def heated_run(integrator, allow_dt_check):
    """A gas at rest (eps = 1) whose four middle nodes are heated at rate Q from T_EVENT
    on: the event falls inside a step of about 6e-3, and the heating's vote (5e-5 at the
    event) is a hundred times below the Courant vote. Returns the relative error of the
    injected energy and the integrator's stats."""
    x = (np.arange(100) + 0.5) / 100
    nodes, kernel = tube(1.0, 2.0 / 3.0, x)
    db, hydro = walled_hydro([nodes], kernel, 0.0, 1.0, cfl=0.5, compatible_energy=True)
    integ = getattr(sph.integrators, integrator)(
        db, [hydro, Injector(HEATED, Q, T_EVENT)], dt_min=1e-9, dt_max=1.0,
        allow_dt_check=allow_dt_check)
    e0 = total_energy(db)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TimeStepWarning)
        sph.Controller(integ, progress=False, print_stats=False).advance(T_EVENT + T_AFTER)
    # compatible energy: everything gained is what was injected, Q * m * (t - T_EVENT)
    exact = len(HEATED) * nodes.mass.values[50] * Q * T_AFTER
    assert np.all(np.isfinite(nodes.specific_thermal_energy.values))
    return (total_energy(db) - e0) / exact - 1.0, integ.stats


@pytest.mark.parametrize("integrator", ["SynchronousRK2", "CheapSynchronousRK2", "Verlet",
                                        "SynchronousRK4"])
def test_the_dt_check_catches_an_event_inside_a_step(integrator):
    err, stats = heated_run(integrator, True)
    assert stats["rejected_steps"] >= 1
    assert abs(err) < 0.01
    err_off, stats_off = heated_run(integrator, False)
    assert stats_off["rejected_steps"] == 0
    # without the check the step across the event takes the midpoint's heating for the
    # whole step: 2.9% too much energy for the RK2 pair, 4.3% too little for Verlet,
    # 0.5% for RK4 (measured)
    assert abs(err_off) > 4.0 * abs(err)
    if integrator != "SynchronousRK4":
        assert abs(err_off) > 0.02


def test_predictor_corrector_check_sees_only_the_predicted_state():
    """PredictorCorrector checks dt after its predictor, before it evaluates the end of the
    step (Spheral's order): votes read from the start's rates do not see the event, so
    the check changes nothing and the step across it costs 4.3% of the injected energy."""
    err, stats = heated_run("PredictorCorrector", True)
    err_off, _ = heated_run("PredictorCorrector", False)
    assert stats["rejected_steps"] == 0
    assert err == err_off
    assert -0.06 < err < -0.03


def test_a_courant_factor_above_stable_is_reported_not_written(tmp_path, capsys,
                                                              monkeypatch):
    # without the domain rule, which retries this run's steps until they hold
    monkeypatch.setattr(sph.Integrator, "domain_tolerance", None)
    out = tmp_path / "run"
    code = main(["run", "sod", "--set", "n=100", "--set", "cfl=2", "--set",
                 "integrator=ForwardEuler", "--out", str(out),
                 "--no-plot"])
    err = capsys.readouterr().err
    assert code == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and s["reached_goal_time"] is False
    # which step, which package and node, and the votes
    assert "step" in s["error"] and "node" in s["error"] and "below dt_min" in s["error"]
    assert s["dt_votes"] and all({"package", "dt", "reason"} <= set(v) for v in s["dt_votes"])
    assert not (out / "final.h5").exists() and (out / "failed.h5").exists()
    assert "failed" in err


def test_a_blow_up_leaves_the_state_of_the_last_good_step():
    x = (np.arange(100) + 0.5) / 100
    nodes, kernel = tube(np.where(x < 0.5, 1.0, 0.125), np.where(x < 0.5, 1.0, 0.1), x)
    db, hydro = walled_hydro([nodes], kernel, 0.0, 1.0, cfl=3.0, compatible_energy=True)
    with pytest.warns(sph.SpheralWarning, match="cfl = 3"):
        integ = sph.integrators.ForwardEuler(db, [hydro], dt_min=1e-8, dt_max=1.0)
    integ.domain_tolerance = None       # the blow-up the domain rule would hold off
    ctrl = sph.Controller(integ, progress=False, print_stats=False)
    with pytest.raises(StepFailedError) as info:
        for _ in range(500):
            before = {k: np.array(f.values, copy=True) for k, f in nodes.fields.items()}
            cycle = integ.current_cycle
            ctrl.step(1)
    assert "node" in str(info.value)
    # the failed step put everything back: the fields and the clock of the last good step
    assert integ.current_cycle == cycle
    for k, f in nodes.fields.items():
        np.testing.assert_array_equal(f.values, before[k], err_msg=k)


def _free_lattice(**controls):
    """A 2D lattice of gas at rest without walls: it starts to expand at its edges. Its
    first dt vote comes before any derivative evaluation (the initial Courant vote); the
    midpoint's viscous vote is lower, and does not shrink with dt."""
    db, hydro = lattice_gas(12, 2, walls=False)
    return sph.integrators.SynchronousRK2(db, [hydro], dt_min=1e-12, dt_max=1.0, **controls)


def test_dt_check_with_and_without_the_multiplier_in_its_vote():
    # the spec's rule: the check's vote carries the multiplier, so halving cancels out and
    # the first step is taken unchecked at 1/512 of its dt after nine rejections
    spec = _free_lattice()
    with pytest.warns(TimeStepWarning, match="no dt check"):
        spec.step(1.0)
    assert spec.stats["rejected_steps"] == 9 and spec.last_dt == pytest.approx(1.0 / 512)
    # the packages' own vote against the try's dt: passes once dt has come down to it
    vote = _free_lattice(dt_check_multiplier=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TimeStepWarning)
        vote.step(1.0)
    assert vote.stats["rejected_steps"] == 5 and vote.last_dt == pytest.approx(1.0 / 32)
    assert vote.dump_state()["dt_check_multiplier"] is False
    with pytest.raises(sph.ValidationError, match="dt_check_multiplier"):
        vote.dt_check_multiplier = "no"


@pytest.mark.parametrize("integrator", ["SynchronousRK2", "CheapSynchronousRK2"])
def test_dt_check_rule_changes_nothing_where_no_step_is_rejected(integrator):
    from spheral import scenes

    finals = []
    for rule in (True, False):
        p = scenes.load("sod", n=64, integrator=integrator).build()
        p.integrator.dt_check_multiplier = rule
        sph.Controller(p.integrator, progress=False, print_stats=False).advance(p.goal_time)
        assert p.integrator.stats["rejected_steps"] == 0
        finals.append(p.db.node_lists[0].mass_density.values.copy())
    np.testing.assert_array_equal(finals[0], finals[1])
