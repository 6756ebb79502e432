"""Blow-ups are explained: a dt that no longer advances the time is a failure that names the
package, limiter, node and dt of every vote, with the state restored; an explicit method
with a Courant factor above 1 is warned about when the package is appended."""

import re
import warnings

import pytest

import spheral as sph
from spheral import scenes
from spheral.integrators import SpheralWarning

from packages import NoOpPackage


def test_sod_blowup_names_the_vote_that_stalled_the_clock():
    """spheral run sod --set cfl=2 --set integrator=ForwardEuler used to end with 'step
    returned success but the time did not advance'; the SPH acceleration vote (node 335,
    dt = 1.3e-20) that stalled it was known but not said."""
    with pytest.warns(SpheralWarning, match="cfl = 2.0 > 1"):
        # the set-up of the report: the scene's defaults then (WendlandC4, which fails
        # faster than today's NBSpline5 at this Courant factor: cycle 9 against 67)
        problem = scenes.load("sod", cfl=2.0, integrator="ForwardEuler",
                              kernel="WendlandC4").build()
    integ = problem.integrator
    integ.domain_tolerance = None       # without the domain rule (which rescues this run)
    with pytest.raises(sph.StepFailedError) as info:
        while integ.current_time < problem.goal_time:
            integ.step(problem.goal_time)
    assert isinstance(info.value.__cause__, sph.TimeStepError)
    msg = str(info.value)
    # the scene's dt_min (1e-8) stops it before the clock stalls (dt = 1.3e-20 had got
    # through with no dt_min)
    assert "is below dt_min = 1e-08: the solution has blown up" in msg
    assert re.search(r"the votes: SPH: [0-9.e+-]+ \(SPH [\w ]+ limit: node \d+ of node list "
                     r"'gas'", msg)
    assert integ.current_cycle < 20


class Vanishing(NoOpPackage):
    """No state; votes dt = 1e-30 from t = 1 on (a package gone wrong)."""

    def dt(self, db, state, derivs, t):
        return (0.25 if t < 1.0 else 1e-30), f"vanishing vote at t = {t}"

    def label(self):
        return "Vanishing"


def test_a_vanishing_vote_fails_the_step_and_keeps_the_clock():
    nl = sph.NodeList("dust", n=2, dim=1)
    db = sph.DataBase([nl])
    integ = sph.ForwardEuler(db, [Vanishing()], dt_max=1.0)
    for _ in range(4):
        integ.step(10.0)
    assert integ.current_time == pytest.approx(1.0)
    with pytest.raises(sph.StepFailedError, match=r"dt = 1e-30 from Vanishing \(vanishing vote "
                       r"at t = 1.0\) does not advance t = 1.0.*the votes: Vanishing: 1e-30"):
        integ.step(10.0)
    assert integ.current_time == pytest.approx(1.0) and integ.current_cycle == 4


def test_a_vote_below_dt_min_fails_unless_clamp_dt_min():
    """A package vote below dt_min is a failure naming the votes; clamp_dt_min=True takes
    dt_min instead, as Spheral does."""
    nl = sph.NodeList("dust", n=2, dim=1)
    db = sph.DataBase([nl])
    integ = sph.ForwardEuler(db, [Vanishing()], dt_max=1.0, dt_min=1e-6)
    for _ in range(4):
        integ.step(10.0)
    with pytest.raises(sph.StepFailedError, match=r"dt = 1e-30 from Vanishing \(vanishing vote "
                       r"at t = 1.0\) is below dt_min = 1e-06.*the votes: Vanishing: 1e-30"):
        integ.step(10.0)
    assert integ.current_time == pytest.approx(1.0) and integ.current_cycle == 4
    integ.clamp_dt_min = True
    integ.step(10.0)
    assert integ.last_dt == 1e-6 and integ.dt_reason == "dt_min"
    assert integ.dump_state()["clamp_dt_min"] is True


@pytest.mark.parametrize("name", ["SynchronousRK4", "CheapSynchronousRK2"])
def test_explicit_method_with_cfl_above_one_warns(name):
    """spheral run noh --set cfl=3 --set integrator=SynchronousRK4 used to report 'ok' with
    L1 0.78 (0.055 is normal) and no word about the Courant factor."""
    with pytest.warns(SpheralWarning, match=r"package 'SPH' has a Courant factor cfl = 3.0 > 1"):
        scenes.load("noh", n=20, cfl=3.0, integrator=name).build()


def test_implicit_method_and_cfl_at_most_one_do_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error", SpheralWarning)
        scenes.load("noh", n=20, cfl=1.0, integrator="CheapSynchronousRK2").build()
        problem = scenes.load("noh", n=20).build()
        hydro = next(p for p in problem.integrator.packages if p.label() == "SPH")
        hydro.cfl = 3.0
        sph.BackwardEuler(problem.db, [hydro])


def test_with_the_domain_rule_the_same_tube_is_retried_instead_of_blowing_up():
    """The default domain rule makes every try that would leave the thermal energy below
    zero a failed try: the Courant factor 2 run above then completes, with its tries
    retried at smaller steps (and its accuracy lost, which the cfl warning announces)."""
    with pytest.warns(SpheralWarning, match="cfl = 2.0 > 1"):
        problem = scenes.load("sod", n=100, cfl=2.0, integrator="ForwardEuler").build()
    integ = problem.integrator
    assert integ.domain_tolerance == 1e-10
    while integ.current_time < problem.goal_time * (1 - 1e-12):
        integ.step(problem.goal_time)
    nodes = problem.db.node_lists[0]
    assert nodes.specific_thermal_energy[:].min() >= 0.0
    assert integ.stats["rejected_steps"] > 0
