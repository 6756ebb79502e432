"""State.update's compiled policy ops: the values, errors and modes of the policies' own
methods, and Python policies at their place in the order."""

import numpy as np
import pytest

import spheral as sph
from spheral.field_names import INCREMENT_PREFIX as D, REPLACE_PREFIX as NEW
from spheral.state.policies import compiled_kind

P = sph  # the policy classes are exported at the top level


def _problem(policy_factory, derivs_spec, seed=0, n=7, dim=2, shape=(2,)):
    """A state with field ``q`` (policy from ``policy_factory``) plus derivative fields
    named in ``derivs_spec`` (name -> "delta" or "new" or a Field shape override)."""
    rng = np.random.default_rng(seed)
    nl = sph.FluidNodeList("gas", n=n, dim=dim)
    q = sph.Field("q", nl, shape)
    q[:] = rng.normal(size=q.values.shape)
    state = sph.State()
    state.enroll(q, policy_factory())
    derivs = sph.StateDerivatives()
    for name, sh in derivs_spec.items():
        f = sph.Field(name, nl, shape if sh is None else sh)
        f[:] = rng.normal(size=f.values.shape) * 3
        derivs.enroll(f)
    return state, derivs, q


CASES = {
    "increment": (lambda: P.IncrementState(), {D + "q": None}),
    "increment wildcard 2": (lambda: P.IncrementState(wildcard_derivs=True),
                             {D + "q a": None, D + "q b": None}),
    "increment wildcard 0": (lambda: P.IncrementState(wildcard_derivs=True), {}),
    "bounded": (lambda: P.IncrementBoundedState(-0.5, 0.8), {D + "q": None}),
    "bounded callable": (lambda: P.IncrementBoundedState(lambda nl: -0.2, 0.4), {D + "q": None}),
    "bounded wildcard 0": (lambda: P.IncrementBoundedState(-0.5, 0.5, wildcard_derivs=True), {}),
    "pure replace": (lambda: P.PureReplaceState(), {NEW + "q": None}),
    "replace": (lambda: P.ReplaceState(), {NEW + "q": None, D + "q": None}),
    "pure bounded": (lambda: P.PureReplaceBoundedState(-1.0, 1.0), {NEW + "q": None}),
    "replace bounded": (lambda: P.ReplaceBoundedState(-1.0, 1.0),
                        {NEW + "q": None, D + "q": None}),
    "max replace": (lambda: P.MaxReplaceState(), {NEW + "q": None}),
}


def _run(case, compiled, mode):
    factory, spec = CASES[case]
    state, derivs, q = _problem(factory, spec)
    state.compiled_ops = compiled
    state.time_advance_only = mode == "time_advance_only"
    state.update(derivs, 0.37, 0.0, 0.37, dependent_only=mode == "dependent_only")
    return q.values.copy()


