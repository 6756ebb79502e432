"""Update policies: how State.update changes each registered field.

A policy is attached to a field key when the field is enrolled in a :class:`~spheral.State`.
``State.update`` fires every policy once, in dependency order. The standard family
(Spheral's standard policy families) finds its data in the StateDerivatives by name:

``IncrementState``
    ``f += multiplier * df`` with ``df`` every derivative field on the same node list whose
    name starts with ``"delta " + field name`` (exactly one unless ``wildcard_derivs``).
``PureReplaceState``
    ``f = derivs["new " + key]``.
``ReplaceState``
    Replacement normally; increment (as ``IncrementState``) from ``update_as_increment``.
``IncrementBoundedState``, ``PureReplaceBoundedState``, ``ReplaceBoundedState``
    The same, clamped to ``[min_value, max_value]``.
``MaxReplaceState``
    ``f = max(f, derivs["new " + key])``.

The built-in policies check the new values before writing (no half-updated field, and
NaN/inf is a :class:`~spheral.NonFiniteError` naming field, node list and nodes); the
arithmetic runs in Cython (``spheral._kernels._policy_ops``) on the flat internal values, so
scalar, vector and tensor fields are all handled.
"""

import numbers

import numpy as np

from .._kernels import _policy_ops as _ops
from ..errors import (
    AmbiguousDerivativeError,
    MissingDerivativeError,
    NonFiniteError,
    PolicyError,
    ShapeMismatchError,
    ValidationError,
)
from ..field import Field
from ..field_names import INCREMENT_PREFIX, KEY_SEPARATOR, REPLACE_PREFIX, WILDCARD

__all__ = [
    "UpdatePolicyBase",
    "FieldUpdatePolicy",
    "IncrementState",
    "IncrementBoundedState",
    "PureReplaceState",
    "ReplaceState",
    "PureReplaceBoundedState",
    "ReplaceBoundedState",
    "MaxReplaceState",
    "raise_nonfinite",
]


def _split(key):
    name, sep, nl = key.rpartition(KEY_SEPARATOR)
    return (name, nl) if sep else (key, None)


def _flat(field):
    """Flat writable view of a field's internal values (contiguous by construction)."""
    return field.values.reshape(-1)


def raise_nonfinite(key, field, values=None, what="update"):
    """Raise NonFiniteError naming field, node list and the first bad nodes of ``values``."""
    vals = np.asarray(field.values if values is None else values)
    per_node = vals.reshape(vals.shape[0], -1) if vals.ndim > 1 else vals.reshape(-1, 1)
    bad = np.flatnonzero(~np.isfinite(per_node).all(axis=1))
    raise NonFiniteError(
        f"{what} of {key!r} (field {field.name!r} on node list {field.node_list.name!r}) "
        f"produced NaN/inf at {bad.size} node(s), first indices {bad[:8].tolist()}; "
        "the field was left unchanged"
    )


