"""The base Integrator: time controls, dt selection, package list, hooks and stats."""

import math

import numpy as np
import pytest

import spheral as sph
from spheral.errors import (
    ContractError,
    StepFailedError,
    TimeStepError,
    ValidationError,
)
from spheral.integrators import (
    ForwardEuler,
    Integrator,
    SpheralWarning,
    SynchronousRK2,
)

from _odes import Decay, advance


def make(nl, votes, names=None):
    names = names or [f"p{i}" for i in range(len(votes))]
    return [Decay(nl, vote=v, name=n) for v, n in zip(votes, names)]


# -- construction and validation ----------------------------------------------------------
def test_spheral_defaults(line):
    nl, db = line
    integ = ForwardEuler(db)
    assert (integ.dt_min, integ.dt_max, integ.dt_growth, integ.dt_check_frac) == (
        0.0, math.inf, 2.0, 0.5)
    assert integ.allow_dt_check is True
    assert integ.update_boundary_frequency == 1
    assert integ.rigorous_boundaries is False
    assert integ.cull_ghost_nodes is False   # Spheral: True (see the docstring)
    assert (integ.current_time, integ.current_cycle, integ.dt_multiplier) == (0.0, 0, 1.0)
    assert integ.last_dt == math.inf
    assert integ.packages == ()


@pytest.mark.parametrize("param, value, allowed", [
    ("dt_min", -1.0, "[0, inf)"),
    ("dt_max", 0.0, "(0, inf]"),
    ("dt_growth", float("nan"), "(0, inf)"),
    ("dt_check_frac", 1.5, "[0, 1]"),
    ("allow_dt_check", "yes", "True or False"),
    ("update_boundary_frequency", 0, "an integer >= 1"),
    ("update_boundary_frequency", 2.0, "an integer >= 1"),
    ("last_dt", -2.0, "(0, inf]"),
    ("current_cycle", -1, "an integer >= 0"),
])
def test_invalid_time_controls_name_parameter_owner_allowed_and_value(line, param, value, allowed):
    nl, db = line
    with pytest.raises(ValidationError) as info:
        SynchronousRK2(db, **{param: value})
    msg = str(info.value)
    assert "SynchronousRK2" in msg and repr(param) in msg and allowed in msg
    assert repr(value) in msg
    integ = SynchronousRK2(db)
    with pytest.raises(ValidationError, match=param):
        setattr(integ, param, value)


def test_dt_min_cannot_exceed_dt_max(line):
    nl, db = line
    with pytest.raises(ValidationError, match="dt_min"):
        ForwardEuler(db, dt_min=2.0, dt_max=1.0)
    integ = ForwardEuler(db, dt_min=0.5)
    with pytest.raises(ValidationError, match="dt_min"):
        integ.dt_max = 0.1


def test_db_and_packages_are_checked(line):
    nl, db = line
    with pytest.raises(ValidationError, match="DataBase"):
        ForwardEuler([nl])
    with pytest.raises(ValidationError, match="Physics"):
        ForwardEuler(db, [object()])


def test_max_time_must_exceed_current_time(line):
    nl, db = line
    integ = ForwardEuler(db, make(nl, [0.1]), current_time=1.0)
    for bad in (1.0, 0.5, float("nan"), "soon"):
        with pytest.raises(ValidationError, match="max_time"):
            integ.step(bad)


# -- dt selection ---------------------------------------------------------------------------
def test_smallest_positive_vote_wins_and_is_recorded(line):
    nl, db = line
    integ = ForwardEuler(db, make(nl, [0.3, -1.0, 0.2, 0.0], ["a", "b", "c", "d"]))
    integ.step(10.0)
    assert integ.last_dt == 0.2
    assert integ.dt_limiter == "c"
    assert integ.dt_reason == "c vote at t=0.0"


def test_votes_above_dt_max_and_growth_limit(line):
    nl, db = line
    integ = ForwardEuler(db, make(nl, [5.0]), dt_max=1.0)
    integ.step(10.0)
    assert (integ.last_dt, integ.dt_limiter, integ.dt_reason) == (1.0, "integrator", "dt_max")
    integ = ForwardEuler(db, make(nl, [5.0]), last_dt=0.01, dt_growth=3.0)
    dts = []
    for _ in range(4):
        integ.step(100.0)
        dts.append(integ.last_dt)
    assert dts == pytest.approx([0.03, 0.09, 0.27, 0.81], rel=1e-15)
    assert integ.dt_limiter == "integrator" and "dt_growth" in integ.dt_reason


def test_dt_min_raises_small_votes_with_clamp_dt_min(line):
    nl, db = line
    integ = ForwardEuler(db, make(nl, [1e-9]), dt_min=0.25, clamp_dt_min=True)
    integ.step(10.0)
    assert integ.last_dt == 0.25 and integ.dt_reason == "dt_min"


