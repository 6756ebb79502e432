"""Field and FieldList: per-node values owned by a node list.

A :class:`Field` stores float64 values for every node of one node list, internal nodes
first and ghost nodes after them, in one C-contiguous array of shape
``(n_internal + n_ghost, *value_shape)``. Indexing a field, or ``np.asarray(field)``,
addresses the internal nodes through a view (never a copy); ``field.all_values`` includes
the ghosts. When the node list changes its ghost count, every field on it is resized in
place (internal values kept), so views taken before such a change must not be reused.

Zero on demand: a field whose ``zero_on_demand`` is True (packages set it on derivative
fields their evaluation overwrites) is not filled by :meth:`Field.zero`; it is marked, and
zeroed at its next access through the field (``values``, ``all_values``, indexing,
``np.asarray``, ``clone``...) -- unless a writer claims it first with
:meth:`Field.overwrite`, which skips the fill. Readers through the field therefore always
see zeros after ``zero()``; a bare numpy view taken before ``zero()`` does not.
"""

import weakref

import numpy as np

from .errors import FieldError

__all__ = ["Field", "FieldList"]


def _check_name(name, what="field"):
    if not isinstance(name, str) or not name:
        raise FieldError(f"{what} name must be a non-empty string, got {name!r}")
    if "|" in name:
        raise FieldError(
            f"{what} name {name!r} contains '|', which separates field and node-list names "
            "in registry keys; choose a name without it"
        )
    return name


