"""Ghost nodes, boundaries and connectivity of the Integrator (as Spheral's
integrator drives them).

Only the work a scene needs: ghosts are created and refreshed only if some package has a
boundary, and the connectivity map is rebuilt only if some package requires it. The
boundary API used (``spheral.boundaries``), for each boundary ``b`` in first-seen order:

* creation: every node list's ghost count is zeroed, then ``b.set_ghost_nodes(db)`` and
  ``b.update_ghost_nodes(db)`` for each boundary, then ``b.set_violation_nodes(db)``
  (the built-in planar boundaries of an undivided problem make the same ghosts in the
  rows they had, :func:`spheral.boundaries.base.renew_ghost_nodes`);
  after the connectivity map is built, the ghosts in no pair with an internal node are
  culled when the integrator's ``cull_ghost_nodes`` is set, no package needs ghost,
  overlap or intersection connectivity and every boundary allows it
  (``b.allow_ghost_culling``);
* refresh: ``b.update_ghost_nodes(db)`` and ``b.apply_ghost_boundary(field)`` for every
  Field of the state, then the packages' ``apply_ghost_boundaries`` hooks, then
  ``b.finalize_ghost_boundary()``;
* enforcement: ``b.set_violation_nodes(db)``, ``b.enforce_boundary(state)``, then the
  packages' ``enforce_boundaries`` hooks.
"""

import time

from ..boundaries._plan import refresh_fields
from ..boundaries.base import Boundary, renew_ghost_nodes, renews_ghosts
from ..boundaries.distributed import DistributedBoundary, domain_boundary
from ..errors import BoundaryError, PhysicsError
from ..field import Field
from ..field_names import HydroFieldNames as HFN
from ._hooks import eos_floor

__all__ = ["GhostsAndConnectivity"]

_perf = time.perf_counter


def _positions_its_ghosts(b):
    """True when ``b.set_ghost_nodes`` already leaves its ghosts where
    ``b.update_ghost_nodes`` would put them (the base class's: it ends with the same update
    of every node set), so the protocol's update right after creation can be skipped."""
    cls = type(b)
    if cls is DistributedBoundary:
        return True           # its set_ghost_nodes ends with the exchange of positions and H
    return (isinstance(b, Boundary)
            and cls.set_ghost_nodes is Boundary.set_ghost_nodes
            and cls.update_ghost_nodes is Boundary.update_ghost_nodes
            and cls._update is Boundary._update)



def _keeps_cache(package):
    """True when the package overrides Physics.save_cache (keeps data between calls)."""
    fn = getattr(type(package), "save_cache", None)
    return fn is not None and not getattr(fn, "_spheral_default", False)

