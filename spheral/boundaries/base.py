"""Boundary base class: control, ghost and violation nodes per node list.

A boundary condition works through three sets of node indices on every node list:

* **control nodes**: existing nodes (internal, or ghosts of earlier boundaries) whose
  images the boundary needs;
* **ghost nodes**: those images, appended after every node already on the node list; ghost
  ``g[k]`` carries the mapped values of control ``c[k]``;
* **violation nodes**: internal nodes on the wrong side of the boundary, put back by
  :meth:`Boundary.set_violation_nodes` and :meth:`Boundary.enforce_boundary`.

The integrator drives a list of boundaries (Spheral's ``Integrator::setGhostNodes``):
set every node list's ghost count to 0; for each boundary in order ``set_ghost_nodes(db)``
(which also positions the new ghosts), so that a later boundary can image the ghosts of an
earlier one (corners and edges chain that way); then ``set_violation_nodes(db)``. When
fields change: for each boundary in order ``update_ghost_nodes(db)`` and
``apply_ghost_boundary(field)`` for every field, then ``finalize_ghost_boundary()``; after
updates ``enforce_boundary(state)``. :func:`cull_ghost_nodes` drops ghosts that no internal
node sees.

Field values are mapped by their value shape: a value whose every axis has length ``dim``
is transformed by the boundary's linear operator on each axis (``v -> R v``,
``T -> R T R^T``, ...); scalars and other shapes are copied; positions are mapped by the
boundary's affine map.
"""

import numpy as np

from .._kernels import _support
from ..errors import BoundaryError
from ..field import Field, FieldList
from ..field_names import HydroFieldNames as HFN, KEY_SEPARATOR

__all__ = ["Boundary", "cull_ghost_nodes", "support_radius", "GHOST_EPOCH"]

#: Counts changes of any boundary's node sets (ghost creation, culling, reset): a compiled
#: ghost plan built at one count is stale at another (``spheral.boundaries._plan``).
GHOST_EPOCH = [0]


def domain_boundary(db):
    """The DataBase's :class:`~spheral.boundaries.DistributedBoundary` when
    :func:`spheral.parallel.distribute` has divided it over more than one rank, else None."""
    return db.__dict__.get("_domain_boundary")


def _set_domain_boundary(db, boundary):
    db.__dict__["_domain_boundary"] = boundary
    db.__dict__["_division_epoch"] = division_epoch(db) + 1


def division_epoch(db):
    """Counts the divisions of ``db`` between MPI ranks (0 before the first): data kept in
    node order from another epoch belongs to other nodes."""
    return db.__dict__.get("_division_epoch", 0)


def _max_op():
    from mpi4py import MPI
    return MPI.MAX


def support_radius(H, kernel_extent):
    """Radius of the sphere containing every point a node's kernel reaches.

    Parameters
    ----------
    H : ndarray, shape (n, dim, dim)
        Inverse smoothing tensors.
    kernel_extent : float
        Kernel support in units of h.

    Returns
    -------
    ndarray, shape (n,)
        :math:`R_i = \\eta / \\sigma_{min}(H_i)`, so :math:`|H_i r| \\le \\eta` implies
        :math:`|r| \\le R_i` (for isotropic :math:`H = I/h`, :math:`R = \\eta h`).
    """
    H = np.asarray(H, dtype=np.float64)
    n, dim = H.shape[0], H.shape[1]
    if n == 0:
        return np.zeros(0)
    # isotropic rows, H = d I with d finite: R = extent / |d|, in one compiled pass that
    # flags the other rows, whose smallest singular value comes from an SVD
    R = np.empty(n)
    aniso = np.empty(n, dtype=np.uint8)
    Hf = np.ascontiguousarray(H.reshape(n, dim * dim))
    if _support.isotropic_radii(Hf, float(kernel_extent), R, aniso):
        rows = aniso.view(bool)
        with np.errstate(divide="ignore"):
            R[rows] = kernel_extent / np.linalg.svd(H[rows], compute_uv=False)[:, -1]
    return R


