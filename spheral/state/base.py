"""StateBase: the typed registry shared by State and StateDerivatives.

Entries are keyed by strings. Fields use ``"<field name>|<node list name>"``
(:meth:`StateBase.key`); a FieldList's policy key is ``"<field name>|*"``. Other objects
(scalars, arrays, lists, arbitrary objects) are enrolled under a key of the caller's choice.

The copy-like operations, with Spheral's semantics of reference versus
copy:

``copy()`` / ``copy.copy(state)``
    A new registry referring to the *same* objects (cheap; a second handle).
``assign(other)``
    Copy values from ``other``'s objects into this registry's objects, in place.
``copy_state()``
    Replace every entry by an owned clone, turning the registry into a snapshot that no
    longer tracks the live fields. Trial-state restore needs it::

        state0 = state.copy()
        state0.copy_state()     # now owns a snapshot
        ...                      # trial updates of state
        state.assign(state0)     # restore values into the durable fields

``copy_state_from(other)``
    The same owned snapshot as ``other.copy(); copy_state()``, taken into a registry that
    is already a snapshot: the storage it owns is refilled in place (``np.copyto``), so an
    integrator that snapshots every step allocates nothing once the shapes have settled.
``copy_changes_from(other, base, names)``
    A read-only snapshot of ``other`` that owns copies of the fields named in ``names``
    only and shares ``base``'s entries for the rest (an integrator's restore point when
    the packages declared what their hooks write, ``Physics.hook_writes``).
``assign(other, ghosts_only=keys)``
    As ``assign``, copying only the ghost rows of the Fields under ``keys`` (their
    internal values are about to be overwritten, ``UpdatePolicyBase.overwrites``).
"""

import copy as _copy
import difflib
import numbers

import numpy as np

from .._kernels._registry import Registry, assign_entries, enroll_fields, snapshot_entries
from ..errors import FieldError, RegistryKeyError, ValidationError
from ..field import Field, FieldList
from ..field_names import KEY_SEPARATOR, WILDCARD

__all__ = ["StateBase"]

_WILDCARD_SUFFIX = KEY_SEPARATOR + WILDCARD