@pytest.mark.parametrize("mode", ["full", "time_advance_only", "dependent_only"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_compiled_ops_give_the_policies_values_bit_for_bit(case, mode):
    a, b = _run(case, True, mode), _run(case, False, mode)
    assert a.tobytes() == b.tobytes()


def test_every_standard_class_has_an_op_and_overrides_keep_their_code():
    for cls in (P.IncrementState, P.IncrementBoundedState, P.PureReplaceState,
                P.ReplaceState, P.PureReplaceBoundedState, P.ReplaceBoundedState,
                P.MaxReplaceState):
        assert compiled_kind(cls) > 0, cls

    class Plain(P.IncrementState):
        pass

    class OwnUpdate(P.IncrementState):
        def update(self, key, state, derivs, multiplier, t, dt):
            state[key].values[...] = 42.0

    assert compiled_kind(Plain) == compiled_kind(P.IncrementState)
    assert compiled_kind(OwnUpdate) == 0
    state, derivs, q = _problem(OwnUpdate, {D + "q": None})
    state.update(derivs, 0.1, 0.0, 0.1)
    assert np.all(q.values == 42.0)


def test_the_damping_plugins_policy_runs_its_own_update():
    policy = pytest.importorskip("spheral_damping.policy")
    assert compiled_kind(policy.DampedIncrementState) == 0


class _Recorder(sph.UpdatePolicyBase):
    """A Python policy on field ``r`` that records ``q`` when it fires."""

    def __init__(self, seen, depends_on=()):
        super().__init__(depends_on)
        self.seen = seen

    def update(self, key, state, derivs, multiplier, t, dt):
        self.seen.append(state["q|gas"].values.copy())
        state[key].values[...] = state["q|gas"].values[:, 0]


def test_a_python_policy_between_two_compiled_ops_sees_what_they_left():
    rng = np.random.default_rng(3)
    nl = sph.FluidNodeList("gas", n=5, dim=2)
    q = sph.Field("q", nl, (2,))
    r = sph.Field("r", nl, ())
    z = sph.Field("z", nl, ())
    q[:] = rng.normal(size=(5, 2))
    seen = []
    state = sph.State()
    state.enroll(q, sph.IncrementState())
    state.enroll(r, _Recorder(seen, depends_on=("q",)))
    state.enroll(z, sph.PureReplaceState(depends_on=("r",)))
    derivs = sph.StateDerivatives()
    dq = sph.Field(D + "q", nl, (2,))
    dq[:] = 1.0
    derivs.enroll(dq)
    newz = sph.Field(NEW + "z", nl, ())
    newz[:] = 7.0
    derivs.enroll(newz)
    q0 = q.values.copy()
    state.update(derivs, 0.5, 0.0, 0.5)
    assert [k for k, _ in state.update_order()] == ["q|gas", "r|gas", "z|gas"]
    np.testing.assert_array_equal(seen[0], q0 + 0.5)       # after the compiled increment
    np.testing.assert_array_equal(r.values, q0[:, 0] + 0.5)
    np.testing.assert_array_equal(z.values, 7.0)          # the compiled replace after it


@pytest.mark.parametrize("compiled", [True, False])
def test_errors_are_the_policies_own(compiled):
    # missing derivative
    state, derivs, q = _problem(lambda: P.IncrementState(), {})
    state.compiled_ops = compiled
    with pytest.raises(sph.MissingDerivativeError, match="delta q"):
        state.update(derivs, 0.1, 0.0, 0.1)
    # two derivatives without wildcard_derivs
    state, derivs, q = _problem(lambda: P.IncrementState(), {D + "q a": None, D + "q b": None})
    state.compiled_ops = compiled
    with pytest.raises(sph.AmbiguousDerivativeError):
        state.update(derivs, 0.1, 0.0, 0.1)
    # shape mismatch
    state, derivs, q = _problem(lambda: P.IncrementState(), {D + "q": ()})
    state.compiled_ops = compiled
    with pytest.raises(sph.ShapeMismatchError):
        state.update(derivs, 0.1, 0.0, 0.1)
    # non-finite: named, and the field is left as it was
    state, derivs, q = _problem(lambda: P.ReplaceState(), {NEW + "q": None})
    state.compiled_ops = compiled
    derivs[NEW + "q|gas"].values[3, 1] = np.nan
    before = q.values.copy()
    with pytest.raises(sph.NonFiniteError, match=r"'q\|gas'.*first indices \[3\]"):
        state.update(derivs, 0.1, 0.0, 0.1)
    np.testing.assert_array_equal(q.values, before)


def test_a_pending_zero_derivative_counts_as_zeros():
    state, derivs, q = _problem(lambda: P.IncrementBoundedState(-0.3, 0.3), {D + "q": None})
    d = derivs[D + "q|gas"]
    d.zero_on_demand = True
    d.zero()
    before = q.values.copy()
    state.update(derivs, 1.0, 0.0, 1.0)
    np.testing.assert_array_equal(q.values, np.clip(before, -0.3, 0.3))


def _eos_state(eos, compiled, policy_cls):
    from spheral.physics.hydro.policies import PressurePolicy, SoundSpeedPolicy  # noqa: F401

    rng = np.random.default_rng(5)
    nl = sph.FluidNodeList("gas", n=9, dim=1, eos=eos)
    nl.mass_density[:] = 1.0 + rng.random(9)
    nl.specific_thermal_energy[:] = rng.random(9)
    target = sph.Field("target", nl, ())
    state = sph.State()
    state.compiled_ops = compiled
    state.enroll(nl.mass_density)
    state.enroll(nl.specific_thermal_energy)
    state.enroll(target, policy_cls())
    return state, nl, target


class _PlainGas:
    """An EOS without a compiled form (a plugin's, duck-typed)."""

    def pressure(self, rho, eps, out=None):
        r = 0.4 * np.asarray(rho) * np.asarray(eps)
        if out is None:
            return r
        out[...] = r
        return out

    def sound_speed(self, rho, eps, out=None):
        r = np.sqrt(0.56 * np.maximum(np.asarray(eps), 0.0)) + 0 * np.asarray(rho)
        if out is None:
            return r
        out[...] = r
        return out


@pytest.mark.parametrize("which", ["pressure", "sound speed"])
@pytest.mark.parametrize("eos", ["gamma law", "plain"])
def test_equation_of_state_ops(which, eos):
    from spheral.physics.hydro.policies import PressurePolicy, SoundSpeedPolicy

    cls = PressurePolicy if which == "pressure" else SoundSpeedPolicy
    make = (lambda: sph.GammaLawGas(gamma=1.4, mu=1.0)) if eos == "gamma law" else _PlainGas
    out = []
    for compiled in (True, False):
        state, nl, target = _eos_state(make(), compiled, cls)
        state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)
        out.append(target.values.copy())
    assert out[0].tobytes() == out[1].tobytes()
    expect = (0.4 * nl.mass_density.values * nl.specific_thermal_energy.values
              if which == "pressure" else np.sqrt(0.56 * nl.specific_thermal_energy.values))
    np.testing.assert_allclose(out[0], expect, rtol=1e-14)
    # a non-finite result is the policy's own error, the field unchanged
    state, nl, target = _eos_state(make(), True, cls)
    target[:] = 3.0
    nl.specific_thermal_energy[4] = np.inf
    with pytest.raises(sph.NonFiniteError, match=r"'target\|gas'.*\[4\]"):
        state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)
    np.testing.assert_array_equal(target.values, 3.0)