class _NodeSets:
    """Node index sets of one boundary on one node list, with what applying them needs.

    ``target`` addresses the ghosts in one step: a slice when they are consecutive (as
    appended by :meth:`Boundary.set_ghost_nodes`), else the index array. ``lo``/``hi``
    bound the ghost indices, so checking that they still fit the node list costs nothing.
    """

    __slots__ = ("node_list", "control", "ghost", "violation", "extra", "target", "lo", "hi",
                 "geometry", "found_on")

    def __init__(self, node_list):
        self.node_list = node_list
        self.geometry = None
        self.violation = np.empty(0, dtype=np.int64)
        self.found_on = None   # the position Field the violation nodes were found on
        self.extra = {}   # per-ghost arrays a subclass needs (filtered with the ghosts)
        self.set_ghosts(np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))

    def replace_ghosts(self, control, ghost, extra, geometry=None):
        """:meth:`set_ghosts` and the per-ghost arrays ``extra``, unless they and the
        boundary's ``geometry`` (:meth:`Boundary._geometry_key`, which the compiled plan
        bakes in) equal what is set: then nothing changes, the ghost epoch included, and
        plans built on these sets stay current (a boundary makes its ghosts again every
        step, and they are mostly the same)."""
        same_geometry = geometry == self.geometry
        self.geometry = geometry
        # equal bytes (of equal dtypes and shapes): the same sets (a 0.0 against a -0.0 in
        # an extra array only makes the plans anew)
        if (same_geometry and _same(control, self.control) and _same(ghost, self.ghost)
                and extra.keys() == self.extra.keys()
                and all(_same(v, self.extra[k]) for k, v in extra.items())):
            return False
        self.set_ghosts(control, ghost)
        self.extra = extra
        return True

    def set_ghosts(self, control, ghost):
        """Set control and ghost indices (int64, equal length) and the derived addressing."""
        GHOST_EPOCH[0] += 1
        self.control = control
        self.ghost = ghost
        n = ghost.size
        if n == 0:
            self.target, self.lo, self.hi = None, 0, -1
            return
        self.lo, self.hi = int(ghost.min()), int(ghost.max())
        first = int(ghost[0])
        if self.hi - self.lo + 1 == n and first == self.lo and (
                n == 1 or bool(np.all(np.diff(ghost) == 1))):
            self.target = slice(first, first + n)
        else:
            self.target = ghost


def _same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _key_of(*arrays):
    """An equality-comparable value of some arrays (None entries allowed)."""
    return tuple(None if a is None else (np.asarray(a).shape, np.asarray(a).tobytes())
                 for a in arrays)


def _readonly(a):
    v = a.view()
    v.flags.writeable = False
    return v


def _append_ghosts(nl, count):
    """Add ``count`` ghosts after every node on ``nl``; return the first new index.

    ``NodeList.set_ghost_count`` keeps the values of the ghosts already present when the
    count grows, so earlier boundaries' ghosts keep their values and can be imaged in turn.
    """
    first = nl.num_nodes
    if count:
        nl.set_ghost_count(nl.n_ghost + count)
    return first


# plans for mapping values of one shape (see Boundary._plan)
_COPY = ("copy", None)


def _state_field(state, name, nl):
    """The Field ``name`` of ``nl`` in ``state`` (key ``"name|nl"``), else the node list's own."""
    if state is not None:
        try:
            obj = state[name + KEY_SEPARATOR + nl.name]
        except (KeyError, LookupError, TypeError):
            obj = None
        if isinstance(obj, FieldList):
            obj = next((f for f in obj if f.node_list is nl), None)
        if isinstance(obj, Field):
            return obj
    return nl.fields.get(name)