class StateBase(Registry):
    """Registry of fields and other objects keyed by ``"name|nodelist"`` strings.

    Attributes
    ----------
    connectivity_map : ConnectivityMap or None
        The connectivity enrolled with this registry (copied by reference).
    mesh : object or None
        An enrolled mesh (copied by value in :meth:`assign`).
    """

    def __init__(self):
        self._node_lists = {}
        self.connectivity_map = None
        self.mesh = None
        # key -> the entry this registry cloned itself (copy_state): storage it may refill
        self._owned = {}

    # -- keys -------------------------------------------------------------------------
    @staticmethod
    def key(obj):
        """Registry key of a Field (``"name|nodelist"``) or FieldList (``"name|*"``)."""
        if isinstance(obj, Field):
            return obj.name + KEY_SEPARATOR + obj.node_list.name
        if isinstance(obj, FieldList):
            if obj.name is None:
                raise FieldError("cannot build a key for an empty FieldList")
            return obj.name + _WILDCARD_SUFFIX
        raise ValidationError(
            f"StateBase.key takes a Field or FieldList, got {type(obj).__name__}"
        )

    @staticmethod
    def split_key(key):
        """``"name|nodelist"`` -> ``("name", "nodelist")``; a key without ``|`` -> ``(key, None)``."""
        name, sep, nl = key.rpartition(KEY_SEPARATOR)
        if not sep:
            return key, None
        return name, nl

    # -- enrolment ----------------------------------------------------------------------
    def enroll(self, obj, value=None):
        """Enrol a Field, every Field of a FieldList, or ``value`` under the string key ``obj``.

        Parameters
        ----------
        obj : Field, FieldList or str
            The field(s) to enrol by reference, or the key for a non-field entry.
        value : object, optional
            With a string key: the entry (float, int, numpy array, list, or any object).

        Returns
        -------
        str or list of str
            The key(s) enrolled.
        """
        if isinstance(obj, Field):
            return enroll_fields(self, (obj,), self._node_lists)[0]
        if isinstance(obj, FieldList):
            return enroll_fields(self, obj._fields, self._node_lists)
        if isinstance(obj, str):
            if not obj:
                raise ValidationError("StateBase.enroll: key must be a non-empty string")
            if isinstance(value, (Field, FieldList)):
                raise ValidationError(
                    f"StateBase.enroll({obj!r}, ...): enrol fields without a key; "
                    "their key is derived from field and node-list names"
                )
            self._set(obj, value)
            return obj
        raise ValidationError(
            f"StateBase.enroll takes a Field, a FieldList or a string key, got {type(obj).__name__}"
        )

    def _enroll_all(self, fields):
        """Enrol every Field of the sequence ``fields`` (no checks: the caller's own
        Fields); return their keys."""
        return enroll_fields(self, fields, self._node_lists)

    def remove(self, key):
        """Remove the entry ``key``."""
        self._require(key)
        self._remove(key)

    # -- lookup -------------------------------------------------------------------------
    def _require(self, key):
        if key not in self._storage:
            close = difflib.get_close_matches(key, self.sorted_keys(), n=3)
            hint = f"; did you mean {close}?" if close else ""
            raise RegistryKeyError(
                f"{type(self).__name__} has no entry {key!r}{hint} "
                f"({len(self._storage)} keys registered)"
            )

    def __getitem__(self, key):
        try:
            return self._storage[key]
        except KeyError:
            self._require(key)
        except TypeError:
            raise RegistryKeyError(f"registry keys are strings, got {key!r}") from None

    def get(self, key, default=None):
        return self._storage.get(key, default)

    def registered(self, obj):
        """True if the key, Field (by key) or FieldList (every field) is registered."""
        if isinstance(obj, Field):
            return self.key(obj) in self._storage
        if isinstance(obj, FieldList):
            return len(obj) > 0 and all(self.key(f) in self._storage for f in obj)
        return obj in self._storage

    def keys(self):
        """All registered keys, sorted."""
        return self.sorted_keys()

    def items(self):
        return [(k, self._storage[k]) for k in self.sorted_keys()]

    def __iter__(self):
        return iter(self.sorted_keys())

    def field_names(self):
        """Set of field names that have at least one registered Field."""
        return {self.split_key(k)[0] for k, v in self._storage.items() if isinstance(v, Field)}

    def fields(self, name):
        """FieldList of every registered Field named ``name``, in node-list enrolment order.

        Found by ordered-prefix lookup on ``name + "|"``.
        """
        found = [self._storage[k] for k in self.keys_with_prefix(name + KEY_SEPARATOR)]
        found = [f for f in found if isinstance(f, Field) and f.name == name]
        order = {nl: i for i, nl in enumerate(self._node_lists)}
        found.sort(key=lambda f: order.get(f.node_list.name, len(order)))
        return FieldList(found)

    def field(self, name, node_list):
        """The Field ``name`` on ``node_list`` (object or name)."""
        nl = node_list if isinstance(node_list, str) else node_list.name
        return self[name + KEY_SEPARATOR + nl]

    def all_fields(self):
        """Every registered Field, in key order."""
        return [v for k, v in self.items() if isinstance(v, Field)]

    @property
    def node_lists(self):
        """Node lists represented by registered fields, in enrolment order."""
        return tuple(self._node_lists.values())

    # -- copies -------------------------------------------------------------------------
    def copy(self):
        """Reference copy: a new registry pointing at the same objects."""
        new = type(self).__new__(type(self))
        new._copy_storage_from(self)
        new.__dict__.update(self.__dict__)
        new._node_lists = dict(self._node_lists)
        new._owned = {}
        self._copy_extra_into(new)
        return new

    def _copy_extra_into(self, new):
        """Hook for subclasses to copy their own containers (shallowly)."""

    __copy__ = copy

    def __deepcopy__(self, memo):
        new = self.copy()
        new.copy_state()
        return new

    def copy_state(self):
        """Replace every entry by an owned clone (fields cloned, arrays and lists copied).

        Objects with a ``clone()`` or ``copy()`` method are copied through it; other objects
        (and immutable scalars) stay as they are. The connectivity map stays shared.
        """
        owned = {}
        for key, v in list(self._storage.items()):
            c = _clone_entry(v)
            self._replace(key, c)
            if c is not v:
                owned[key] = c
        self._owned = owned
        if self.mesh is not None:
            self.mesh = _clone_entry(self.mesh)
        return self

    def copy_state_from(self, source):
        """Become an owned snapshot of ``source``, reusing the storage this registry owns.

        The result is what ``source.copy()`` followed by ``copy_state()`` gives (same keys,
        attributes, policies, connectivity; every entry an owned copy of ``source``'s), but
        an entry this registry cloned itself in an earlier :meth:`copy_state` or
        ``copy_state_from`` is refilled in place when it still fits: a Field on the same
        node list with the same shape (ghosts included), an array of the same shape and
        dtype, or an object of the same type with ``clone`` and ``assign``. Any other entry
        is cloned. Entries this registry only refers to (a reference copy's) are never
        written.

        Parameters
        ----------
        source : StateBase
            The registry to snapshot (normally the live State of the same integrator).

        Returns
        -------
        StateBase
            ``self``.

        Raises
        ------
        ValidationError
            If ``source`` is not a registry of the same class.
        """
        if type(source) is not type(self):
            raise ValidationError(
                f"{type(self).__name__}.copy_state_from takes a {type(self).__name__}, "
                f"got {type(source).__name__}")
        return self._snapshot_of(source, None, ())

    def copy_changes_from(self, source, base, names):
        """Become a snapshot of ``source`` that shares ``base``'s copies of unchanged fields.

        Like :meth:`copy_state_from`, except that a Field entry whose field name is not in
        ``names`` refers to ``base``'s entry under the same key instead of being copied: the
        caller guarantees that such fields hold the same values in ``source`` and ``base``
        (an integrator's beginning-of-step snapshot, when the packages have declared every
        field their hooks write since). Fields named in ``names``, fields ``base`` lacks or
        holds with another shape, and every entry that is not a Field are owned copies of
        ``source``'s, refilled in place where this registry owns a fitting one.

        The result is meant to be read (``state.assign(snapshot)``): writing a shared entry
        writes ``base``.

        Parameters
        ----------
        source : StateBase
            The registry to snapshot.
        base : StateBase
            An owned snapshot of the same class with the values of the unnamed fields.
        names : collection of str
            Field names whose values may differ between ``source`` and ``base``.

        Returns
        -------
        StateBase
            ``self``.

        Raises
        ------
        ValidationError
            If ``source`` or ``base`` is not a registry of this class.
        """
        for other, what in ((source, "source"), (base, "base")):
            if type(other) is not type(self):
                raise ValidationError(
                    f"{type(self).__name__}.copy_changes_from takes a {type(self).__name__} "
                    f"{what}, got {type(other).__name__}")
        return self._snapshot_of(source, base, frozenset(names))

    def _snapshot_of(self, source, base, names):
        # copy_state_from (base None) and copy_changes_from: become a snapshot of source,
        # refilling owned entries in place; with a base, Fields not named in names are
        # base's entries
        previous = self._owned
        self._copy_storage_from(source)
        self.__dict__.update(source.__dict__)
        self._node_lists = dict(source._node_lists)
        source._copy_extra_into(self)
        theirs = base._storage if base is not None else None
        # Fields and arrays that can share base's entry or refill an owned one: one
        # compiled pass (spheral._kernels._registry); the rest as below
        owned, left = snapshot_entries(self, previous, theirs, names, Field, np.ndarray)
        storage = self._storage
        for key in left:
            v = storage[key]
            if theirs is not None and isinstance(v, Field) and v.name not in names:
                b = theirs.get(key)
                if (isinstance(b, Field) and b is not v and b.node_list is v.node_list
                        and b.all_values.shape == v.all_values.shape):
                    self._replace(key, b)
                    continue
            mine = previous.get(key)
            if mine is None or mine is v or not _refill(mine, v):
                mine = _clone_entry(v)
            self._replace(key, mine)
            if mine is not v:
                owned[key] = mine
        self._owned = owned
        if self.mesh is not None:
            self.mesh = _clone_entry(self.mesh)
        return self

    def assign(self, other, ghosts_only=()):
        """Copy the values of ``other``'s entries into this registry's entries, in place.

        Parameters
        ----------
        other : StateBase
            The source (a snapshot of this registry, normally).
        ghosts_only : collection of str, optional
            Keys of Field entries of which only the ghost rows are copied; their internal
            values are left as they are (an integrator's restore before an update that
            overwrites them).

        Raises
        ------
        RegistryKeyError
            If ``other`` lacks a key of this registry.
        FieldError
            If a field's shape (including ghost count) differs.
        """
        if not isinstance(other, StateBase):
            raise ValidationError(f"assign takes a State or StateDerivatives, got {type(other).__name__}")
        theirs = other._storage
        missing = [k for k in self._storage if k not in theirs]
        if missing:
            raise RegistryKeyError(
                f"{type(self).__name__}.assign: the source lacks keys {sorted(missing)[:10]}"
            )
        # the Fields in one compiled pass (spheral._kernels._registry); the rest as below
        for key in assign_entries(self, theirs, ghosts_only, Field):
            mine = self._storage[key]
            src = theirs[key]
            if mine is src:
                continue
            if isinstance(mine, Field):
                if (key in ghosts_only and isinstance(src, Field) and not mine.zero_pending
                        and src.all_values.shape == mine.all_values.shape):
                    mine.ghost_values[...] = src.ghost_values
                else:
                    mine.assign(src)
            elif isinstance(mine, np.ndarray):
                if mine.shape != np.shape(src):
                    raise FieldError(
                        f"assign: entry {key!r} has shape {mine.shape}, source {np.shape(src)}"
                    )
                np.copyto(mine, src)
            elif isinstance(mine, list):
                mine[:] = _copy.deepcopy(src)
            elif isinstance(mine, (dict, set)):
                mine.clear()
                mine.update(_copy.deepcopy(src))
            elif hasattr(mine, "assign") and not isinstance(mine, numbers.Number):
                mine.assign(src)
            else:
                self._replace(key, src)
        self.connectivity_map = other.connectivity_map
        if other.mesh is not None:
            self.mesh = _clone_entry(other.mesh)
        return self

    def __repr__(self):
        return f"{type(self).__name__}({len(self._storage)} entries)"