class UpdatePolicyBase:
    """Base class of update policies.

    Subclass it and implement :meth:`update`. A policy that operates on one Field at a time
    should derive from :class:`FieldUpdatePolicy` instead.

    Parameters
    ----------
    depends_on : iterable of str, optional
        Field names (not full keys) that must be updated before this policy fires.

    Attributes
    ----------
    overwrites : bool
        Class data, False by default: True promises that :meth:`update` sets every
        internal value of the fields it controls without reading their old values
        (replacements, equations of state), so integrators restore only the ghost rows of
        those fields right before a full update. A policy that reads its old value must
        leave it False.

    Notes
    -----
    ``update(key, state, derivs, multiplier, t, dt)`` advances the entry ``key`` of
    ``state``; ``multiplier`` is the time increment to apply (``dt`` for a full step,
    ``dt/2`` for a midpoint predictor...). ``update_as_increment`` is called instead when
    ``state.time_advance_only`` is set (predictors that reuse derivatives): replacement-style
    policies degrade to an increment there. The default calls :meth:`update`.
    """

    #: True when the policy checks finiteness itself before writing (built-ins do); State
    #: then skips its own snapshot-and-check around the call.
    _checks_finite = False

    def __init__(self, depends_on=()):
        if isinstance(depends_on, str):
            depends_on = (depends_on,)
        deps = tuple(depends_on)
        for d in deps:
            if not isinstance(d, str) or not d or KEY_SEPARATOR in d:
                raise ValidationError(
                    f"{type(self).__name__}: dependencies are field names without '|', got {d!r}"
                )
        self._dependencies = deps

    @property
    def dependencies(self):
        """Field names this policy must be updated after."""
        return self._dependencies

    #: True if :meth:`update` writes every internal value of the fields it controls from
    #: other inputs alone, never reading their old values (a replacement, an equation of
    #: state). Integrators then skip restoring those internal values before a full update
    #: (ghost rows are still restored). Leave False if in doubt.
    overwrites = False

    def clone_per_field(self):
        """True: attach to each field of an enrolled FieldList; False: one ``name|*`` policy."""
        return False

    def independent(self):
        """True if the policy's field is an unknown of implicit solves."""
        return False

    def update(self, key, state, derivs, multiplier, t, dt):
        raise NotImplementedError(f"{type(self).__name__} must implement update()")

    def update_as_increment(self, key, state, derivs, multiplier, t, dt):
        return self.update(key, state, derivs, multiplier, t, dt)

    # -- implicit-solve serialisation -----------------------------------------------------
    def _target_fields(self, key, state):
        name, nl = _split(key)
        if nl == WILDCARD:
            return list(state.fields(name))
        return [state[key]]

    def serial_size(self, key, state):
        return sum(f.values.size for f in self._target_fields(key, state))

    def serialize(self, key, state):
        """Flat float64 copy of the internal values this policy controls."""
        parts = [f.values.reshape(-1) for f in self._target_fields(key, state)]
        return np.concatenate(parts) if parts else np.zeros(0)

    def deserialize(self, key, state, vector):
        """Write ``vector`` (from :meth:`serialize`'s layout) into the controlled fields."""
        vector = np.asarray(vector, dtype=np.float64)
        k = 0
        for f in self._target_fields(key, state):
            n = f.values.size
            if k + n > vector.size:
                raise ShapeMismatchError(f"deserialize {key!r}: vector too short ({vector.size})")
            f.values.reshape(-1)[:] = vector[k : k + n]
            k += n
        if k != vector.size:
            raise ShapeMismatchError(f"deserialize {key!r}: vector has {vector.size} entries, expected {k}")

    def serialize_derivatives(self, key, derivs, state):
        """Flat float64 time derivative of the controlled values (implicit residuals)."""
        raise PolicyError(
            f"{type(self).__name__} (key {key!r}) does not provide derivatives for implicit solves"
        )

    def __repr__(self):
        deps = f"depends_on={list(self._dependencies)}" if self._dependencies else ""
        return f"{type(self).__name__}({deps})"


class FieldUpdatePolicy(UpdatePolicyBase):
    """A policy applied to one Field at a time (cloned per field of a FieldList)."""

    def clone_per_field(self):
        return True


def _check_pair(key, field, other, other_key):
    if not isinstance(other, Field):
        raise ShapeMismatchError(
            f"{other_key!r} for {key!r} must be a Field, got {type(other).__name__}"
        )
    if other.node_list is not field.node_list or other.value_shape != field.value_shape:
        raise ShapeMismatchError(
            f"{other_key!r} (shape {other.value_shape}, node list {other.node_list.name!r}) does "
            f"not match state {key!r} (shape {field.value_shape}, node list {field.node_list.name!r})"
        )


class _Bounds:
    """min/max given as a number, a mapping node-list name -> number, or a callable(node_list)."""

    def __init__(self, owner, min_value, max_value):
        self.owner = owner
        self.min_value = min_value
        self.max_value = max_value
        for label, v in (("min_value", min_value), ("max_value", max_value)):
            if not (isinstance(v, numbers.Real) or callable(v) or hasattr(v, "get")):
                raise ValidationError(
                    f"{owner}: {label} must be a number, a mapping node list -> number or a "
                    f"callable(node_list), got {v!r}"
                )
        if isinstance(min_value, numbers.Real) and isinstance(max_value, numbers.Real):
            if min_value > max_value:
                raise ValidationError(f"{owner}: min_value {min_value} exceeds max_value {max_value}")

    @staticmethod
    def _eval(v, nl, default):
        if isinstance(v, numbers.Real):
            return float(v)
        if callable(v):
            return float(v(nl))
        return float(v.get(nl.name, default))

    def get(self, nl):
        return (self._eval(self.min_value, nl, -np.inf), self._eval(self.max_value, nl, np.inf))


