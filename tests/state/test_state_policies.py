"""The standard policy family, its Cython arithmetic against numpy, and its error messages."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import spheral as sph
from spheral._kernels import _policy_ops as ops

SHAPES = {"scalar": lambda d: (), "vector": lambda d: (d,), "tensor": lambda d: (d, d)}


def _setup(dim, shape, n=6, seed=0):
    rng = np.random.default_rng(seed)
    nl = sph.FluidNodeList("gas", n=n, dim=dim)
    f = sph.Field("q", nl, shape)
    f[:] = rng.normal(size=f.values.shape)
    state = sph.State()
    derivs = sph.StateDerivatives()
    return rng, nl, f, state, derivs


# -- Cython kernels against plain numpy ---------------------------------------------------

def test_ops_match_numpy(rng):
    f = rng.normal(size=1000)
    df = rng.normal(size=1000)
    new = rng.normal(size=1000)
    for fn, ref, args in [
        (ops.increment, lambda: f + 0.3 * df, (df, 0.3)),
        (ops.increment_bounded, lambda: np.clip(f + 0.3 * df, -0.5, 0.7), (df, 0.3, -0.5, 0.7)),
        (ops.replace, lambda: new, (new,)),
        (ops.replace_bounded, lambda: np.clip(new, -0.5, 0.7), (new, -0.5, 0.7)),
        (ops.max_replace, lambda: np.maximum(f, new), (new,)),
    ]:
        out = f.copy()
        assert fn(out, *args) == -1
        np.testing.assert_array_equal(out, ref())
    acc = f.copy()
    ops.accumulate(acc, df)
    np.testing.assert_array_equal(acc, f + df)


def test_ops_check_before_write():
    f = np.ones(5)
    df = np.array([0, 0, np.inf, 0, np.nan])
    assert ops.increment(f, df, 1.0) == 2
    np.testing.assert_array_equal(f, 1.0)  # untouched
    assert ops.replace(f, df) == 2
    assert ops.max_replace(f, df) == 2
    assert ops.increment_bounded(f, df, 1.0, 0, 1) == 2
    assert ops.replace_bounded(f, df, 0, 1) == 2
    np.testing.assert_array_equal(f, 1.0)
    assert ops.first_nonfinite(np.array([1.0, 2.0])) == -1
    assert ops.first_nonfinite(np.array([1.0, np.nan])) == 1
    big = np.full(3, 1e308)
    assert ops.increment(big.copy(), big, 1.0) == 0  # overflow to inf is caught


# -- policies on scalar, vector and tensor fields ------------------------------------------

@pytest.mark.parametrize("kind", SHAPES)
def test_increment_state(dim, kind):
    rng, nl, f, state, derivs = _setup(dim, SHAPES[kind](dim))
    df = sph.Field("delta q", nl, f.value_shape)
    df[:] = rng.normal(size=df.values.shape)
    state.enroll(f, sph.IncrementState())
    derivs.enroll(df)
    expected = f.values + 0.25 * df.values
    state.update(derivs, 0.25, 0.0, 0.25)
    np.testing.assert_allclose(f.values, expected, rtol=0, atol=0)


@pytest.mark.parametrize("kind", SHAPES)
def test_wildcard_increment_sums_all_matches(dim, kind):
    rng, nl, f, state, derivs = _setup(dim, SHAPES[kind](dim))
    parts = []
    for suffix in ("hydro", "gravity", ""):
        name = ("delta q " + suffix).strip()
        d = sph.Field(name, nl, f.value_shape)
        d[:] = rng.normal(size=d.values.shape)
        derivs.enroll(d)
        parts.append(d.values.copy())
    other = sph.FluidNodeList("other", n=6, dim=dim)
    derivs.enroll(sph.Field("delta q", other, f.value_shape, fill=100.0))  # other node list
    state.enroll(f, sph.IncrementState(wildcard_derivs=True))
    expected = f.values + 0.5 * (parts[0] + parts[1] + parts[2])
    state.update(derivs, 0.5, 0.0, 0.5)
    np.testing.assert_allclose(f.values, expected, rtol=1e-15, atol=1e-15)


def test_wildcard_increment_without_a_match_leaves_that_node_list_alone(dim):
    """Spec: the wildcard accumulates every matching derivative, so with none on a node list
    it leaves that list's field as it is, while another list's field is incremented; a
    bounded one still clamps; its serialized rate is zero."""
    rng, nl, f, state, derivs = _setup(dim, (dim,))
    other = sph.FluidNodeList("other", n=6, dim=dim)
    g = sph.Field("q", other, (dim,), fill=2.0)
    dg = sph.Field("delta q hydro", other, (dim,), fill=3.0)
    derivs.enroll(dg)
    state.enroll(f, sph.IncrementState(wildcard_derivs=True))
    state.enroll(g, sph.IncrementState(wildcard_derivs=True))
    before = f.values.copy()
    state.update(derivs, 0.5, 0.0, 0.5)
    np.testing.assert_array_equal(f.values, before)
    np.testing.assert_array_equal(g.values, 3.5)
    policy = sph.IncrementState(wildcard_derivs=True)
    np.testing.assert_array_equal(policy.serialize_derivatives(state.key(f), derivs, state),
                                  np.zeros(before.size))
    # bounded: nothing to add, the bounds still hold
    h = sph.Field("r", nl, fill=5.0)
    s2 = sph.State()
    s2.enroll(h, sph.IncrementBoundedState(0.0, 4.0, wildcard_derivs=True))
    s2.update(sph.StateDerivatives(), 1.0, 0.0, 1.0)
    np.testing.assert_array_equal(h.values, 4.0)


def test_non_wildcard_requires_exactly_one(dim):
    _, nl, f, state, derivs = _setup(dim, ())
    state.enroll(f, sph.IncrementState())
    with pytest.raises(sph.MissingDerivativeError, match=r"'q\|gas'.*'delta q\.\.\.'.*'gas'"):
        state.update(derivs, 1.0, 0.0, 1.0)
    derivs.enroll(sph.Field("delta q a", nl))
    derivs.enroll(sph.Field("delta q b", nl))
    with pytest.raises(sph.AmbiguousDerivativeError, match=r"2 derivative fields match.*wildcard_derivs"):
        state.update(derivs, 1.0, 0.0, 1.0)


def test_shape_mismatch_is_an_error(dim):
    _, nl, f, state, derivs = _setup(dim, (dim,))
    state.enroll(f, sph.IncrementState())
    derivs.enroll(sph.Field("delta q", nl))  # scalar derivative for a vector field
    with pytest.raises(sph.ShapeMismatchError, match=r"'delta q\|gas'.*shape \(\).*'q\|gas'"):
        state.update(derivs, 1.0, 0.0, 1.0)


def test_increment_nonfinite_names_field_node_list_and_nodes():
    _, nl, f, state, derivs = _setup(1, ())
    before = f.values.copy()
    df = sph.Field("delta q", nl)
    df[3] = np.nan
    df[5] = np.inf
    derivs.enroll(df)
    state.enroll(f, sph.IncrementState())
    with pytest.raises(sph.NonFiniteError, match=r"'q\|gas'.*node list 'gas'.*2 node\(s\).*\[3, 5\]"):
        state.update(derivs, 1.0, 0.0, 1.0)
    np.testing.assert_array_equal(f.values, before)


def test_bounded_increment_with_per_node_list_and_callable_bounds():
    a = sph.FluidNodeList("a", n=4, dim=1)
    b = sph.FluidNodeList("b", n=4, dim=1, rho_min=0.5)
    state, derivs = sph.State(), sph.StateDerivatives()
    for nl in (a, b):
        nl.mass_density[:] = 1.0
        d = sph.Field("delta mass density", nl)
        d[:] = [-10.0, -0.1, 0.1, 10.0]
        derivs.enroll(d)
    pol = sph.IncrementBoundedState(min_value=lambda nl: nl.rho_min, max_value={"a": 2.0})
    state.enroll(sph.FieldList([a.mass_density, b.mass_density]), pol)
    state.update(derivs, 1.0, 0.0, 1.0)
    np.testing.assert_allclose(a.mass_density[:], [1e-200, 0.9, 1.1, 2.0])
    np.testing.assert_allclose(b.mass_density[:], [0.5, 0.9, 1.1, 11.0])


@pytest.mark.parametrize("kind", SHAPES)
def test_replace_family(dim, kind):
    rng, nl, f, state, derivs = _setup(dim, SHAPES[kind](dim))
    # replacement data is looked up as "new " + full key: the field "new q" on "gas"
    new = sph.Field("new q", nl, f.value_shape)
    new[:] = rng.normal(size=new.values.shape)
    assert derivs.enroll(new) == "new " + "q|gas"
    delta = sph.Field("delta q", nl, f.value_shape, fill=1.0)
    derivs.enroll(delta)
    f0 = f.values.copy()

    for policy, expect, expect_inc in [
        (sph.PureReplaceState(), new.values, new.values),
        (sph.ReplaceState(), new.values, f0 + 0.5),
        (sph.PureReplaceBoundedState(-0.2, 0.3), np.clip(new.values, -0.2, 0.3), np.clip(new.values, -0.2, 0.3)),
        (sph.ReplaceBoundedState(-0.2, 0.3), np.clip(new.values, -0.2, 0.3), np.clip(f0 + 0.5, -0.2, 0.3)),
        (sph.MaxReplaceState(), np.maximum(f0, new.values), np.maximum(f0, new.values)),
    ]:
        for time_advance_only, exp in ((False, expect), (True, expect_inc)):
            f[:] = f0
            s = sph.State()
            s.enroll(f, policy)
            s.time_advance_only = time_advance_only
            s.update(derivs, 0.5, 0.0, 0.5)
            np.testing.assert_array_equal(f.values, exp, err_msg=f"{policy!r} tao={time_advance_only}")


def test_missing_replacement_is_named():
    _, nl, f, state, derivs = _setup(2, ())
    state.enroll(f, sph.ReplaceState())
    with pytest.raises(sph.MissingDerivativeError, match=r"replacement field 'new q\|gas'"):
        state.update(derivs, 1.0, 0.0, 1.0)


def test_serialize_round_trip(dim):
    rng, nl, f, state, derivs = _setup(dim, (dim, dim))
    pol = sph.IncrementState()
    state.enroll(f, pol)
    df = sph.Field("delta q", nl, f.value_shape)
    df[:] = rng.normal(size=df.values.shape)
    derivs.enroll(df)
    v = pol.serialize("q|gas", state)
    assert v.shape == (f.values.size,) and pol.serial_size("q|gas", state) == v.size
    np.testing.assert_array_equal(pol.serialize_derivatives("q|gas", derivs, state), df.values.reshape(-1))
    f[:] = 0.0
    pol.deserialize("q|gas", state, v)
    np.testing.assert_array_equal(f.values.reshape(-1), v)
    with pytest.raises(sph.ShapeMismatchError):
        pol.deserialize("q|gas", state, v[:-1])
    assert pol.independent() and not sph.ReplaceState().independent()


def test_policy_argument_validation():
    with pytest.raises(sph.ValidationError, match="without '|'"):
        sph.IncrementState(depends_on=("position|gas",))
    with pytest.raises(sph.ValidationError, match="min_value .* exceeds"):
        sph.IncrementBoundedState(2.0, 1.0)
    with pytest.raises(sph.ValidationError, match="max_value must be"):
        sph.ReplaceBoundedState(0.0, "big")


# -- property tests of the policy algebra --------------------------------------------------

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(f0=arrays(np.float64, 9, elements=finite), df=arrays(np.float64, 9, elements=finite),
       m=st.floats(-10, 10))
def test_increment_then_negative_increment_restores(f0, df, m):
    nl = sph.NodeList("n", n=3, dim=3)
    f = sph.Field("q", nl, (3,))
    f[:] = f0.reshape(3, 3)
    d = sph.Field("delta q", nl, (3,))
    d[:] = df.reshape(3, 3)
    s, ds = sph.State(), sph.StateDerivatives()
    s.enroll(f, sph.IncrementState())
    ds.enroll(d)
    s.update(ds, m, 0.0, m)
    s.update(ds, -m, 0.0, -m)
    scale = np.abs(f0).max() + abs(m) * np.abs(df).max() + 1.0
    np.testing.assert_allclose(f.values.reshape(-1), f0, rtol=0, atol=4e-16 * scale)


@settings(max_examples=60, deadline=None)
@given(f0=arrays(np.float64, 4, elements=finite), a=arrays(np.float64, 4, elements=finite),
       b=arrays(np.float64, 4, elements=finite), m=st.floats(-10, 10))
def test_wildcard_sum_equals_separate_increments(f0, a, b, m):
    nl = sph.NodeList("n", n=4, dim=1)
    f = sph.Field("q", nl)
    da, db_ = sph.Field("delta q a", nl), sph.Field("delta q b", nl)
    da[:], db_[:] = a, b
    # wildcard: one policy over both derivatives
    f[:] = f0
    s, ds = sph.State(), sph.StateDerivatives()
    s.enroll(f, sph.IncrementState(wildcard_derivs=True))
    ds.enroll(da)
    ds.enroll(db_)
    s.update(ds, m, 0.0, m)
    wild = f.values.copy()
    # separately: two single-derivative increments
    f[:] = f0
    for d in (da, db_):
        s1, ds1 = sph.State(), sph.StateDerivatives()
        s1.enroll(f, sph.IncrementState())
        ds1.enroll(d)
        s1.update(ds1, m, 0.0, m)
    scale = np.abs(f0).max() + abs(m) * (np.abs(a).max() + np.abs(b).max()) + 1.0
    np.testing.assert_allclose(wild, f.values, rtol=0, atol=4e-16 * scale)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_subclass_overriding_update_is_checked_by_the_state(compiled, monkeypatch):
    """A built-in policy checks its own output; a subclass that overrides ``update`` has not
    said it does, so State snapshots the field, and NaN from it is refused with the field
    as it was."""
    from spheral.state.policies import IncrementState

    class Overwrites(IncrementState):
        def update(self, key, state, derivs, multiplier, t, dt):
            state[key].values[...] = np.nan

    class ChecksItself(Overwrites):
        _checks_finite = True        # the subclass takes the check on (and here lies)

    monkeypatch.setattr(sph.State, "compiled_ops", compiled)
    nl = sph.NodeList("a", n=3, dim=1)
    nl.mass[:] = [1.0, 2.0, 3.0]
    state = sph.State()
    state.enroll(nl.mass, Overwrites())
    with pytest.raises(sph.NonFiniteError, match="mass"):
        state.update(sph.StateDerivatives(), 1.0, 0.0, 1.0)
    assert nl.mass[:].tolist() == [1.0, 2.0, 3.0]
    # a class that declares the flag itself is trusted, as the built-ins are
    state = sph.State()
    state.enroll(nl.mass, ChecksItself())
    state.update(sph.StateDerivatives(), 1.0, 0.0, 1.0)
    assert np.isnan(nl.mass[:]).all()
