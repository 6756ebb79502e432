"""copy_state_from: an owned snapshot refilled in place gives the snapshot copy_state gives,
without aliasing the live entries, and integrators keep their snapshots from step to step."""

import numpy as np
import pytest

import spheral as sph
from spheral.physics.hydro.policies import PairAccelerations


def _state():
    a = sph.FluidNodeList("a", n=4, dim=2)
    a.set_ghost_count(1)
    s = sph.State()
    s.enroll(a.position, sph.IncrementState())
    s.enroll(a.mass_density)
    s.enroll("box", np.array([1.0, 2.0]))
    s.enroll("history", [1, 2])
    s.enroll("count", 3)
    pairs = PairAccelerations(2)
    pairs.resize(5)[...] = 1.5
    s.enroll("pairs", pairs)
    a.position.all_values[...] = np.arange(10.0).reshape(5, 2)
    a.mass_density.all_values[...] = 2.0
    return a, s


def _values(reg):
    out = {}
    for k in reg.keys():
        v = reg[k]
        if isinstance(v, sph.Field):
            out[k] = v.all_values.copy()
        elif isinstance(v, PairAccelerations):
            out[k] = v.values.copy()
        elif isinstance(v, np.ndarray):
            out[k] = v.copy()
        else:
            out[k] = v if not isinstance(v, list) else list(v)
    return out


def _same(x, y):
    assert x.keys() == y.keys()
    for k in x:
        np.testing.assert_array_equal(np.asarray(x[k]), np.asarray(y[k]), err_msg=k)


def test_refill_reuses_owned_storage_and_owns_its_entries():
    a, s = _state()
    snap = s.copy().copy_state()
    owned = {k: snap[k] for k in ("position|a", "mass density|a", "box", "pairs")}
    a.position.all_values[...] = -1.0
    s["box"][...] = 7.0
    s["history"].append(9)
    s._replace("count", 4)
    s["pairs"].resize(5)[...] = 2.5
    expected = s.copy().copy_state()
    assert snap.copy_state_from(s) is snap
    for k, v in owned.items():
        assert snap[k] is v                        # same storage, refilled
        assert v is not s[k]                       # and not the live entry
    _same(_values(snap), _values(expected))
    assert snap.policy("position|a") is s.policy("position|a")
    # owned: trial updates of the live state leave the snapshot alone; assign restores
    before = _values(snap)
    a.position.all_values[...] = 99.0
    s["box"][...] = 99.0
    s["history"].append(99)
    s["pairs"].resize(5)[...] = 99.0
    _same(_values(snap), before)
    s.assign(snap)
    _same(_values(s), before)


def test_entries_that_no_longer_fit_are_cloned():
    a, s = _state()
    snap = s.copy().copy_state()
    old_pos, old_box = snap["position|a"], snap["box"]
    a.set_ghost_count(3)                          # the snapshot's clone follows the list
    s._replace("box", np.zeros(5))                 # another shape
    b = sph.FluidNodeList("b", n=2, dim=2)
    s.enroll(b.position)                           # a new key
    snap.copy_state_from(s)
    assert snap["position|a"] is old_pos and old_pos.all_values.shape == (7, 2)
    assert snap["box"] is not old_box and snap["box"].shape == (5,)
    assert snap["position|b"] is not b.position
    _same(_values(snap), _values(s))


def test_a_reference_copy_is_never_written_through():
    a, s = _state()
    ref = s.copy()                                 # refers to the live fields
    other = sph.State()
    other.enroll(a.mass_density)
    a.mass_density.all_values[...] = 5.0
    live = a.mass_density
    ref.copy_state_from(other)                     # owns nothing: clones
    assert ref["mass density|a"] is not live and np.all(live.all_values == 5.0)
    assert s["position|a"] is a.position


def test_copy_state_from_refuses_another_registry_class():
    _, s = _state()
    with pytest.raises(sph.ValidationError, match="copy_state_from"):
        s.copy().copy_state().copy_state_from(sph.StateDerivatives())


def _python_calls(fn):
    """Python-level function calls made by ``fn()`` (what cProfile counts, builtins too)."""
    import cProfile
    import pstats

    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    return pstats.Stats(prof).total_calls


@pytest.mark.parametrize("op", ["copy_state_from", "copy_changes_from", "assign"])
def test_whole_state_copies_take_a_constant_number_of_calls(op):
    """Snapshots and restores do not call Python per field once the shapes have settled."""
    counts = []
    for n_fields in (4, 40):
        nl = sph.FluidNodeList("gas", n=20, dim=2)
        state = sph.State()
        fields = [sph.Field(f"q{k}", nl, (2,)) for k in range(n_fields)]
        for k, f in enumerate(fields):
            f[:] = k
            state.enroll(f)
        base = state.copy().copy_state()
        snap = state.copy().copy_state()
        for f in fields:
            f[:] = -1.0
        if op == "copy_state_from":
            calls = _python_calls(lambda: snap.copy_state_from(state))
            assert all(np.all(snap[state.key(f)].values == -1.0) for f in fields)
        elif op == "copy_changes_from":
            snap.copy_changes_from(state, base, {"q0"})
            calls = _python_calls(lambda: snap.copy_changes_from(state, base, {"q0"}))
        else:
            calls = _python_calls(lambda: state.assign(base))
            assert all(np.all(f.values == k) for k, f in enumerate(fields))
        counts.append(calls)
    assert counts[0] == counts[1], counts


def test_assign_ghosts_only_copies_the_ghost_rows_of_those_keys():
    """assign(other, ghosts_only=keys): the named Fields get the source's ghost rows and keep
    their internal rows; every other Field gets everything; a pending zero is copied whole."""
    a, s = _state()
    snap = s.copy().copy_state()
    a.position.all_values[...] = -7.0
    a.mass_density.all_values[...] = -7.0
    s.assign(snap, ghosts_only={"position|a"})
    x, rho = a.position.all_values, a.mass_density.all_values
    np.testing.assert_array_equal(x[: a.n_internal], -7.0)           # kept
    np.testing.assert_array_equal(x[a.n_internal:], np.arange(10.0).reshape(5, 2)[4:])
    np.testing.assert_array_equal(rho, 2.0)                            # not named: all rows
    a.position.zero_on_demand = True
    a.position.zero()
    s.assign(snap, ghosts_only={"position|a"})
    assert not a.position.zero_pending
    np.testing.assert_array_equal(a.position.all_values, np.arange(10.0).reshape(5, 2))