class IncrementState(FieldUpdatePolicy):
    """``f(i) += multiplier * df(i)`` from the ``"delta <name>..."`` derivative(s).

    Parameters
    ----------
    depends_on : iterable of str, optional
        Field names that must update first.
    wildcard_derivs : bool, optional
        If True, accumulate every derivative field on the same node list whose name starts
        with ``"delta " + name`` (e.g. ``"delta velocity hydro"`` and
        ``"delta velocity gravity"``), none at all leaving the field as it is (Spheral's
        accumulation over zero matches); if False (default), exactly one must match.

    Raises
    ------
    MissingDerivativeError, AmbiguousDerivativeError, ShapeMismatchError, NonFiniteError
    """

    _checks_finite = True

    def __init__(self, depends_on=(), wildcard_derivs=False):
        super().__init__(depends_on)
        self.wildcard_derivs = bool(wildcard_derivs)

    def independent(self):
        return True

    def derivative_keys(self, key, derivs):
        """Keys of the derivative fields this policy reads for ``key``."""
        name, nl = _split(key)
        suffix = KEY_SEPARATOR + nl
        return [k for k in derivs.keys_with_prefix(INCREMENT_PREFIX + name) if k.endswith(suffix)]

    def _derivative(self, key, field, derivs):
        """The summed derivative values for ``key``, or None: a wildcard policy with no
        matching derivative on the field's node list leaves the field as it is."""
        dkeys = self.derivative_keys(key, derivs)
        if not dkeys and self.wildcard_derivs:
            return None
        if not dkeys:
            raise MissingDerivativeError(
                f"{type(self).__name__} for {key!r}: no derivative field named "
                f"'{INCREMENT_PREFIX}{field.name}...' on node list {field.node_list.name!r} in the "
                "StateDerivatives; the package must enrol one in register_derivatives"
            )
        if len(dkeys) > 1 and not self.wildcard_derivs:
            raise AmbiguousDerivativeError(
                f"{type(self).__name__} for {key!r}: {len(dkeys)} derivative fields match "
                f"({dkeys}) but wildcard_derivs is False; rename them or use wildcard_derivs=True"
            )
        dfs = [derivs[k] for k in dkeys]
        for k, df in zip(dkeys, dfs):
            _check_pair(key, field, df, k)
        if len(dfs) == 1:
            return _flat(dfs[0])
        acc = _flat(dfs[0]).copy()
        for df in dfs[1:]:
            _ops.accumulate(acc, _flat(df))
        return acc

    def _increment(self, key, state, derivs, multiplier):
        f = state[key]
        df = self._derivative(key, f, derivs)
        if df is None:
            return
        flat = _flat(f)
        if _ops.increment(flat, df, multiplier) >= 0:
            raise_nonfinite(key, f, flat + multiplier * df)

    def update(self, key, state, derivs, multiplier, t, dt):
        self._increment(key, state, derivs, multiplier)

    def serialize_derivatives(self, key, derivs, state):
        df = self._derivative(key, state[key], derivs)
        if df is None:
            return np.zeros(_flat(state[key]).shape)
        return np.array(df, dtype=np.float64, copy=True)


class IncrementBoundedState(IncrementState):
    """IncrementState clamped to ``[min_value, max_value]`` (numbers, per-node-list mapping,
    or callables of the node list)."""

    def __init__(self, min_value=-np.inf, max_value=np.inf, depends_on=(), wildcard_derivs=False):
        super().__init__(depends_on, wildcard_derivs)
        self.bounds = _Bounds(type(self).__name__, min_value, max_value)

    def _increment(self, key, state, derivs, multiplier):
        f = state[key]
        df = self._derivative(key, f, derivs)
        lo, hi = self.bounds.get(f.node_list)
        flat = _flat(f)
        if df is None:
            # no rate: the value stays, clamped as every update of this policy clamps it
            df = np.zeros(flat.shape)
        if _ops.increment_bounded(flat, df, multiplier, lo, hi) >= 0:
            raise_nonfinite(key, f, flat + multiplier * df)


class PureReplaceState(FieldUpdatePolicy):
    """``f = derivs["new " + key]``; no increment fallback."""

    _checks_finite = True
    overwrites = True

    def replacement_key(self, key):
        return REPLACE_PREFIX + key

    def implicit_form(self, key, state):
        """No policy during an implicit solve (``ImplicitIntegrator``): the field is held
        at its value of the beginning of the step. A replacement takes its value from the
        last derivative evaluation, which inside a solve is the previous candidate's, so
        the residual would depend on the order the solver tried its candidates; the
        update that closes the step replaces the field from the solution's derivatives."""
        return []

    def _replacement(self, key, field, derivs):
        rkey = self.replacement_key(key)
        if rkey not in derivs:
            raise MissingDerivativeError(
                f"{type(self).__name__} for {key!r}: replacement field {rkey!r} is not in the "
                "StateDerivatives; the package must enrol it in register_derivatives"
            )
        new = derivs[rkey]
        _check_pair(key, field, new, rkey)
        return _flat(new)

    def _replace(self, key, state, derivs):
        f = state[key]
        new = self._replacement(key, f, derivs)
        if _ops.replace(_flat(f), new) >= 0:
            raise_nonfinite(key, f, new.reshape(f.values.shape), "replacement")

    def update(self, key, state, derivs, multiplier, t, dt):
        self._replace(key, state, derivs)


class ReplaceState(PureReplaceState):
    """Replace normally; increment from ``"delta ..."`` derivatives in ``update_as_increment``."""

    def __init__(self, depends_on=(), wildcard_derivs=False):
        super().__init__(depends_on)
        self._increment_policy = IncrementState(depends_on, wildcard_derivs)

    def update_as_increment(self, key, state, derivs, multiplier, t, dt):
        self._increment_policy.update(key, state, derivs, multiplier, t, dt)


