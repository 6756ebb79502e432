"""The compiled ghost plan and the one ghost API (:func:`refresh_ghosts`).

When ghosts are (re)created, every boundary contributes to one gather table per node list:
a control row for each ghost row, in boundary order, with the boundary's transform of each
value kind (``spheral._kernels._ghost_refresh``). A refresh of all fields of all node lists
through all boundaries is then one call into Cython.

A boundary takes part through :meth:`Boundary._ghost_form`, and only when its class keeps
the built-in ghost mapping (it overrides none of the methods in :data:`_MAPPING_METHODS`
outside this package). With any other boundary in the list (one not derived from
:class:`~spheral.Boundary`, or one that maps its ghosts its own way) the refresh goes
through each boundary's own ``update_ghost_nodes`` and ``apply_ghost_boundary``, as the
boundary protocol describes.

The plan is kept on the DataBase and is current while no boundary has changed its node
sets (every change bumps :data:`spheral.boundaries.base.GHOST_EPOCH`) and every node list
has the node counts it was built for; otherwise it is built again.
"""

import itertools

import numpy as np

from .._kernels import _ghost_refresh as _gr
from .._kernels._registry import same_objects
from ..field import Field, FieldList
from ..field_names import HydroFieldNames as HFN
from . import base as _base
from .base import Boundary
from .distributed import DistributedBoundary

__all__ = ["GhostPlan", "ghost_plan", "refresh_ghosts", "refresh_fields"]

# what a boundary's class must not override outside this package for its ghosts to go
# through the plan: the plan reproduces exactly these methods
_MAPPING_METHODS = ("apply_ghost_boundary", "update_ghost_nodes", "_update", "_map_values",
                    "_plan", "_apply_plan", "_map_positions", "_map_field_values",
                    "_ghost_form", "_ghost_offsets")

_OWN = "spheral.boundaries."

# the operations of spheral._kernels._ghost_refresh
_COPY, _SIGNS, _TENSOR, _MIRROR, _OFFSET, _NONE = range(6)
_compilable_cache = {}


def _class_compilable(cls):
    ok = _compilable_cache.get(cls)
    if ok is None:
        ok = issubclass(cls, Boundary)
        if ok:
            for name in _MAPPING_METHODS:
                owner = next((c for c in cls.__mro__ if name in c.__dict__), None)
                if owner is not None and not owner.__module__.startswith(_OWN):
                    ok = False
                    break
        _compilable_cache[cls] = ok
    return ok


def _form(b):
    if not _class_compilable(type(b)):
        return None
    return b._ghost_form()


def _geometry(form):
    kind, data, R = form
    geo = (kind, None if R is None else np.asarray(R, dtype=np.float64).tobytes())
    if kind == "mirror":
        point, normal = data
        geo += (np.asarray(point, dtype=np.float64).tobytes(),
                np.asarray(normal, dtype=np.float64).tobytes())
    return geo


def _shape_ops(segments, shape, dim, position):
    """The per-segment operations for values of ``shape`` (or positions); ``segments``
    holds the ghost form of each segment's boundary."""
    shape = tuple(shape)
    nseg = len(segments)
    ncomp = dim if position else int(np.prod(shape, dtype=np.int64))
    width = max(ncomp, dim * dim, 2 * dim, 1)
    op = np.full(nseg, _COPY, dtype=np.intc)
    coef = np.zeros((nseg, width))
    for k, (kind, data, R) in enumerate(segments):
        if position:
            if kind == "mirror":
                point, normal = data
                op[k] = _MIRROR
                coef[k, :dim] = point
                coef[k, dim:2 * dim] = normal
            elif kind == "offset":
                op[k] = _OFFSET
            else:
                op[k] = _NONE
            continue
        if kind == "none":
            op[k] = _NONE
        elif shape == () or R is None or any(n != R.shape[0] for n in shape):
            op[k] = _COPY
        else:
            d = np.diagonal(R)
            if np.array_equal(R, np.diag(d)) and bool(np.all(np.abs(d) == 1.0)):
                S = np.ones(shape)
                for ax in range(len(shape)):
                    S = S * d.reshape((1,) * ax + (-1,) + (1,) * (len(shape) - ax - 1))
                op[k] = _SIGNS
                coef[k, :ncomp] = S.reshape(-1)
            else:
                op[k] = _TENSOR
                coef[k, :dim * dim] = np.asarray(R, dtype=np.float64).reshape(-1)
    return _gr.ShapeOps(op, coef, ncomp, len(shape), dim)