class Boundary:
    """Base class of boundary conditions.

    Subclasses implement :meth:`_select` (choose control nodes and per-ghost data),
    :meth:`_map_positions` (affine map control -> ghost), :attr:`operator` (the linear map
    applied to vectors and tensors, ``None`` for the identity) and :meth:`_violations`
    plus :meth:`_enforce_positions` for nodes that leave the domain. A boundary without
    ghosts overrides the public methods instead (see ``ConstantVelocityBoundary``).

    Notes
    -----
    A value of shape ``(dim,)*r`` is mapped with the operator on every axis:
    :math:`T'_{i_1 \\dots i_r} = R_{i_1 j_1} \\cdots R_{i_r j_r} T_{j_1 \\dots j_r}`, so
    vectors go to :math:`R v` and rank-2 tensors to :math:`R T R^T` (Spheral,
    ``ReflectingBoundary::applyGhostBoundary``). Scalars, and values that are not tensors
    over ``dim``, are copied.
    """

    #: linear operator on vectors (dim x dim), None for the identity
    operator = None

    #: whether :func:`cull_ghost_nodes` may drop this boundary's unused ghosts (Spheral's
    #: ``allowGhostCulling``); the integrators cull only when every boundary allows it,
    #: and a boundary not derived from this class (without the attribute) does not
    allow_ghost_culling = True
    #: whether the boundary works on a problem divided between MPI ranks
    #: (:func:`spheral.parallel.distribute`): it finds its nodes from the positions at
    #: each step, and a subclass that selects control nodes gets the band of the whole
    #: problem from :meth:`_band`, which every rank must call for every node list (a
    #: collective call there). A boundary that keeps node indices of the set-up, which a
    #: division renumbers, sets False; the integrators refuse to step it divided
    allow_division = True

    def __init__(self):
        self._sets = {}

    # -- bookkeeping ----------------------------------------------------------------------
    def _label(self):
        return type(self).__name__

    def _entry(self, node_list, create=False):
        name = getattr(node_list, "name", node_list)
        s = self._sets.get(name)
        if s is None:
            if create and not isinstance(node_list, str):
                s = self._sets[name] = _NodeSets(node_list)
            else:
                raise BoundaryError(
                    f"{self._label()} has no entry for node list {name!r}; call "
                    "set_ghost_nodes(db) (or set_violation_nodes(db)) with a DataBase holding it "
                    f"first (known: {sorted(self._sets)})")
        elif create and not isinstance(node_list, str) and s.node_list is not node_list:
            s = self._sets[name] = _NodeSets(node_list)
        return s

    def control_nodes(self, node_list):
        """Control node indices (int64, read-only) on ``node_list`` (NodeList or name)."""
        return _readonly(self._entry(node_list).control)

    def ghost_nodes(self, node_list):
        """Ghost node indices (int64, read-only); ghost k images control k."""
        return _readonly(self._entry(node_list).ghost)

    def violation_nodes(self, node_list):
        """Internal nodes found in violation of the boundary (int64, read-only)."""
        return _readonly(self._entry(node_list).violation)

    @property
    def node_lists(self):
        """The node lists this boundary has entries for."""
        return tuple(s.node_list for s in self._sets.values())

    @property
    def num_ghost_nodes(self):
        return int(sum(s.ghost.size for s in self._sets.values()))

    def reset(self):
        """Forget all node sets."""
        GHOST_EPOCH[0] += 1
        self._sets = {}

    def _check_dim(self, nl):
        op_dim = getattr(self, "dim", None)
        if op_dim is not None and nl.dim != op_dim:
            raise BoundaryError(
                f"{self._label()} is {op_dim}D but node list {nl.name!r} is {nl.dim}D")

    def _check_current(self, s):
        nl = s.node_list
        if s.hi >= nl.num_nodes or s.lo < nl.n_internal:
            raise BoundaryError(
                f"{self._label()}: ghost nodes of node list {nl.name!r} are stale (indices up to "
                f"{s.hi} but the list has {nl.n_internal} internal and "
                f"{nl.n_ghost} ghost nodes); call set_ghost_nodes(db) after changing ghost counts")

    # -- ghost nodes ----------------------------------------------------------------------
    def set_ghost_nodes(self, db, extent_factor=1.0):
        """Create this boundary's ghosts on every node list of ``db``.

        Ghosts are appended after all nodes already present (including earlier boundaries'
        ghosts, which may themselves be controls here), then positioned by
        :meth:`update_ghost_nodes`.

        Parameters
        ----------
        db : DataBase
        extent_factor : float, optional
            Multiplies every kernel extent when choosing control nodes (2 when overlap
            connectivity is wanted, as Spheral's integrator does).
        """
        # a divided problem: every rank makes its ghosts in the band of the whole problem
        self._domain = domain_boundary(db)
        for nl in db.node_lists:
            self._make_ghosts(nl, float(extent_factor))

    def _make_ghosts(self, nl, extent_factor, first=None):
        """This boundary's ghosts on ``nl``, positioned; returns the row after the last.

        They go after every node present (``first`` None), or from row ``first`` on, with
        the controls chosen among the rows before it (:func:`renew_ghost_nodes`), in rows
        that are added only where the node list has too few."""
        self._check_dim(nl)
        s = self._entry(nl, create=True)
        if first is None:
            control, extra = self._select(nl, extent_factor)
        else:
            control, extra = self._select(nl, extent_factor, first)
        control = np.ascontiguousarray(control, dtype=np.int64)
        if first is None:
            first = _append_ghosts(nl, control.size)
        elif first + control.size > nl.num_nodes:
            nl.set_ghost_count(first + control.size - nl.n_internal)
        s.replace_ghosts(control, np.arange(first, first + control.size, dtype=np.int64),
                         {k: np.asarray(v) for k, v in extra.items()}, self._geometry_key())
        self._update(s)
        return first + control.size

    def update_ghost_nodes(self, db=None):
        """Recompute ghost positions and H from their controls (all known node lists)."""
        if db is None:
            sets = list(self._sets.values())
        else:
            get = self._sets.get
            sets = [s for s in (get(nl.name) for nl in db.node_lists) if s is not None]
        for s in sets:
            self._update(s)

    def _iter_sets(self, db):
        if db is None:
            return list(self._sets.values())
        return [self._sets[nl.name] for nl in db.node_lists if nl.name in self._sets]

    def _update(self, s):
        if s.target is None:
            return
        self._check_current(s)
        nl = s.node_list
        x = nl.position.all_values
        x[s.target] = self._map_positions(s, x[s.control])
        H = nl.H
        self._map_values(H.all_values, H.value_shape, s)

    def apply_ghost_boundary(self, field):
        """Fill ghost values of ``field`` (Field or FieldList) from their controls.

        Positions (field name ``"position"``) are mapped by the boundary's affine map;
        other values by value shape: tensors over ``dim`` (vectors, rank 2, rank 3, ...)
        transformed, scalars and any other shape copied.

        Raises
        ------
        BoundaryError
            For something that is not a Field/FieldList, a node list the boundary has no
            entry for (``set_ghost_nodes`` not called), or stale ghost indices.
        """
        if not isinstance(field, Field):
            if isinstance(field, FieldList):
                for f in field:
                    self.apply_ghost_boundary(f)
                return
            raise BoundaryError(
                f"{self._label()}.apply_ghost_boundary takes a Field or FieldList, got "
                f"{type(field).__name__}")
        nl = field.node_list
        s = self._sets.get(nl.name)
        if s is None:
            s = self._entry(nl)          # raises, naming the node list
        if s.target is None:
            return
        self._check_current(s)
        v = field.all_values
        if field.name == HFN.position:
            v[s.target] = self._map_positions(s, v[s.control])
        else:
            self._map_values(v, field.value_shape, s)

    def _map_field_values(self, field, s):
        self._map_values(field.all_values, field.value_shape, s)

    def _map_values(self, v, shape, s):
        """``v[ghost] = transform(v[control])`` for values ``v`` of value shape ``shape``."""
        kind, data = self._plan(shape)
        t = s.target
        if kind == "copy":
            if type(t) is slice:
                np.take(v, s.control, axis=0, out=v[t])
            else:
                v[t] = v[s.control]
        elif kind == "signs" and type(t) is slice and (t.stop - t.start > 1
                                                       or data[1].shape[0] > 1):
            out = v[t]
            np.multiply(v[s.control], data[0], out=out)
            out += 0.0
        else:
            v[t] = self._apply_plan(kind, data, v[s.control])

    def _plan(self, shape):
        """How values of ``shape`` map, computed once per operator and shape.

        ``("copy", None)`` for scalars, the identity (``None``) and non-tensor shapes;
        ``("signs", (S, R^T))`` for an operator that is diagonal with entries +-1 (a
        mirror through an axis-aligned plane), ``S`` the sign of every component of the
        mapped tensor; otherwise ``("tensor", R^T)``: the operator contracted with every
        axis.

        The sign plan gives what the contraction gives, bit for bit: each mapped component
        is :math:`\\pm T_{i\\dots}` plus products with the zero off-diagonal entries, summed
        into a ``+0``-initialised accumulator, so the only thing to reproduce is that a
        zero comes out as ``+0`` (hence ``+ 0.0``), except for a single 1D value, which
        ``np.dot`` multiplies as two scalars (the contraction is used for it).
        """
        R = self.operator
        plans = self.__dict__.get("_plans")
        if plans is None or self.__dict__.get("_plans_operator") is not R:
            plans = self.__dict__["_plans"] = {}
            self.__dict__["_plans_operator"] = R
        plan = plans.get(shape)
        if plan is not None:
            return plan
        if shape == () or R is None or any(n != R.shape[0] for n in shape):
            # not a tensor over space (e.g. a list of per-node coefficients): copied, as
            # Spheral copies Field<vector<Scalar>>
            plan = _COPY
        else:
            R = np.asarray(R, dtype=np.float64)
            d = np.diagonal(R)
            if np.array_equal(R, np.diag(d)) and bool(np.all(np.abs(d) == 1.0)):
                # a mirror through an axis-aligned plane: the contraction only flips signs
                S = np.ones(shape)
                for ax in range(len(shape)):
                    S = S * d.reshape((1,) * ax + (-1,) + (1,) * (len(shape) - ax - 1))
                plan = ("signs", (S, R.T))
            else:
                plan = ("tensor", R.T)
        plans[shape] = plan
        return plan

    @staticmethod
    def _apply_plan(kind, RT, values):
        """Apply a plan to values of shape ``(n, d, ..., d)``.

        Each axis is contracted with ``R`` as ``np.tensordot(out, R, axes=([ax], [1]))``
        does it (the contracted axis moved last, a C-ordered 2D copy, one ``np.dot`` with
        ``R^T``), without its per-call argument handling, so results are identical to it
        bit for bit.
        """
        if kind == "copy":
            return values
        if kind == "signs":
            S, RT = RT
            if RT.shape[0] > 1 or values.shape[0] > 1:
                out = values * S
                out += 0.0
                return out
            # one 1D value: np.dot multiplies two scalars and keeps the sign of a zero
        d = RT.shape[0]
        out = values
        m = values.ndim
        for ax in range(1, m):
            if ax == m - 1:
                res = np.dot(out.reshape(-1, d), RT)
                out = res.reshape(out.shape)
            else:
                at = np.moveaxis(out, ax, -1)
                res = np.dot(at.reshape(-1, d), RT).reshape(at.shape)
                out = np.moveaxis(res, -1, ax)
        return out

    def _transform(self, values, field):
        kind, data = self._plan(field.value_shape)
        return self._apply_plan(kind, data, values)

    def finalize_ghost_boundary(self):
        """Complete any deferred ghost exchange (a no-op for local boundaries)."""

    def _geometry_key(self):
        """What of this boundary's own data the ghost mapping uses (planes, shifts, the
        operator), as a value that compares equal while it is unchanged; None here. A
        change of it makes the next ghost creation a change of the node sets."""
        return None

    def _ghost_form(self):
        """How this boundary maps its ghosts, for the compiled ghost refresh.

        Returns
        -------
        tuple or None
            ``(kind, data, operator)``: ``kind`` ``"mirror"`` with ``data = (point,
            normal)`` (positions ``x - 2 [(x - p).n] n``), ``"offset"`` with ``data`` a
            callable giving a node set's per-ghost translations, or ``"none"`` for a
            boundary without ghosts; ``operator`` the linear map of vectors and tensors
            (None for the identity). None (the default) keeps this boundary's ghosts on
            its own methods, and with them every refresh of the boundaries it is listed
            with (``spheral.boundaries._plan``).
        """
        return None

    # -- violation nodes ------------------------------------------------------------------
    def set_violation_nodes(self, db):
        """Find internal nodes on the wrong side and put them back (node-list fields).

        Positions are mapped into the domain and H and velocity transformed, as in
        :meth:`enforce_boundary`, so calling both is harmless.
        """
        for nl in db.node_lists:
            self._check_dim(nl)
            s = self._entry(nl, create=True)
            self._enforce(s, nl.position, nl.velocity, nl.H)

    def enforce_boundary(self, state=None, db=None):
        """Put violating internal nodes back into the domain.

        Parameters
        ----------
        state : mapping, optional
            Anything with ``state["position|<node list>"]`` (and ``"velocity|..."``,
            ``"H|..."``) returning a Field; missing keys fall back to the node lists' own
            fields.
        db : DataBase, optional
            Node lists to act on (default: those the boundary has entries for).
        """
        lists = db.node_lists if db is not None else self.node_lists
        for nl in lists:
            s = self._entry(nl, create=True)
            self._enforce(s, _state_field(state, HFN.position, nl),
                          _state_field(state, HFN.velocity, nl), _state_field(state, HFN.H, nl),
                          fresh=False)

    def enforce_field(self, field):
        """Transform ``field`` on the current violation nodes (vectors/tensors only).

        For package fields that must follow the violation mapping (Spheral's
        ``Boundary::enforceBoundary(Field)``); positions, velocity and H are handled by
        :meth:`enforce_boundary` itself.
        """
        s = self._entry(field.node_list)
        if s.violation.size and self.operator is not None and field.value_shape != ():
            v = field.all_values
            v[s.violation] = self._transform(v[s.violation], field)

    def _enforce(self, s, position, velocity, H, fresh=True):
        # ``fresh`` (set_violation_nodes): the violation nodes are those found now. Else
        # (enforce_boundary) the ones found now on ``position`` join those that
        # set_violation_nodes found on the same Field and already put back, so that the
        # packages' enforce_boundaries hooks still see them (enforce_field, violation_nodes)
        nl = s.node_list
        if position is None:
            s.violation = np.empty(0, dtype=np.int64)
            s.found_on = None
            return
        x = position.all_values
        viol = np.asarray(self._violations(x[: nl.n_internal]), dtype=np.int64)
        if not fresh and s.found_on is position and s.violation.size:
            s.violation = np.union1d(s.violation, viol) if viol.size else s.violation
        else:
            s.violation = viol
        s.found_on = position
        if viol.size == 0:
            return
        x[viol] = self._enforce_positions(x[viol])
        if self.operator is not None:
            for f in (velocity, H):
                if f is not None:
                    v = f.all_values
                    v[viol] = self._transform(v[viol], f)

    # -- culling --------------------------------------------------------------------------
    def _remap(self, name, keep_ghost, old2new):
        s = self._sets[name]
        k = keep_ghost[s.ghost - s.node_list.n_internal] if s.ghost.size else np.zeros(0, bool)
        s.set_ghosts(old2new[s.control[k]], old2new[s.ghost[k]])
        s.extra = {key: a[k] for key, a in s.extra.items()}

    # -- subclass hooks -------------------------------------------------------------------
    def _band(self, R, touching):
        """Width of the band of control nodes: the largest support radius ``R`` of the
        nodes that touch the boundary (``touching``), 0.0 when none does; on a problem
        divided between MPI ranks the largest over every rank (a collective call, made by
        every rank for every node list), so that the ghosts are those of the whole
        problem."""
        return self._whole_band(float(R[touching].max()) if touching.any() else 0.0)

    def _planes_band(self, planes, x, R):
        """The signed distances of the rows of ``x`` to each of ``planes`` and the band width
        (:meth:`_band`) over the rows whose support radius ``R`` crosses any of them: from
        the planes' own passes, unless a subclass has a ``_band`` of its own."""
        if type(self)._band is Boundary._band:
            found = [p.band(x, R) for p in planes]
            return [d for d, _ in found], self._whole_band(max(w for _, w in found))
        ds = [p.signed_distance(x) for p in planes]
        touching = np.zeros(x.shape[0], dtype=bool)
        for d in ds:
            touching |= np.abs(d) < R
        return ds, self._band(R, touching)

    def _whole_band(self, local):
        """The band width ``local`` of this rank's nodes, as :meth:`_band` returns it: the
        largest over every rank on a divided problem (a collective call)."""
        domain = getattr(self, "_domain", None)
        if domain is not None:
            local = float(domain.comm.allreduce(local, op=_max_op()))
        return local

    def _select(self, nl, extent_factor):  # pragma: no cover - abstract
        raise NotImplementedError

    def _map_positions(self, s, xc):  # pragma: no cover - abstract
        raise NotImplementedError

    def _violations(self, x):
        return np.empty(0, dtype=np.int64)

    def _enforce_positions(self, x):
        return x