def _refill(mine, src):
    """Copy ``src`` into the owned entry ``mine`` in place if it fits; True if it did."""
    if isinstance(mine, Field):
        if (type(src) is not Field or src.node_list is not mine.node_list
                or src.value_shape != mine.value_shape
                or src.all_values.shape != mine.all_values.shape):
            return False
        mine.assign(src)
        mine.zero_on_demand = src.zero_on_demand
        return True
    if isinstance(mine, np.ndarray):
        if (type(src) is not np.ndarray or src.shape != mine.shape or src.dtype != mine.dtype
                or not mine.flags.writeable):
            return False
        np.copyto(mine, src)
        return True
    if (type(src) is type(mine) and not isinstance(mine, (numbers.Number, str, bytes, tuple,
                                                          list, dict, set, frozenset))
            and callable(getattr(mine, "clone", None)) and callable(getattr(mine, "assign", None))):
        mine.assign(src)
        return True
    return False


def _clone_entry(v):
    if isinstance(v, Field):
        return v.clone()
    if isinstance(v, np.ndarray):
        return v.copy()
    if isinstance(v, (numbers.Number, str, bytes, tuple, frozenset, type(None))):
        return v
    if isinstance(v, (list, dict, set)):
        return _copy.deepcopy(v)
    if hasattr(v, "clone"):
        return v.clone()
    if hasattr(v, "copy"):
        return v.copy()
    return v
