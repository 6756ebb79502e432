"""State: the registry of evolving fields and their update policies."""

from .._kernels import _policy_ops as _ops
from .._kernels._registry import enroll_fields, policy_signature
from .._kernels._update import apply_compiled, apply_policies, resolve_order
from ..errors import RegistryKeyError, UnknownDependencyError, ValidationError
from ..field import Field
from ..field_names import KEY_SEPARATOR, WILDCARD
from .base import StateBase
from .policies import UpdatePolicyBase, compiled_kind, raise_nonfinite

__all__ = ["State"]

_WILDCARD_SUFFIX = KEY_SEPARATOR + WILDCARD

# policy class -> its compiled op in State.update (0: its own methods); see compiled_kind
_KINDS = {}

# update orders by policy_signature (registered keys, policy identities), the policies
# alive with them. One is kept: the policies hold their packages and through them a
# problem's fields, so a kept order of an earlier problem (a parameter sweep) would keep
# that problem in memory; two problems stepped in turn resolve their orders every step.
_ORDERS = {}
_ORDERS_KEPT = 1
# id(order) -> (order, its overwritten_keys)
_OVERWRITTEN = {}


class State(StateBase):
    """Registry of state fields plus the policies that update them.

    Constructing a State runs registration: ``package.register_state(db, state)`` for each
    package, in order. The database's connectivity map, if built, is enrolled.

    Parameters
    ----------
    db : DataBase, optional
    packages : iterable of Physics, optional

    Notes
    -----
    Policies are stored as ``policies[field_name][full_key]``. Enrolling a FieldList with a
    policy whose ``clone_per_field()`` is True attaches it under each field's
    ``"name|nodelist"`` key; otherwise one policy is attached under ``"name|*"`` and it
    operates on the whole list.

    :meth:`update` is atomic per policy, not across policies: a built-in policy checks its
    new values before writing, and the target field(s) of any other policy are restored if it
    raises or produces NaN/inf, but policies that already fired in the same call stay applied.
    :meth:`spheral.Integrator.step` restores the whole beginning-of-step state on failure.

    Dependencies name fields. A dependency on a field name that has no policy but is
    registered (e.g. ``"mass"``) is satisfied trivially; a dependency on a name not
    registered in the State at all is an :class:`~spheral.UnknownDependencyError` (almost
    always a misspelt name).

    Examples
    --------
    >>> state = sph.State()
    >>> state.enroll(nodes.position, sph.IncrementState())           # doctest: +SKIP
    >>> state.update(derivs, multiplier=dt, t=0.0, dt=dt)              # doctest: +SKIP
    """

    #: Run the standard policies' arithmetic compiled inside :meth:`update` (the same
    #: lookups, checks and values as their own methods; False calls every policy's method)
    compiled_ops = True

    def __init__(self, db=None, packages=()):
        super().__init__()
        self._policies = {}
        self._time_advance_only = False
        self._policy_version = 0
        self._order_cache = None
        self.db = db
        if db is not None and getattr(db, "connectivity_map", None) is not None:
            self.connectivity_map = db.connectivity_map
        for package in packages:
            package.register_state(db, self)

    def _copy_extra_into(self, new):
        new._policies = {name: dict(d) for name, d in self._policies.items()}

    # -- enrolment ----------------------------------------------------------------------
    def enroll(self, obj, policy=None):
        """Enrol a Field or FieldList (optionally with an update policy), or a keyed object.

        Parameters
        ----------
        obj : Field, FieldList or str
        policy : UpdatePolicyBase or object, optional
            For fields: the update policy. For a string key: the value to enrol.
        """
        if isinstance(obj, str):
            return super().enroll(obj, policy)
        if policy is not None and not isinstance(policy, UpdatePolicyBase):
            raise ValidationError(
                f"State.enroll({StateBase.key(obj)!r}): policy must be an UpdatePolicyBase, "
                f"got {type(policy).__name__}"
            )
        if isinstance(obj, Field):
            key = enroll_fields(self, (obj,), self._node_lists)[0]
            if policy is not None:
                self._add_policy(key, policy)
            return key
        keys = super().enroll(obj)
        if policy is not None:
            if policy.clone_per_field():
                for k in keys:
                    self._add_policy(k, policy)
            else:
                self._add_policy(StateBase.key(obj), policy)
        return keys

    def _enroll_entries(self, fields, policies):
        """Enrol the Fields ``fields`` and attach each ``(key, policy)`` of ``policies``
        (keys of those Fields or their ``"name|*"`` keys): what a sequence of
        :meth:`enroll` calls does, for a package that keeps its registrations (checked
        when they were made)."""
        enroll_fields(self, fields, self._node_lists)
        for key, policy in policies:
            self._add_policy(key, policy)

    def _add_policy(self, key, policy):
        name, sep, _ = key.rpartition(KEY_SEPARATOR)
        self._policies.setdefault(name if sep else key, {})[key] = policy
        self._policy_version += 1

    def add_policy(self, key, policy):
        """Attach ``policy`` to an enrolled key (or a ``name|*`` wildcard key)."""
        name, nl = self.split_key(key)
        if nl != WILDCARD:
            self._require(key)
        if not isinstance(policy, UpdatePolicyBase):
            raise ValidationError(f"add_policy({key!r}): expected an UpdatePolicyBase, got {policy!r}")
        self._add_policy(key, policy)

    def remove_policy(self, key):
        name, _ = self.split_key(key)
        try:
            del self._policies[name][key]
        except KeyError:
            raise RegistryKeyError(f"State has no policy for key {key!r}") from None
        if not self._policies[name]:
            del self._policies[name]
        self._policy_version += 1

    @property
    def policies(self):
        """Mapping field name -> {full key -> policy} (a copy)."""
        return {name: dict(d) for name, d in self._policies.items()}

    def policy(self, key):
        """The policy attached to ``key`` (falling back to the field's wildcard), or None."""
        name, _ = self.split_key(key)
        d = self._policies.get(name, {})
        return d.get(key, d.get(name + _WILDCARD_SUFFIX))

    # -- update -------------------------------------------------------------------------
    @property
    def time_advance_only(self):
        """When True, :meth:`update` calls ``update_as_increment`` (predictor stages)."""
        return self._time_advance_only

    @time_advance_only.setter
    def time_advance_only(self, value):
        self._time_advance_only = bool(value)

    def update_order(self):
        """The (key, policy) pairs in the order :meth:`update` fires them.

        The order outlives the State: it is kept, with its dependency check, for the same
        registered keys and policy objects, which packages that keep their policies
        enrol again every step (the integrators build a new State each step).
        """
        stamp = (self._policy_version, self.version)
        if self._order_cache is None or self._order_cache[0] != stamp:
            sig = policy_signature(self, self._policies)
            order = _ORDERS.get(sig)
            if order is None:
                self._check_dependencies()
                order = resolve_order(self._policies, _WILDCARD_SUFFIX)
                if len(_ORDERS) >= _ORDERS_KEPT:
                    _ORDERS.clear()
                _ORDERS[sig] = order
            self._order_cache = (stamp, order)
        return self._order_cache[1]

    def _check_dependencies(self):
        known = {self.split_key(k)[0] for k in self.sorted_keys()} | set(self._policies)
        problems = []
        for name, d in sorted(self._policies.items()):
            for key, p in sorted(d.items()):
                for dep in p.dependencies:
                    if dep not in known:
                        problems.append(f"  {key!r} ({type(p).__name__}) depends on {dep!r}")
        if problems:
            raise UnknownDependencyError(
                "State.update: policies depend on field names not registered in the State:\n"
                + "\n".join(problems)
                + f"\nregistered field names: {sorted(known)}"
            )

    def update(self, derivs, multiplier, t, dt, dependent_only=False):
        """Fire every policy once, in dependency order.

        Parameters
        ----------
        derivs : StateDerivatives
        multiplier : float
            Time increment the policies apply (e.g. ``dt`` or ``dt/2``).
        t, dt : float
            Current time and step size.
        dependent_only : bool, optional
            Implicit solves: independent policies get ``multiplier = dt = 0``; dependent
            ones update normally.

        Raises
        ------
        CircularDependencyError, UnknownDependencyError, PolicyError, NonFiniteError
        """
        if self.compiled_ops:
            apply_compiled(
                self.update_order(), self, derivs, float(multiplier), float(t), float(dt),
                self._time_advance_only, bool(dependent_only),
                self._snapshot, self._restore, self._check_finite, _KINDS, compiled_kind, Field,
            )
        else:
            apply_policies(
                self.update_order(), self, derivs, float(multiplier), float(t), float(dt),
                self._time_advance_only, bool(dependent_only),
                self._snapshot, self._restore, self._check_finite,
            )

    def overwritten_keys(self):
        """Keys of the Fields whose policy :meth:`update` overwrites every internal value
        without reading it (``policy.overwrites``); the next :meth:`update` (not as
        increment) sets them whatever they hold before."""
        order = self.update_order()
        cached = _OVERWRITTEN.get(id(order))
        if cached is not None and cached[0] is order:
            return cached[1]
        keys = set()
        for key, policy in order:
            if getattr(policy, "overwrites", False) is True:
                keys.update(self.key(f) for f in self._targets(key))
        keys = frozenset(keys)
        # the order is kept for these keys and policies (update_order), and so is this
        if len(_OVERWRITTEN) >= _ORDERS_KEPT:
            _OVERWRITTEN.clear()
        _OVERWRITTEN[id(order)] = (order, keys)
        return keys

    # helpers used around policies that do not check their own output
    def _targets(self, key):
        name, nl = self.split_key(key)
        if nl == WILDCARD:
            return list(self.fields(name))
        v = self._storage.get(key)
        return [v] if isinstance(v, Field) else []

    def _snapshot(self, key):
        return [(f, f.values.copy()) for f in self._targets(key)]

    def _restore(self, key, saved):
        for f, values in saved:
            f.values[...] = values

    def _check_finite(self, key, policy):
        # called by the update loop right after a policy that does not check its own output;
        # the loop restores the snapshot when this raises
        for f in self._targets(key):
            if _ops.first_nonfinite(f.values.reshape(-1)) >= 0:
                raise_nonfinite(key, f, f.values.copy(), f"update by {type(policy).__name__}")