def renew_ghost_nodes(db, boundaries):
    """Make the ghosts of ``boundaries`` anew, as zeroing every ghost count of ``db`` and
    calling each boundary's ``set_ghost_nodes(db)`` in turn does, but in the rows the
    ghosts had: the ghost rows of every field are zeroed, each boundary chooses its
    controls among the rows before its first ghost, and the ghost counts change only
    where the number of ghosts did. Ghosts that come out as before therefore keep the
    fields' arrays, and the values are those of the other way bit for bit.

    For the boundaries :func:`renews_ghosts` accepts, on a problem not divided between
    MPI ranks."""
    rows = {}
    for nl in db.node_lists:
        nl._zero_ghost_rows()
        rows[nl.name] = nl.n_internal
    try:
        for b in boundaries:
            b._domain = None
            for nl in db.node_lists:
                rows[nl.name] = b._make_ghosts(nl, 1.0, rows[nl.name])
    except BaseException:
        # a boundary refused (a support beyond the period, a singular H): no ghosts, as the
        # zeroed counts of the other way leave none that fit, so that every boundary's sets
        # are stale and the integrator makes them anew
        for nl in db.node_lists:
            nl.set_ghost_count(0)
        raise
    for nl in db.node_lists:
        nl.set_ghost_count(rows[nl.name] - nl.n_internal)