class GhostPlan:
    """The gather tables of every node list of a DataBase for one list of boundaries.

    Attributes
    ----------
    boundaries : tuple
        The boundaries, in order.
    finalizers : tuple
        Those whose ``finalize_ghost_boundary`` does something.
    node_plans : dict
        ``id(node_list)`` -> ``NodePlan`` (node lists some boundary has no entry for, or
        an entry on another node list object, are left out: their fields take the
        boundaries' own methods, which name the problem).
    """

    def __init__(self, db, boundaries, forms, ops_cache=None):
        # ops_cache: (node list id, boundaries with segments, shape) -> ShapeOps, kept
        # from the previous plan of the same boundaries (the ops depend on nothing else)
        self._ops = ops_cache if ops_cache is not None else {}
        self.boundaries = tuple(boundaries)
        self.epoch = _base.GHOST_EPOCH[0]
        self.finalizers = tuple(
            b for b in self.boundaries
            if type(b).finalize_ghost_boundary is not Boundary.finalize_ghost_boundary)
        self.node_lists = tuple(db.node_lists)
        self.own_fields = [f for nl in self.node_lists for f in (nl.position, nl.H)]
        self.node_plans = {}
        for nl in self.node_lists:
            p = self._node_plan(nl, forms)
            if p is not None:
                self.node_plans[id(nl)] = p

    def _node_plan(self, nl, forms):
        segments, controls, ghosts, offsets, used = [], [], [], [], []
        dim = nl.dim
        for k, (b, form) in enumerate(zip(self.boundaries, forms)):
            s = b._sets.get(nl.name)
            if s is None or s.node_list is not nl:
                if form[0] == "none":
                    continue
                return None
            if s.ghost.size == 0 or form[0] == "none":
                continue
            if s.hi >= nl.num_nodes or s.lo < nl.n_internal:
                return None           # stale: the boundary's own methods raise
            if s.control.size and (int(s.control.min()) < 0
                                   or int(s.control.max()) >= nl.num_nodes):
                return None           # controls outside the list: the numpy path handles them
            segments.append(form)
            used.append(k)
            controls.append(s.control)
            ghosts.append(s.ghost)
            off = np.zeros((s.ghost.size, dim))
            if form[0] == "offset":
                off[...] = form[1](s)
            offsets.append(off)
        seg = np.zeros(len(segments) + 1, dtype=np.int64)
        if segments:
            np.cumsum([c.size for c in controls], out=seg[1:])
            control = np.ascontiguousarray(np.concatenate(controls), dtype=np.int64)
            ghost = np.ascontiguousarray(np.concatenate(ghosts), dtype=np.int64)
            offset = np.ascontiguousarray(np.concatenate(offsets))
        else:
            control = ghost = np.zeros(0, dtype=np.int64)
            offset = np.zeros((0, dim))

        cache = self._ops
        # the ops depend on the boundaries with segments here and on their geometry (a
        # boundary may be moved: its plane and operator are part of the key, by value)
        used = (id(nl), tuple(used), tuple(_geometry(form) for form in segments))

        def make_ops(shape, _segments=segments, _dim=dim, _used=used):
            key = _used + (shape,)
            ops = cache.get(key)
            if ops is None:
                ops = cache[key] = _shape_ops(_segments, shape, _dim, False)
            return ops

        key = used + ("position",)
        positions = cache.get(key)
        if positions is None:
            positions = cache[key] = _shape_ops(segments, (dim,), dim, True)
        return _gr.NodePlan(nl, control, ghost, seg, offset, nl.n_internal, nl.num_nodes,
                            positions, make_ops)

    def current(self, db, boundaries):
        """True while the boundaries' node sets and the node lists are what it was built for
        (``boundaries`` a tuple)."""
        return (self.epoch == _base.GHOST_EPOCH[0]
                and same_objects(boundaries, self.boundaries)
                and same_objects(db.node_lists, self.node_lists))

    def refresh(self, fields, positions_and_H=False):
        """Fill the ghost rows of ``fields`` (first those of every node list's position and
        H, with ``positions_and_H``); return the Fields left to the boundaries' own
        methods."""
        if positions_and_H:
            fields = itertools.chain(self.own_fields, fields)
        return _gr.refresh(self.node_plans, fields, Field, FieldList, HFN.position)


class _Cache:
    __slots__ = ("plan", "builds")

    def __init__(self):
        self.plan = None
        self.builds = 0