@pytest.mark.parametrize("t0, t_end", [(0.2, 0.9), (0.3, 0.9), (0.0, 1.0)])
def test_last_step_lands_exactly_on_max_time(line, t0, t_end, integrator_cls):
    nl, db = line
    integ = integrator_cls(db, make(nl, [0.3]), current_time=t0)
    advance(integ, t_end)
    assert integ.current_time == t_end
    assert integ.last_dt <= 0.3
    with pytest.raises(ValidationError):
        integ.step(t_end)


def test_no_vote_and_infinite_dt_max_is_a_time_step_error(line):
    nl, db = line
    integ = ForwardEuler(db, make(nl, [0.0]))
    with pytest.raises(StepFailedError) as info:
        integ.step(math.inf)
    assert isinstance(info.value.__cause__, TimeStepError)
    # with a finite max_time the step simply goes there
    integ.step(2.0)
    assert integ.current_time == 2.0


def test_nan_vote_names_the_package(line):
    nl, db = line
    integ = ForwardEuler(db, make(nl, [float("nan")], ["Broken"]))
    with pytest.raises(StepFailedError, match="Broken") as info:
        integ.step(1.0)
    assert isinstance(info.value.__cause__, TimeStepError)
    assert integ.current_cycle == 0


# -- package list ---------------------------------------------------------------------------
class Leaf(Decay):
    def __init__(self, nl, name, pre=(), post=()):
        super().__init__(nl, name=name)
        self.y = sph.Field("y " + name, nl)
        self.dy = sph.Field("delta y " + name, nl)
        self.key = self.y.name + "|" + nl.name
        self.dkey = self.dy.name + "|" + nl.name
        self._pre_subpackages = list(pre)
        self._post_subpackages = list(post)


def test_subpackages_are_inserted_in_execution_order(line):
    nl, db = line
    d = Leaf(nl, "D")
    a = Leaf(nl, "A", pre=[d])
    b, c = Leaf(nl, "B"), Leaf(nl, "C")
    p = Leaf(nl, "P", pre=[a], post=[b, c])
    integ = ForwardEuler(db, [p])
    assert [q.label() for q in integ.packages] == ["D", "A", "P", "B", "C"]
    q = Leaf(nl, "Q", pre=[a], post=[c])  # shared subpackages are not duplicated
    integ.append_physics_package(q)
    assert [x.label() for x in integ.packages] == ["D", "A", "P", "B", "C", "Q"]
    with pytest.warns(SpheralWarning, match="'P' is already"):
        integ.append_physics_package(p)
    assert len(integ.packages) == 6 and integ.have_physics_package(p)


def test_contract_check_runs_on_the_whole_list_when_appending(line, monkeypatch):
    import spheral.plugins

    nl, db = line
    seen = []
    monkeypatch.setattr(spheral.plugins, "check", lambda pkgs, db: seen.append(list(pkgs)))
    a, b = Leaf(nl, "A"), Leaf(nl, "B")
    integ = ForwardEuler(db, [a])
    integ.append_physics_package(b)
    assert seen == [[a], [a, b]]
    ForwardEuler(db, [a, b], check_contracts=False)
    assert len(seen) == 2


def test_a_package_breaking_the_contract_is_refused(line):
    nl, db = line

    class NoDerivative(Decay):
        def register_derivatives(self, db, derivs):
            pass

    good = Decay(nl, name="good")
    bad = NoDerivative(nl, name="bad")
    bad.y = sph.Field("z", nl)
    with pytest.raises(ContractError, match="bad"):
        ForwardEuler(db, [bad])
    integ = ForwardEuler(db, [good])
    with pytest.raises(ContractError):
        integ.append_physics_package(bad)
    assert integ.packages == (good,)


# -- hooks ------------------------------------------------------------------------------------
class Recorder(Decay):
    """Decay that records every hook call with the integrator-supplied time."""

    def __init__(self, nl, **kw):
        super().__init__(nl, **kw)
        self.log = []

    def pre_step_initialize(self, db, state, derivs):
        self.log.append(("pre_step_initialize", None))

    def initialize(self, t, dt, db, state, derivs):
        self.log.append(("initialize", t))
        return False

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        self.log.append(("evaluate_derivatives", t))
        super().evaluate_derivatives(t, dt, db, state, derivs)

    def finalize_derivatives(self, t, dt, db, state, derivs):
        self.log.append(("finalize_derivatives", t))

    def post_state_update(self, t, dt, db, state, derivs):
        self.log.append(("post_state_update", t))
        return False

    def finalize(self, t, dt, db, state, derivs):
        self.log.append(("finalize", t))

    def enforce_boundaries(self, state, derivs):
        self.log.append(("enforce_boundaries", None))