def renews_ghosts(boundaries):
    """True when every boundary's own class (not a subclass of it) declares that
    :func:`renew_ghost_nodes` can make its ghosts (``_renews_ghosts`` in the class body:
    ReflectingBoundary and PeriodicBoundary, whose ``_select`` takes the row count)."""
    return all(type(b).__dict__.get("_renews_ghosts", False) is True for b in boundaries)


def cull_ghost_nodes(db, boundaries, cm=None, rebuild=True):
    """Drop ghost nodes that no internal node sees, keeping the boundaries consistent.

    A ghost is kept when it neighbours some internal node, or when it is the control of a
    kept ghost of a later boundary (walked backwards through ``boundaries``, so chained
    corner ghosts keep their sources). The node lists' own fields are compacted; fields of
    packages lose their ghost values and are refilled by ``apply_ghost_boundary`` as usual.
    As in Spheral, cull only when no package needs ghost or overlap connectivity.

    Parameters
    ----------
    db : DataBase
    boundaries : sequence of Boundary
        Every boundary that created ghosts, in the order their ghosts were set.
    cm : ConnectivityMap, optional
        Connectivity of the current nodes (ghosts included); built when omitted.
    rebuild : bool, optional
        Bring ``db.connectivity_map`` up to date afterwards when the DataBase had one, since
        culling renumbers ghosts (default True): when ``cm`` is that map and has no
        ghost-ghost pairs or overlap map, its pairs are renumbered
        (:meth:`~spheral.neighbors.ConnectivityMap.culled`, the same pairs a new search
        finds); otherwise a new map is built with the previous options.

    Returns
    -------
    dict
        Node-list name -> int64 array mapping old local index to new (-1 if removed).
    """
    from ..neighbors import ConnectivityMap

    if cm is None:
        cm = ConnectivityMap.build(db)
    if cm.num_nodes != sum(nl.num_nodes for nl in db.node_lists):
        raise BoundaryError(
            "cull_ghost_nodes: the ConnectivityMap does not match the current nodes; rebuild it "
            "after setting ghost nodes")
    seen = ~cm.is_ghost
    i, j = cm.pairs()
    if cm.ghost:
        seen[j[~cm.is_ghost[i]]] = True
    else:
        seen[j] = True          # every pair has an internal i
    # per node list, views of the ghosts' part of ``seen``, which stays the flat mask
    keep = {}
    for k, nl in enumerate(db.node_lists):
        o = cm.offsets[k]
        keep[nl.name] = seen[o + nl.n_internal: o + nl.num_nodes]
    for b in reversed(list(boundaries)):
        for name, s in b._sets.items():
            if name not in keep or s.ghost.size == 0:
                continue
            kg = keep[name]
            n_int = s.node_list.n_internal
            used = kg[s.ghost - n_int]
            ctrl = s.control[used]
            kg[ctrl[ctrl >= n_int] - n_int] = True
    maps = {}
    for nl in db.node_lists:
        kg = keep[nl.name]
        old2new = np.full(nl.num_nodes, -1, dtype=np.int64)
        old2new[: nl.n_internal] = np.arange(nl.n_internal)
        old2new[nl.n_internal:][kg] = nl.n_internal + np.arange(int(kg.sum()))
        maps[nl.name] = old2new
    for b in boundaries:
        for name in list(b._sets):
            if name in keep:
                b._remap(name, keep[name], maps[name])
    for nl in db.node_lists:
        kg = keep[nl.name]
        if kg.all():
            continue
        saved = {name: f.all_values[nl.n_internal:][kg].copy() for name, f in nl.fields.items()}
        nl.set_ghost_count(int(kg.sum()))
        for name, f in nl.fields.items():
            f.all_values[nl.n_internal:] = saved[name]
    if rebuild and db.connectivity_map is not None:
        opts = db.connectivity_options or (False, False, False)
        if (db.connectivity_map is cm and cm.overlap_map is None
                and not (cm.ghost or cm.intersection_connectivity)):
            # the same pairs renumbered: no new search (ConnectivityMap.culled)
            db.connectivity_map = cm.culled(db, seen)
        else:
            db.update_connectivity_map(*opts)
    return maps