def _cache(db):
    c = db.__dict__.get("_ghost_plan_cache")
    if c is None:
        c = db.__dict__["_ghost_plan_cache"] = _Cache()
    return c


def ghost_plan(db, boundaries):
    """The current :class:`GhostPlan` of ``db`` for ``boundaries``, built if needed; None
    when some boundary keeps its own mapping (the refresh then goes through its methods)."""
    c = _cache(db)
    plan = c.plan
    if type(boundaries) is not tuple:
        boundaries = tuple(boundaries)
    if plan is not None and plan.current(db, boundaries):
        return plan
    forms = []
    for b in boundaries:
        f = _form(b)
        if f is None:
            c.plan = None
            return None
        forms.append(f)
    keep = (plan._ops if plan is not None and same_objects(plan.boundaries, boundaries)
            else None)
    if keep is not None and len(keep) > 256:
        keep = None
    c.plan = plan = GhostPlan(db, boundaries, forms, keep)
    c.builds += 1
    return plan


def plan_builds(db):
    """How many times a ghost plan was built for ``db`` (a measure for tests)."""
    return _cache(db).builds


def _expand(fields):
    return [g for f in fields for g in (f if isinstance(f, FieldList) else (f,))]


def refresh_fields(db, boundaries, fields, positions_and_H=False):
    """Fill the ghost rows of ``fields`` (Fields, FieldLists, or the values of a State's
    storage, whose other entries are skipped) through ``boundaries``: the refresh of the
    integrators (with ``positions_and_H``) and of the packages.

    One compiled call when every boundary has a compiled form; otherwise, for each boundary
    in order, ``update_ghost_nodes(db)`` (with ``positions_and_H``) and
    ``apply_ghost_boundary`` of each field. The boundaries are not finalized (see
    :func:`refresh_ghosts`).

    Returns
    -------
    GhostPlan or None
        The plan used, None for the boundaries' own methods.
    """
    if type(boundaries) is not tuple:
        boundaries = tuple(boundaries)
    domain = None
    if boundaries and boundaries[-1].__class__ is DistributedBoundary:
        # the other ranks' nodes, after every physical boundary: the physical ones keep
        # their compiled plan, and the domain exchanges all the fields in one go
        boundaries, domain = boundaries[:-1], boundaries[-1]
        fields = [f for f in _expand(fields) if isinstance(f, Field)]
    plan = ghost_plan(db, boundaries) if boundaries else None
    if plan is None:
        fields = [f for f in _expand(fields) if isinstance(f, Field)]
        for b in boundaries:
            if positions_and_H:
                b.update_ghost_nodes(db)
            for f in fields:
                b.apply_ghost_boundary(f)
    else:
        left = plan.refresh(fields, positions_and_H)
        for b in plan.boundaries if left else ():
            if positions_and_H:
                b.update_ghost_nodes(db)
            for f in left:
                b.apply_ghost_boundary(f)
    if domain is not None:
        if positions_and_H:
            # the positions and H in the same messages as the fields
            own = [f for nl in db.node_lists for f in (nl.position, nl.H)]
            fields = own + [f for f in fields if not any(f is g for g in own)]
        domain.apply_ghost_boundaries(fields)
    return plan


def refresh_ghosts(db, boundaries, fields=None):
    """Create or update ghost nodes of ``boundaries`` and fill ``fields``' ghost rows.

    The one ghost API of packages and set-ups. With ``fields=None`` the ghosts are
    recreated (every ghost count zeroed, then ``set_ghost_nodes(db)`` and
    ``update_ghost_nodes(db)`` of each boundary in order) and the node lists' own fields
    are filled; otherwise ``fields`` (Fields or FieldLists) are filled from the current
    ghosts, whose positions and H are left as they are (include the position and H Fields
    in ``fields`` to refresh them too, or recreate the ghosts). Each boundary is finalized
    (``finalize_ghost_boundary()``) at the end.
    """
    boundaries = tuple(boundaries)
    if not boundaries:
        return
    if fields is None:
        for nl in db.node_lists:
            nl.set_ghost_count(0)
        for b in boundaries:
            b.set_ghost_nodes(db)
            b.update_ghost_nodes(db)
        fields = [f for nl in db.node_lists for f in nl.fields.values()]
    plan = refresh_fields(db, boundaries, fields, positions_and_H=False)
    for b in (plan.finalizers if plan is not None else boundaries):
        b.finalize_ghost_boundary()