class Field:
    """Values of one quantity on every node of one node list.

    Parameters
    ----------
    name : str
        Field name, e.g. ``"mass density"`` (see :class:`spheral.HydroFieldNames`).
    node_list : NodeList
        Owner of the nodes; the field follows its internal and ghost counts.
    shape : tuple of int, optional
        Shape of the value at one node: ``()`` scalar, ``(dim,)`` vector,
        ``(dim, dim)`` tensor. Default ``()``.
    fill : float, optional
        Initial value of every entry. Default 0.

    Examples
    --------
    >>> import spheral as sph
    >>> nodes = sph.NodeList("a", n=4, dim=2)
    >>> f = sph.Field("pressure", nodes)
    >>> f[:] = 1.0
    >>> f.values.shape, f.all_values.shape
    ((4,), (4,))
    """

    __slots__ = ("_name", "_node_list", "_shape", "_data", "_buffer", "_zero_pending",
                 "zero_on_demand", "__weakref__")

    def __init__(self, name, node_list, shape=(), fill=0.0):
        from .nodes import NodeList

        _check_name(name)
        if not isinstance(node_list, NodeList):
            raise FieldError(
                f"field {name!r}: node_list must be a NodeList, got {type(node_list).__name__}"
            )
        try:
            shape = tuple(int(s) for s in (shape if np.iterable(shape) else (shape,)))
        except (TypeError, ValueError):
            raise FieldError(f"field {name!r}: shape must be a tuple of ints, got {shape!r}") from None
        if any(s <= 0 for s in shape):
            raise FieldError(f"field {name!r}: shape entries must be positive, got {shape!r}")
        self._name = name
        self._node_list = node_list
        self._shape = shape
        self._buffer = np.full((node_list.num_nodes,) + shape, fill, dtype=np.float64)
        self._data = self._buffer
        self._zero_pending = False
        #: When True, :meth:`zero` defers the fill to the next access (module docstring).
        self.zero_on_demand = False
        node_list._attach(self)

    # -- identity -----------------------------------------------------------------------
    @property
    def name(self):
        """Field name (without node-list qualifier)."""
        return self._name

    @property
    def node_list(self):
        """The NodeList this field lives on."""
        return self._node_list

    @property
    def value_shape(self):
        """Shape of the value at one node (``()``, ``(dim,)`` or ``(dim, dim)``)."""
        return self._shape

    @property
    def value_size(self):
        """Number of float64 entries per node."""
        return int(np.prod(self._shape, dtype=np.int64))

    # -- values -------------------------------------------------------------------------
    def _zeroed(self):
        # the fill a deferred zero() left for the first access
        self._data.fill(0.0)
        self._zero_pending = False

    @property
    def values(self):
        """View of the internal-node values, shape ``(n_internal, *value_shape)``."""
        if self._zero_pending:
            self._zeroed()
        return self._data[: self._node_list.n_internal]

    @values.setter
    def values(self, v):
        if self._zero_pending:
            self._zeroed()
        self._data[: self._node_list.n_internal] = v

    @property
    def all_values(self):
        """View of internal then ghost values, shape ``(n_internal + n_ghost, *value_shape)``."""
        if self._zero_pending:
            self._zeroed()
        return self._data

    @all_values.setter
    def all_values(self, v):
        self._zero_pending = False
        self._data[...] = v

    @property
    def ghost_values(self):
        """View of the ghost-node values."""
        if self._zero_pending:
            self._zeroed()
        return self._data[self._node_list.n_internal :]

    def overwrite(self):
        """``all_values`` for a writer that sets every entry it relies on, without a pending zero.

        A deferred :meth:`zero` is dropped instead of filled: entries the caller does not
        write keep whatever they held. Packages use it on their own derivative fields
        whose evaluation writes every value (``zero_on_demand``).

        Returns
        -------
        ndarray, shape ``(n_internal + n_ghost, *value_shape)``
        """
        self._zero_pending = False
        return self._data

    @property
    def zero_pending(self):
        """True while a deferred :meth:`zero` has not been applied (``zero_on_demand``)."""
        return self._zero_pending

    def __getitem__(self, index):
        if self._zero_pending:
            self._zeroed()
        return self._data[: self._node_list.n_internal][index]

    def __setitem__(self, index, value):
        if self._zero_pending:
            self._zeroed()
        self._data[: self._node_list.n_internal][index] = value

    def __array__(self, dtype=None, copy=None):
        if self._zero_pending:
            self._zeroed()
        v = self._data[: self._node_list.n_internal]
        if copy:
            v = v.copy()
        return v if dtype is None else v.astype(dtype, copy=False)

    def __len__(self):
        return self._node_list.n_internal

    def __iter__(self):
        return iter(self.values)

    # -- copies -------------------------------------------------------------------------
    def clone(self, name=None):
        """Return an owned copy (internal and ghost values) on the same node list."""
        new = Field.__new__(Field)
        new._name = self._name if name is None else _check_name(name)
        new._node_list = self._node_list
        new._shape = self._shape
        new._buffer = new._data = self.all_values.copy()
        new._zero_pending = False
        new.zero_on_demand = self.zero_on_demand
        self._node_list._attach(new)
        return new

    def assign(self, other):
        """Copy the values (internal and ghost) of ``other`` into this field."""
        src = other.all_values if isinstance(other, Field) else np.asarray(other, dtype=np.float64)
        if src.shape != self._data.shape:
            raise FieldError(
                f"cannot assign to field {self._name!r} on node list {self._node_list.name!r}: "
                f"shape {self._data.shape} expected, got {src.shape}"
            )
        self._zero_pending = False
        np.copyto(self._data, src)

    def zero(self):
        """Set every value (internal and ghost) to 0.

        With ``zero_on_demand`` the fill is deferred to the next access through the field,
        and skipped if a writer claims the field with :meth:`overwrite` first.
        """
        if self.zero_on_demand:
            self._zero_pending = True
        else:
            self._data.fill(0.0)

    # -- sizing (called by the node list) -------------------------------------------------
    def _resize(self, n_internal_old, n_internal_new, n_total_new):
        n_old = self._data.shape[0]
        if n_old == n_total_new and n_internal_old == n_internal_new:
            return
        if n_internal_old == n_internal_new:
            # ghost count changed: internal values and the leading existing ghosts survive,
            # so a boundary can append its ghosts after an earlier boundary's. Ghosts are
            # re-created every cycle, so the buffer keeps spare rows and growing within them
            # costs no copy; new ghost rows start at 0.
            if n_total_new > self._buffer.shape[0]:
                capacity = max(n_total_new, n_old + n_old // 2)
                buffer = np.empty((capacity,) + self._shape, dtype=np.float64)
                buffer[:n_old] = self._data
                self._buffer = buffer
            self._data = self._buffer[:n_total_new]
            if n_total_new > n_old:
                self._data[n_old:] = 0.0
            return
        k = min(n_internal_old, n_internal_new)
        new = np.zeros((n_total_new,) + self._shape, dtype=np.float64)
        new[:k] = self._data[:k]
        self._buffer = self._data = new

    def __repr__(self):
        nl = self._node_list
        return (
            f"Field({self._name!r}, node_list={nl.name!r}, shape={self._shape}, "
            f"n_internal={nl.n_internal}, n_ghost={nl.n_ghost})"
        )


class FieldList:
    """An ordered collection of same-named fields, one per node list.

    Parameters
    ----------
    fields : iterable of Field
        Fields on distinct node lists, kept in the given order (normally the DataBase's
        node-list order). They usually share a name; :attr:`name` is the first one's.

    Examples
    --------
    >>> fl = sph.FieldList([gas.mass, dust.mass])       # doctest: +SKIP
    >>> [f.node_list.name for f in fl]                   # doctest: +SKIP
    ['gas', 'dust']
    """

    __slots__ = ("_fields",)

    def __init__(self, fields=()):
        fields = list(fields)
        seen = set()
        for f in fields:
            if not isinstance(f, Field):
                raise FieldError(f"FieldList takes Field objects, got {type(f).__name__}")
            if id(f.node_list) in seen:
                raise FieldError(
                    f"FieldList: two fields on node list {f.node_list.name!r}; "
                    "a FieldList holds at most one field per node list"
                )
            seen.add(id(f.node_list))
        self._fields = fields

    @property
    def name(self):
        """Name of the first field (``None`` for an empty list)."""
        return self._fields[0].name if self._fields else None

    @property
    def fields(self):
        return tuple(self._fields)

    @property
    def node_lists(self):
        return tuple(f.node_list for f in self._fields)

    def append(self, field):
        FieldList(self._fields + [field])  # validates
        self._fields.append(field)

    def __iter__(self):
        return iter(self._fields)

    def __len__(self):
        return len(self._fields)

    def __getitem__(self, index):
        """Field by position, node list, or node-list name."""
        if isinstance(index, (int, np.integer)):
            return self._fields[index]
        for f in self._fields:
            if f.node_list is index or f.node_list.name == index:
                return f
        raise FieldError(
            f"FieldList {self.name!r} has no field on node list {getattr(index, 'name', index)!r}; "
            f"it has {[f.node_list.name for f in self._fields]}"
        )

    def clone(self):
        return FieldList(f.clone() for f in self._fields)

    def assign(self, other):
        for a, b in zip(self._fields, other, strict=True):
            a.assign(b)

    def zero(self):
        for f in self._fields:
            f.zero()

    def __repr__(self):
        return f"FieldList({self.name!r}, node_lists={[nl.name for nl in self.node_lists]})"