def test_hook_protocol_of_every_method(line, integrator_cls):
    nl, db = line
    rec = Recorder(nl, vote=0.125)
    integ = integrator_cls(db, [rec])
    integ.step(10.0)
    hooks = [h for h, _ in rec.log]
    assert hooks[0] == "pre_step_initialize" and hooks.count("pre_step_initialize") == 1
    assert hooks.count("finalize") == 1
    n_eval = hooks.count("evaluate_derivatives")
    assert hooks.count("initialize") >= n_eval  # CheapRK2 initializes before a reused predictor
    assert hooks.count("finalize_derivatives") == n_eval
    if integrator_cls.derivative_evaluations_per_step is not None:
        first_step = integrator_cls.derivative_evaluations_per_step + (
            1 if integrator_cls.name == "CheapSynchronousRK2" else 0)
        assert n_eval == first_step
    # each evaluation is initialized, evaluated, finalized in that order
    for i, h in enumerate(hooks):
        if h == "evaluate_derivatives":
            assert hooks[i - 1] == "initialize" and hooks[i + 1] == "finalize_derivatives"
    # every package time lies within the step, and the step ends with finalize at t + dt
    times = [t for _, t in rec.log if t is not None]
    assert all(0.0 <= t <= 0.125 for t in times)
    assert ("finalize", 0.125) in rec.log
    assert integ.current_time == 0.125 and integ.current_cycle == 1


def test_rk2_stage_times(line):
    nl, db = line
    rec = Recorder(nl, vote=0.5)
    SynchronousRK2(db, [rec]).step(10.0)
    evals = [t for h, t in rec.log if h == "evaluate_derivatives"]
    updates = [t for h, t in rec.log if h == "post_state_update"]
    assert evals == [0.0, 0.25] and updates == [0.25, 0.5]


def test_initialize_asking_for_ghosts_refreshes_them(line):
    from _odes import FakeBoundary

    nl, db = line

    class Asks(Decay):
        def initialize(self, t, dt, db, state, derivs):
            return True

    pkg = Asks(nl, vote=0.1)
    fb = pkg.append_boundary(FakeBoundary())
    integ = ForwardEuler(db, [pkg])
    integ.step(1.0)
    # one refresh after State construction, one asked for by initialize, one after the update
    assert fb.counts["update_ghost_nodes"] == 1 + 3


def test_stats_keys_and_phase_timers(line, integrator_cls):
    nl, db = line
    integ = integrator_cls(db, make(nl, [0.1]))
    advance(integ, 0.5)
    s = integ.stats
    for key in ("steps", "rejected_steps", "derivative_evaluations", "neighbor_updates",
                "ghost_updates", "phase_seconds"):
        assert key in s
    assert s["steps"] == 5 and s["rejected_steps"] == 0
    for phase in ("dt", "derivatives", "update", "boundaries", "neighbors"):
        assert phase in s["phase_seconds"]
    assert s["phase_seconds"]["derivatives"] > 0 and s["phase_seconds"]["update"] > 0
    assert sum(s["phase_seconds"].values()) <= s["seconds"]
    assert "steps" in s.summary()
    s.reset()
    assert s["steps"] == 0 and s["phase_seconds"]["dt"] == 0.0


def test_dump_and_restore_dump(line):
    nl, db = line
    a = ForwardEuler(db, make(nl, [0.1]))
    advance(a, 0.3)
    b = ForwardEuler(db, make(nl, [0.1]))
    b.restore_dump(a.dump_state())
    assert (b.current_time, b.current_cycle, b.last_dt) == (a.current_time, a.current_cycle,
                                                            a.last_dt)
    with pytest.raises(ValidationError, match="unknown"):
        b.restore_dump({"warp": 9})


def test_base_class_has_no_method(line):
    nl, db = line
    with pytest.raises(StepFailedError) as info:
        Integrator(db, make(nl, [0.1])).step(1.0)
    assert isinstance(info.value.__cause__, NotImplementedError)


def test_plain_numbers_are_accepted_as_votes(line):
    nl, db = line

    class Bare(Decay):
        def dt(self, db, state, derivs, t):
            return 0.2

    integ = ForwardEuler(db, [Bare(nl)])
    integ.step(1.0)
    assert integ.last_dt == 0.2 and integ.dt_reason == ""


def test_repr(line):
    nl, db = line
    assert "ForwardEuler" in repr(ForwardEuler(db, make(nl, [0.1], ["x"])))


class Doubling(Decay):
    """Doubles its field in pre_step_initialize: a package changing the state at step start."""

    def pre_step_initialize(self, db, state, derivs):
        state[self.key].values[:] *= 2.0


def test_state_changes_of_pre_step_hooks_survive_the_restore_point(integrator_cls):
    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    pkg = Doubling(nl, vote=0.1)
    pkg.y.values[:] = [1.0, 2.0, 3.0]
    integrator_cls(db, [pkg]).step(1.0)
    nl2 = sph.NodeList("line", n=3, dim=1)
    ref = Decay(nl2, vote=0.1)
    ref.y.values[:] = [2.0, 4.0, 6.0]
    integrator_cls(sph.DataBase([nl2]), [ref]).step(1.0)
    assert np.array_equal(pkg.y.values, ref.y.values)
