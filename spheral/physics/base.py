"""Physics: the package contract the integrators drive (Spheral's Physics interface)."""

import difflib

from ..errors import PhysicsError

__all__ = ["Physics"]


def hook_writes_problems(declared, known):
    """What is wrong with a package's declared ``hook_writes`` (not None), as messages.

    ``known`` is the set of field names the State holds. A name outside it would leave the
    real field out of the integrators' restore points (a misspelling, say), so each is a
    problem, with the closest registered name as a hint. Empty when the declaration is fine.
    """
    if isinstance(declared, str) or not all(isinstance(n, str) for n in declared):
        return [f"must be None or a collection of field names (str), got {declared!r}"]
    out = []
    for name in sorted(set(declared) - set(known)):
        close = difflib.get_close_matches(name, sorted(known), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        out.append(f"names {name!r}, which no package registered in the State{hint}")
    return out


class Physics:
    """Base class of physics packages.

    Required (override): :meth:`register_state`, :meth:`register_derivatives`,
    :meth:`evaluate_derivatives`, :meth:`dt`, :meth:`label`. Every other hook has a no-op
    default. A package describes its needs with the class (or instance) flags below; the
    integrator builds connectivity, ghosts and overlap data only if some package asks.

    Attributes
    ----------
    requires_connectivity : bool
        Needs ``db.connectivity_map`` (neighbour pairs) in ``evaluate_derivatives``.
    requires_ghost_connectivity : bool
        Also needs the neighbours of ghost nodes.
    requires_overlap_connectivity : bool
        Needs connectivity with enlarged (overlap) kernel extents.
    requires_intersection_connectivity : bool
        Needs intersection connectivity.
    requires_reinitialize_ghosts : bool
        :meth:`initialize` changes fields whose ghosts must be refreshed afterwards.
    requires_post_update_ghosts : bool
        :meth:`post_state_update` changes fields whose ghosts must be refreshed afterwards.
    hook_writes : tuple of str or None
        Names of the state fields that :meth:`pre_step_initialize`, :meth:`initialize` and
        :meth:`finalize_derivatives` may change (e.g. a density recomputed by summation),
        or None (the default): any field. Integrators snapshot the state at the beginning
        of a step and again at a method's restore point after the first derivative
        evaluation; when every package that overrides one of these hooks declares its
        fields, the second snapshot copies only the declared fields. A package that
        declares too little makes that restore point wrong, so declare every field the
        hooks write, ghost rows included.
    local_physics : bool
        True when what the package computes for a node depends only on the node itself and
        on nodes within kernel reach (which reach it as ghosts): it then runs on a problem
        divided between MPI ranks (:func:`spheral.parallel.distribute`). False (the
        default) for a package that may read every node (a direct sum of self-gravity):
        the integrators refuse to step such a package on a divided problem, which would
        give it only this rank's nodes.

    Notes
    -----
    The call sequence per explicit step is: ``pre_step_initialize`` once; then per
    derivative evaluation ``initialize``, (derivs zeroed), ``evaluate_derivatives``,
    ``finalize_derivatives``; after each state update ``post_state_update``; and
    ``finalize`` once for a completed step. ``evaluate_derivatives`` fills derivative fields
    and must not change durable state: update policies do that.
    """

    requires_connectivity = False
    requires_ghost_connectivity = False
    requires_overlap_connectivity = False
    requires_intersection_connectivity = False
    requires_reinitialize_ghosts = False
    requires_post_update_ghosts = False
    hook_writes = None
    local_physics = False

    def __init__(self):
        self._boundaries = []
        self._pre_subpackages = []
        self._post_subpackages = []

    def _ensure_init(self):
        # subclasses that forget super().__init__() still get working containers
        if "_boundaries" not in self.__dict__:
            self._boundaries = []
            self._pre_subpackages = []
            self._post_subpackages = []

    # -- required -------------------------------------------------------------------------
    def label(self):
        """Package name for diagnostics and restart groups (default: the class name)."""
        return type(self).__name__

    def register_state(self, db, state):
        """Enrol state fields (by reference) and their update policies in ``state``."""
        raise NotImplementedError(f"package {self.label()!r} must implement register_state")

    def register_derivatives(self, db, derivs):
        """Enrol derivative, replacement and scratch data in ``derivs``."""
        raise NotImplementedError(f"package {self.label()!r} must implement register_derivatives")

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        """Fill this package's derivative fields from the current state."""
        raise NotImplementedError(f"package {self.label()!r} must implement evaluate_derivatives")

    def dt(self, db, state, derivs, t):
        """Vote on the explicit time step: ``(dt, reason)``. A non-positive vote abstains."""
        raise NotImplementedError(f"package {self.label()!r} must implement dt")

    # -- implicit ---------------------------------------------------------------------------
    def dt_implicit(self, db, state, derivs, t):
        """Vote on the implicit time step: ``(dt, reason)``, a bound no implicit step exceeds.

        The default abstains (``(0.0, "no implicit vote")``): the package's explicit
        :meth:`dt` is the baseline of the implicit step, not a bound on it.
        """
        return 0.0, "no implicit vote"

    def max_residual(self, db, state1, state0, tol):
        """Largest residual of this package's implicit unknowns: ``(residual, reason)``.

        Raises
        ------
        PhysicsError
            By default: the package does not support implicit advancement.
        """
        raise PhysicsError(
            f"package {self.label()!r} does not support implicit integration "
            "(it does not implement max_residual)"
        )

    def implicit_jacobian(self, db, state, derivs, boundaries=()):
        """This package's Jacobian, or an approximation of it, for preconditioning
        implicit solves (``boundaries``: the integrator's, in the order they made the
        ghosts).

        Optional: ``{state key: scipy.sparse matrix}``, for a scalar field, the
        derivatives of this package's rate of the field's internal values by those values
        (``n_internal`` square), or by the values of every row of the node list
        (``n_internal`` by ``num_nodes``: the ghost columns of another MPI rank's nodes
        then couple the ranks, :meth:`DistributedBoundary.ghost_sources
        <spheral.boundaries.DistributedBoundary.ghost_sources>`; other ghost columns are
        not used). ``BackwardEuler`` sums the packages' matrices per field and
        preconditions its Krylov solves with the sparse LU of ``I - beta dt J``. The
        default offers none (``None``).
        """
        return None

    # -- optional hooks (no-op defaults) ------------------------------------------------
    def initialize_problem_startup(self, db):
        """Once, before the first step: allocate package-owned fields."""

    def initialize_problem_startup_dependencies(self, db, state, derivs):
        """Once, after all packages' startup: compute derived start-up data (e.g. pressure)."""

    def pre_step_initialize(self, db, state, derivs):
        """Once at the beginning of each step."""

    def initialize(self, t, dt, db, state, derivs):
        """Before each derivative evaluation. Return True to request a ghost refresh."""
        return False

    def finalize_derivatives(self, t, dt, db, state, derivs):
        """After every package evaluated derivatives."""

    def post_state_update(self, t, dt, db, state, derivs):
        """After each state update. Return True to request a ghost refresh."""
        return False

    def finalize(self, t, dt, db, state, derivs):
        """Once at the end of a completed step."""

    def apply_ghost_boundaries(self, state, derivs):
        """Refresh ghost values of package data the generic field pass does not cover."""

    def enforce_boundaries(self, state, derivs):
        """Apply boundary constraints to package data after updates."""

    # -- data kept between calls ----------------------------------------------------------
    def save_cache(self):
        """What this package keeps between calls outside the registered State and reads
        later (the dt votes of its last derivative evaluation, say), as one object.

        The rule for such data: it either lives in registered State (and is restored with
        it), or the package overrides this hook and :meth:`restore_cache`. The integrator
        calls ``save_cache`` at the beginning of each step and ``restore_cache`` with its
        result after every failed try, so that the retry sees what the beginning of the
        step saw, not what a failed (or a rejected implicit candidate's) evaluation left.
        The default keeps nothing.
        """
        return None

    save_cache._spheral_default = True

    def restore_cache(self, saved):
        """Put back what :meth:`save_cache` returned (see there)."""

    # -- restart ------------------------------------------------------------------------
    def restart_fields(self):
        """Package-owned durable data to store in restart files: mapping name -> Field/array."""
        return {}

    # -- boundaries and subpackages ------------------------------------------------------------
    def append_boundary(self, boundary):
        """Attach a boundary condition; the integrator gathers the unique set over packages."""
        self._ensure_init()
        if boundary not in self._boundaries:
            self._boundaries.append(boundary)
        return boundary

    def prepend_boundary(self, boundary):
        self._ensure_init()
        if boundary not in self._boundaries:
            self._boundaries.insert(0, boundary)
        return boundary

    def clear_boundaries(self):
        self._ensure_init()
        self._boundaries.clear()

    @property
    def boundaries(self):
        self._ensure_init()
        return tuple(self._boundaries)

    def have_boundary(self, boundary):
        return boundary in self.boundaries

    def pre_subpackages(self):
        """Packages the integrator runs right before this one (e.g. artificial viscosity)."""
        self._ensure_init()
        return list(self._pre_subpackages)

    def post_subpackages(self):
        """Packages the integrator runs right after this one (e.g. smoothing-scale update)."""
        self._ensure_init()
        return list(self._post_subpackages)

    def __repr__(self):
        return f"<{type(self).__name__} {self.label()!r}>"