def test_the_update_order_is_resolved_once_per_run(monkeypatch):
    """The plan outlives State: the integrators build a new State every step, but with the
    same keys and policy objects the dependency order is resolved (and checked) once."""
    from spheral import scenes
    from spheral.state import state as state_module

    calls = []
    real = state_module.resolve_order

    def counting(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(state_module, "resolve_order", counting)
    state_module._ORDERS.clear()
    integ = scenes.load("sod", n=60).build().integrator
    for _ in range(8):
        integ.step(1e9)
    assert len(calls) == 1
    # a change of policy objects (another density update) resolves it again
    hydro = next(p for p in integ.packages if type(p).__name__ == "SPH")
    hydro.density_update = "sum"
    integ.step(1e9)
    assert len(calls) == 2


def test_a_policy_that_depends_on_its_own_field_is_a_cycle():
    """As Spheral's State::update: the own field is never complete before the policy fires."""
    state, derivs, q = _problem(lambda: P.IncrementState(depends_on=("q",)), {D + "q": None})
    with pytest.raises(sph.CircularDependencyError, match=r"'q\|gas' \(IncrementState\) "
                       r"depends on \['q'\] \(its own field name 'q'"):
        state.update(derivs, 0.1, 0.0, 0.1)


def test_a_policy_object_with_its_own_update_runs_it():
    """An instance given its own update (a test double) is called, not the compiled op."""
    state, derivs, q = _problem(lambda: P.IncrementState(), {D + "q": None})
    policy = state.policy("q|gas")
    calls = []
    policy.update = lambda *a: calls.append(a)
    before = q.values.copy()
    state.update(derivs, 0.1, 0.0, 0.1)
    assert len(calls) == 1 and np.array_equal(q.values, before)


def test_a_method_replaced_on_a_standard_class_is_not_compiled():
    class Local(P.IncrementState):
        pass

    def update(self, key, state, derivs, multiplier, t, dt):
        state[key].values[...] = -3.0

    Local.update = update          # defined outside spheral, assigned on the class
    assert compiled_kind(Local) == 0


def test_policies_on_keys_without_a_node_list():
    """A policy on a plain key ("timestep") is filed under that key, as before."""
    state = sph.State()
    state.enroll("timestep", 1.0)
    p = sph.UpdatePolicyBase()
    state.add_policy("timestep", p)
    assert state.policy("timestep") is p and "timestep" in state.policies
    state.remove_policy("timestep")
    assert state.policy("timestep") is None


@pytest.mark.parametrize("scene,opts", [("noh", {"n": 60}), ("sod", {"n": 60}),
                                        ("noh", {"geometry": "cylindrical", "n": 10}),
                                        ("noh", {"geometry": "cylindrical", "n": 10,
                                                 "energy_weighting": "monotone"}),
                                        ("sod", {"n": 60, "energy_weighting": "monotone"})])
def test_a_run_with_compiled_ops_is_the_run_with_every_policy_s_methods(scene, opts,
                                                                         monkeypatch):
    """Whole runs (compatible energy, EOS, bounded density, ideal H, ghosts) give the same
    bits with the compiled ops as with every policy's own methods."""
    from spheral import scenes

    finals = []
    for compiled in (True, False):
        monkeypatch.setattr(sph.State, "compiled_ops", compiled)
        p = scenes.load(scene, **opts).build()
        for _ in range(25):
            p.integrator.step(p.goal_time)
        nl = p.db.node_lists[0]
        finals.append(b"".join(np.ascontiguousarray(nl.fields[k].values).tobytes()
                               for k in sorted(nl.fields)))
    assert finals[0] == finals[1]


def test_kept_plans_do_not_keep_an_earlier_problem_alive():
    """A parameter sweep: once the next problem has stepped, nothing the plans keep (update
    orders, layouts, ghost plans) holds the previous problem's DataBase."""
    import gc
    import weakref

    from spheral import scenes

    p = scenes.load("noh", n=30).build()
    p.integrator.step(p.goal_time)
    gone = weakref.ref(p.db)
    del p
    q = scenes.load("noh", n=31).build()
    for _ in range(3):
        q.integrator.step(q.goal_time)
    gc.collect()
    assert gone() is None


@pytest.mark.parametrize("weighting", ["predicted", "monotone", "dudt"])
def test_the_compiled_energy_update_refreshes_the_ghosts_as_the_policy_does(weighting,
                                                                           monkeypatch):
    """On a divided problem each ghost refresh is an exchange between the ranks, so a rank
    on the compiled update and one on the policy's own method must make the same
    refreshes: the same calls with the same fields."""
    from spheral import scenes

    seen = []
    for compiled in (True, False):
        monkeypatch.setattr(sph.State, "compiled_ops", compiled)
        p = scenes.load("noh", n=40, energy_weighting=weighting).build()
        hydro = next(q for q in p.integrator.packages if isinstance(q, sph.SPH))
        policy = hydro._energy_policy(p.db)
        calls = []
        inner = policy._refresh_ghosts
        policy._refresh_ghosts = lambda fields, inner=inner: (
            calls.append(tuple(f.name for f in fields)), inner(fields))[1]
        for _ in range(3):
            p.integrator.step(p.goal_time)
        seen.append(calls)
    assert seen[0] and seen[0] == seen[1]