class GhostsAndConnectivity:
    """Mixin of :class:`~spheral.integrators.Integrator`: boundaries, ghosts, connectivity."""

    # -- boundaries and requirements ----------------------------------------------------------
    def unique_boundary_conditions(self, domain=False):
        """Every boundary attached to some package, once, in first-seen order; the
        DataBase's :class:`~spheral.boundaries.DistributedBoundary` (after
        :func:`spheral.parallel.distribute`) last."""
        if domain is False:
            domain = domain_boundary(self.db)
        seen, out = {id(domain)}, []
        for p in self._packages:
            for b in p.boundaries:
                if id(b) not in seen:
                    seen.add(id(b))
                    out.append(b)
        if domain is not None:
            out.append(domain)
        return out

    @property
    def boundaries(self):
        """The unique boundaries of the packages (see :meth:`unique_boundary_conditions`)."""
        return tuple(self.unique_boundary_conditions())

    def _gather_requirements(self):
        rc = rg = ro = ri = False
        for p in self._packages:
            rc = rc or bool(getattr(p, "requires_connectivity", False))
            rg = rg or bool(getattr(p, "requires_ghost_connectivity", False))
            ro = ro or bool(getattr(p, "requires_overlap_connectivity", False))
            ri = ri or bool(getattr(p, "requires_intersection_connectivity", False))
        self.require_ghost_connectivity = rg
        self.require_overlap_connectivity = ro
        self.require_intersection_connectivity = ri
        self.require_connectivity = rc or rg or ro or ri
        domain = self._domain = domain_boundary(self.db)
        if domain is not None:
            # a distributed DataBase: every package pairs with the other ranks' nodes
            # through the domain boundary, last, after the physical boundaries
            for p in self._packages:
                if not getattr(p, "local_physics", False):
                    raise PhysicsError(
                        f"package {p.label()!r} does not declare local_physics = True: it "
                        "may read nodes beyond kernel reach, which another MPI rank owns on "
                        "this divided problem (spheral.parallel.distribute); run it on an "
                        "undivided problem, or declare the flag if its work is local")
                if not any(b is domain for b in p.boundaries):
                    p.append_boundary(domain)
        self._boundaries = tuple(self.unique_boundary_conditions(domain))
        if domain is not None:
            for b in self._boundaries:
                if not getattr(b, "allow_division", False):
                    raise BoundaryError(
                        f"boundary {type(b).__name__} does not allow a problem divided "
                        "between MPI ranks (allow_division = False: it keeps node indices "
                        "of the set-up, which the division renumbers); run undivided")
            domain.set_physical_boundaries(self._boundaries)
        # the packages that keep data between calls outside the State (Physics.save_cache)
        self._cached_packages = tuple(
            p for p in self._packages if _keeps_cache(p))
        # whether some equation of state has a floor for the thermal energy (_check_domain)
        self._eos_floors = any(eos_floor(nl.eos) is not None
                               for nl in self.db.fluid_node_lists)

    def _connectivity_options(self):
        return (self.require_ghost_connectivity, self.require_overlap_connectivity,
                self.require_intersection_connectivity)

    def _connectivity_stale(self):
        db = self.db
        return self.require_connectivity and (
            db.connectivity_map is None or db.connectivity_options != self._connectivity_options())

    # -- ghosts, boundaries, connectivity ------------------------------------------------------
    def set_ghost_nodes(self):
        """Create ghost nodes and rebuild connectivity, each only if needed.

        With boundaries: every node list's ghost count is zeroed, then each boundary in
        order runs ``set_ghost_nodes(db)`` and ``update_ghost_nodes(db)`` (kernel extents
        doubled meanwhile if a package needs overlap connectivity), then each
        ``set_violation_nodes(db)``; the built-in planar boundaries of an undivided problem
        make the same ghosts in the rows they had
        (:func:`spheral.boundaries.base.renew_ghost_nodes`). Then, if some package
        requires connectivity, ``db.update_connectivity_map(ghost=, overlap=,
        intersection=)``, and with :attr:`cull_ghost_nodes` (and none of those three
        options needed) the ghosts that pair with no internal node are dropped. Without
        boundaries the ghosts are never touched.
        """
        self._gather_requirements()
        self._set_ghost_nodes()

    def _set_ghost_nodes(self):
        boundaries = self._boundaries
        db = self.db
        if boundaries:
            t0 = _perf()
            self._where = ("set_ghost_nodes", None)
            # the built-in planar boundaries make their ghosts in the rows they had (the
            # same values; the fields keep their arrays while the counts stay)
            renew = renews_ghosts(boundaries) and domain_boundary(db) is None
            if not renew:
                for nl in db.node_lists:
                    nl.set_ghost_count(0)
            doubled = []
            try:
                if self.require_overlap_connectivity:
                    for nl in db.node_lists:
                        doubled.append((nl, nl.kernel_extent))
                        nl.kernel_extent = 2.0 * nl.kernel_extent
                if renew:
                    renew_ghost_nodes(db, boundaries)
                else:
                    for b in boundaries:
                        b.set_ghost_nodes(db)
                        if not _positions_its_ghosts(b):
                            b.update_ghost_nodes(db)
                for b in boundaries:
                    b.set_violation_nodes(db)
            finally:
                for nl, extent in doubled:
                    nl.kernel_extent = extent
            self._where = None
            self.stats["ghost_updates"] += 1
            self.stats["phase_seconds"]["boundaries"] += _perf() - t0
        self._force_ghost_reset = False
        if self.require_connectivity:
            self._update_connectivity()
            if boundaries and self._cull_ghost_nodes and not (
                    self.require_ghost_connectivity or self.require_overlap_connectivity
                    or self.require_intersection_connectivity) and all(
                    getattr(b, "allow_ghost_culling", False) is True for b in boundaries):
                self._cull_ghosts(boundaries)

    def _cull_ghosts(self, boundaries):
        # the connectivity is renumbered, not searched again (cull_ghost_nodes)
        from ..boundaries import cull_ghost_nodes

        t0 = _perf()
        self._where = ("cull_ghost_nodes", None)
        cull_ghost_nodes(self.db, boundaries, cm=self.db.connectivity_map)
        self._where = None
        self.stats["phase_seconds"]["boundaries"] += _perf() - t0

    def _update_connectivity(self):
        t0 = _perf()
        self._where = ("update_connectivity_map", None)
        ghost, overlap, intersection = self._connectivity_options()
        self.db.update_connectivity_map(ghost=ghost, overlap=overlap, intersection=intersection)
        self._where = None
        self.stats["neighbor_updates"] += 1
        self.stats["phase_seconds"]["neighbors"] += _perf() - t0

    def apply_ghost_boundaries(self, state, derivs):
        """Refresh ghost nodes and the ghost values of every state field.

        Each boundary in order updates its ghost positions and H (``update_ghost_nodes``)
        and the ghost values of every Field of the state (``apply_ghost_boundary``); then
        every package's ``apply_ghost_boundaries`` hook runs and the boundaries are
        finalized. With ``rigorous_boundaries`` the ghosts (and connectivity) are first
        recreated. Without boundaries nothing is done.
        """
        if self._rigorous_boundaries:
            self._set_ghost_nodes()
            cm = self.db.connectivity_map
            state.connectivity_map = cm
            derivs.connectivity_map = cm
        boundaries = self._boundaries
        if not boundaries:
            return
        t0 = _perf()
        db = self.db
        self._where = ("apply_ghost_boundaries", None)
        # one compiled pass over every field where the boundaries allow it
        # (spheral.boundaries._plan), else each boundary's own methods
        plan = refresh_fields(db, boundaries, state._storage.values(), positions_and_H=True)
        finalizers = plan.finalizers if plan is not None else boundaries
        for p in self._ghost_hooks:
            self._where = ("apply_ghost_boundaries", p)
            p.apply_ghost_boundaries(state, derivs)
        self._where = ("finalize_ghost_boundary", None)
        for b in finalizers:
            b.finalize_ghost_boundary()
        self._where = None
        self.stats["ghost_updates"] += 1
        self.stats["phase_seconds"]["boundaries"] += _perf() - t0

    def finalize_ghost_boundaries(self):
        """Call ``finalize_ghost_boundary`` of every boundary."""
        if not self._boundaries:
            return
        t0 = _perf()
        self._where = ("finalize_ghost_boundary", None)
        for b in self._boundaries:
            b.finalize_ghost_boundary()
        self._where = None
        self.stats["phase_seconds"]["boundaries"] += _perf() - t0

    def enforce_boundaries(self, state, derivs):
        """Find violation nodes (``set_violation_nodes``), let each boundary enforce itself
        on the state (``enforce_boundary``), then call every package's
        ``enforce_boundaries``."""
        t0 = _perf()
        db = self.db
        boundaries = self._boundaries
        if boundaries:
            self._where = ("set_violation_nodes", None)
            for b in boundaries:
                b.set_violation_nodes(db)
            self._where = ("enforce_boundary", None)
            for b in boundaries:
                b.enforce_boundary(state)
        for p in self._packages:
            self._where = ("enforce_boundaries", p)
            p.enforce_boundaries(state, derivs)
        self._where = None
        self.stats["phase_seconds"]["boundaries"] += _perf() - t0

    def copy_ghost_state(self, state0, state1):
        """Copy the ghost values of ``position`` and ``H`` from ``state0`` into ``state1``."""
        for name in (HFN.position, HFN.H):
            for f0 in state0.fields(name):
                f1 = state1.get(state0.key(f0))
                if isinstance(f1, Field) and f1 is not f0:
                    f1.ghost_values[...] = f0.ghost_values