class PureReplaceBoundedState(PureReplaceState):
    """Replacement clamped to ``[min_value, max_value]``."""

    def __init__(self, min_value=-np.inf, max_value=np.inf, depends_on=()):
        super().__init__(depends_on)
        self.bounds = _Bounds(type(self).__name__, min_value, max_value)

    def _replace(self, key, state, derivs):
        f = state[key]
        new = self._replacement(key, f, derivs)
        lo, hi = self.bounds.get(f.node_list)
        if _ops.replace_bounded(_flat(f), new, lo, hi) >= 0:
            raise_nonfinite(key, f, new.reshape(f.values.shape), "replacement")


class ReplaceBoundedState(PureReplaceBoundedState):
    """Bounded replacement, with a bounded increment fallback in ``update_as_increment``."""

    def __init__(self, min_value=-np.inf, max_value=np.inf, depends_on=(), wildcard_derivs=False):
        super().__init__(min_value, max_value, depends_on)
        self._increment_policy = IncrementBoundedState(min_value, max_value, depends_on, wildcard_derivs)

    def update_as_increment(self, key, state, derivs, multiplier, t, dt):
        self._increment_policy.update(key, state, derivs, multiplier, t, dt)


class MaxReplaceState(PureReplaceState):
    """``f = max(f, derivs["new " + key])`` elementwise."""

    overwrites = False   # reads the old value

    def _replace(self, key, state, derivs):
        f = state[key]
        new = self._replacement(key, f, derivs)
        if _ops.max_replace(_flat(f), new) >= 0:
            raise_nonfinite(key, f, new.reshape(f.values.shape), "max-replacement")


# -- the compiled ops of State.update (spheral._kernels._update.apply_compiled) -----------------
#: op of each standard class whose arithmetic State.update runs compiled
_COMPILED_KINDS = {}
# what a class must not override outside this module to keep its compiled op
_OP_METHODS = ("update", "update_as_increment", "_increment", "_derivative", "derivative_keys",
               "_replace", "_replacement", "replacement_key", "independent", "clone_per_field",
               "_fused", "_raise", "_method", "_require", "_rate_buffer")
# the modules whose definitions of those the ops reproduce (with the classes they register)
_OP_MODULES = {__name__}

#: ops of spheral._kernels._update for the equation-of-state policies of the hydro
#: packages, which register their classes (register_compiled_op)
OP_EOS_PRESSURE = 8
OP_EOS_SOUND_SPEED = 9
#: and for their compatible-energy policy (one node list without conduction)
OP_COMPATIBLE_ENERGY = 10


def register_compiled_op(cls, op):
    """Give policy class ``cls`` the compiled op ``op`` of ``State.update`` (for the
    built-in packages' policies, defined outside this module; subclasses are held to the
    same rule as the standard family's, see :func:`compiled_kind`)."""
    if not _COMPILED_KINDS:
        _init_kinds()
    _COMPILED_KINDS[cls] = int(op)
    _OP_MODULES.add(cls.__module__)


def _init_kinds():
    _COMPILED_KINDS.update({
        IncrementState: 1, IncrementBoundedState: 2, PureReplaceState: 3, ReplaceState: 4,
        PureReplaceBoundedState: 5, ReplaceBoundedState: 6, MaxReplaceState: 7})


def compiled_kind(cls):
    """The compiled op of policy class ``cls`` (0: it runs its own methods).

    A class gets the op of the nearest standard class it derives from when none of the
    methods that op reproduces (:data:`_OP_METHODS`) is overridden outside this module:
    a subclass that overrides ``update`` (the damping plugin's ``DampedIncrementState``)
    keeps running its own code, and so does a policy object given its own ``update`` or
    ``update_as_increment``. State caches the op per class at first use: a method
    replaced on a class after that is not seen (``State.compiled_ops = False`` calls every
    policy's methods, for instrumentation).
    """
    if not _COMPILED_KINDS:
        _init_kinds()
    base = next((c for c in cls.__mro__ if c in _COMPILED_KINDS), None)
    if base is None:
        return 0
    for name in _OP_METHODS:
        owner = next((c for c in cls.__mro__ if name in c.__dict__), None)
        if owner is None:
            continue
        # the class that holds it, and the function itself (a method replaced on a
        # standard class from elsewhere is not the standard arithmetic either)
        fn = owner.__dict__[name]
        fn_module = getattr(fn, "__module__", owner.__module__)
        if owner.__module__ not in _OP_MODULES or (
                callable(fn) and fn_module not in _OP_MODULES):
            return 0
    return _COMPILED_KINDS[base]
