"""Integrator: the shared step skeleton every time-integration method runs on.

Spheral splits a time step between two methods (Spheral's step ownership):

``Integrator.step(max_time)``
    The public entry point, owned by this base class. It gathers the packages'
    connectivity needs, creates ghost nodes every ``update_boundary_frequency`` cycles,
    builds the transient :class:`~spheral.State` and :class:`~spheral.StateDerivatives`,
    applies the ghost boundaries, and tries the concrete step up to ten times, halving
    ``dt_multiplier`` after each rejected try.
``Integrator._step(max_time, state, derivs) -> bool``
    The numerical method, owned by each subclass: it selects dt, orders the derivative
    evaluations and ``State.update`` calls, rejects a trial whose new dt vote is too
    small, and advances the clock on success. It drives the packages only through the
    hooks below (``pre_step_initialize``, ``select_dt``, ``compute_derivatives`` ...).

Failure is atomic: the base step takes one owned snapshot of the state at its start
(``state.copy(); snapshot.copy_state()``) and puts it back (``state.assign(snapshot)``)
before every retry and whenever anything raises, together with the clock; a step that
cannot be completed raises :class:`~spheral.StepFailedError`.

Snapshots are kept from step to step and refilled in place
(:meth:`~spheral.StateBase.copy_state_from`), so once the shapes have settled a step
allocates no copies of the state.
"""

import math
import time
import warnings

from .. import parallel
from ..boundaries.distributed import agreed, domain_boundary, fail_together
from ..database import DataBase
from ..errors import (
    DomainError,
    InitialStateError,
    NonFiniteError,
    StepFailedError,
    ValidationError,
)
from ..physics.base import Physics, hook_writes_problems
from ..state import State, StateDerivatives
from ._dt import DtSelection
from ._ghosts import GhostsAndConnectivity
from ._hooks import PackageHooks
from ._initial import check_initial_state
from ._params import TimeControl
from ._stats import IntegratorStats
from ._warnings import SpheralWarning, TimeStepWarning

__all__ = ["Integrator", "MAX_TRIES"]

#: Tries of the concrete step per call of :meth:`Integrator.step` (Spheral: 10).
MAX_TRIES = 10

_perf = time.perf_counter

# hooks whose package overrides may change the state before a method's restore point
_STATE_CHANGING_HOOKS = ("pre_step_initialize", "initialize", "finalize_derivatives")


def _overrides(package, hook):
    return getattr(type(package), hook, None) is not getattr(Physics, hook)


def _hook_writes(packages, known):
    """Union of the ``hook_writes`` of the packages overriding a state-changing hook, or
    None if one of them does not declare it (it may write any field). ``known``: the
    State's field names; a declared name outside them is an error (a misspelt name would
    leave the real field out of the restore point)."""
    names = set()
    for p in packages:
        if not any(_overrides(p, h) for h in _STATE_CHANGING_HOOKS):
            continue
        declared = getattr(p, "hook_writes", None)
        if declared is None:
            return None
        problems = hook_writes_problems(declared, known)
        if problems:
            try:
                label = p.label()
            except Exception:
                label = type(p).__name__
            raise ValidationError(f"package {label!r}: hook_writes " + "; ".join(problems))
        names.update(declared)
    return names


class Integrator(PackageHooks, GhostsAndConnectivity, DtSelection):
    """Base class of the time integrators: package list, clock, dt selection, retries, hooks.

    Subclasses implement :meth:`_step` and describe themselves with class data (Dedalus
    style), which the tests and the command line read:

    ``name``
        Registry name (the class name; the ``spheral.integrators`` entry point).
    ``order``
        Expected order of convergence in dt on smooth problems.
    ``derivative_evaluations_per_step``
        Derivative evaluations of an accepted step (``None`` when it varies).
    ``implicit``
        True for methods that solve for the end-of-step state.
    ``checks_dt``
        True if the method re-votes dt at a trial stage and may reject the step.
    ``adaptive``
        True if the accuracy is set by an error tolerance inside each step rather than by
        dt (CVODEIntegrator); ``order`` then says nothing about convergence in dt.

    Parameters
    ----------
    db : DataBase
        The node lists to advance.
    packages : iterable of Physics, optional
        Appended in order with :meth:`append_physics_package` (their pre- and
        post-subpackages are inserted around them).
    dt_min : float, optional
        Smallest allowed dt (default 0).
    dt_max : float, optional
        Largest allowed dt (default ``inf``; Spheral: the largest double).
    dt_growth : float, optional
        dt may grow by at most this factor per step (default 2).
    dt_check_frac : float, optional
        A trial stage whose new dt vote is below ``dt_check_frac * dt`` rejects the step
        (default 0.5).
    allow_dt_check : bool, optional
        Enable that check (default True; Spheral: False, a deliberate change).
    dt_check_multiplier : bool, optional
        Whether the check's new vote carries the retry multiplier, as ``select_dt`` applies
        it (default True: Spheral's rule). Then a retry halves both sides of
        the comparison, and a step whose new vote does not shrink with dt (an event inside
        the step, or a first step whose starting vote had no derivatives behind it) is
        rejected every time until the last try, which goes unchecked at 1/512 of its dt.
        False compares the packages' own new vote with the dt of the try, so the halved
        retries pass once dt is within ``vote / dt_check_frac``.
    clamp_dt_min : bool, optional
        What a package vote below ``dt_min`` does: False (default) fails the step with a
        :class:`~spheral.TimeStepError` naming the votes (the solution has blown up, or
        ``dt_min`` is too large); True raises dt to ``dt_min``, as Spheral does (a step
        longer than the packages allow). Deliberate change from Spheral.
    update_boundary_frequency : int, optional
        Create ghost nodes (and rebuild connectivity) every this many cycles (default 1).
    redistribute_every : int, optional
        For a problem divided between MPI ranks (:func:`spheral.parallel.distribute`):
        divide the nodes again as they lie every this many cycles, at the beginning of the
        step (default 0: never). What the method keeps between steps in node order
        (CheapSynchronousRK2's midpoint derivatives) moves with the nodes.
    rigorous_boundaries : bool, optional
        Recreate ghosts and rebuild connectivity at every ghost refresh, i.e. before every
        staged derivative evaluation, instead of once per step (Spheral's
        ``rigorousBoundaries``; default False).
    cull_ghost_nodes : bool, optional
        After creating ghosts and connectivity, drop the ghosts no internal node is paired
        with (:func:`spheral.boundaries.cull_ghost_nodes`; the pairs are the same, so are
        the results), unless some package needs ghost, overlap or intersection
        connectivity or some boundary does not allow it (``allow_ghost_culling``)
        (Spheral's ``cullGhostNodes``). Default False, where Spheral's is True: here the
        neighbour search and the pair passes already spend little on unpaired ghosts.
        ``benchmarks/bench_culling.py`` measures both side by side: with culling, a 3D Noh
        octant ran 1% faster (with a third of the ghosts), a 1D Noh run with one wall
        10% slower.
    last_dt : float, optional
        dt of the previous step, the base of the growth limit (default ``inf``: no
        previous step, so the first step is not growth-limited).
    current_time : float, optional
        Start time (default 0).
    current_cycle : int, optional
        Start cycle (default 0).
    check_contracts : bool, optional
        Run :func:`spheral.plugins.check` on the package list when packages are appended
        (default True).

    Attributes
    ----------
    db : DataBase
    packages : tuple of Physics
        Execution order.
    dt_multiplier : float
        Retry factor applied to the selected dt (1 outside retries).
    dt_limiter, dt_reason : str or None
        Label of the package (or ``"integrator"``) whose vote or bound limited the last
        selected dt, and its reason.
    stats : IntegratorStats
        Work counters and per-phase wall times (see :mod:`spheral.integrators._stats`).
    require_connectivity, require_ghost_connectivity, require_overlap_connectivity, require_intersection_connectivity : bool
        Connectivity needs gathered from the packages at the start of each step.

    Raises
    ------
    ValidationError
        For a parameter outside its allowed range (the message names parameter, owner,
        allowed values and the value given).

    Notes
    -----
    :meth:`select_dt` follows Spheral's ``Integrator::selectDt``:

    .. math::

        \\Delta t = \\mathrm{clamp}\\Big(\\min\\big(m \\min_p^{+} \\Delta t_p,\\;
        g\\,\\Delta t_\\mathrm{last}\\big),\\; \\Delta t_\\mathrm{min},\\;
        \\Delta t_\\mathrm{max}\\Big)

    with :math:`\\min^{+}` the smallest positive package vote (votes above
    :math:`\\Delta t_\\mathrm{max}` are ignored), :math:`m` the retry multiplier and
    :math:`g` the growth factor; both bounds are first reduced to the time left before
    ``max_time``, so the last step lands on it exactly. Under MPI the result is the minimum
    over the ranks.

    Examples
    --------
    >>> integ = sph.SynchronousRK2(db, [hydro], dt_max=0.1)        # doctest: +SKIP
    >>> while integ.current_time < 1.0:                            # doctest: +SKIP
    ...     integ.step(1.0)
    """

    name = "Integrator"
    order = None
    #: Relative tolerance of the domain check after each update (``_check_domain``;
    #: default 1e-10), or None (no check, as in Spheral). A thermal energy outside the
    #: equation of state's domain by at most this times the field's largest magnitude on
    #: its node list is round-off: it is set to the edge and counted in
    #: ``stats["domain_clamps"]``. Further outside, or any density that is not positive,
    #: the update is a failed try (DomainError), retried with a smaller dt like a
    #: non-finite value; after the last try the StepFailedError names the field, node
    #: list and nodes. Deliberate change from Spheral, which lets such values through. It
    #: rests on the compatible energy's "predicted" split (SPH's default), which keeps the
    #: thermal energy >= 0 where the split by the step's beginning energies does not (a
    #: cold start).
    domain_tolerance = 1e-10
    #: A try whose update produces NaN or infinity (:class:`~spheral.NonFiniteError`) is a
    #: failed try, retried with half the multiplier like a rejected one, and after the
    #: last try the StepFailedError names the field, node list and nodes (True, the
    #: default). False keeps Spheral's behaviour: the step fails at the first such try.
    retry_nonfinite = True
    derivative_evaluations_per_step = None
    implicit = False
    checks_dt = False
    adaptive = False

    dt_min = TimeControl()
    dt_max = TimeControl()
    dt_growth = TimeControl()
    dt_check_frac = TimeControl()
    allow_dt_check = TimeControl()
    update_boundary_frequency = TimeControl()
    rigorous_boundaries = TimeControl()
    cull_ghost_nodes = TimeControl()
    clamp_dt_min = TimeControl()
    dt_check_multiplier = TimeControl()
    redistribute_every = TimeControl()
    last_dt = TimeControl()
    current_time = TimeControl()
    current_cycle = TimeControl()
    dt_multiplier = TimeControl()
    check_contracts = TimeControl()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "name" not in cls.__dict__:
            cls.name = cls.__name__

    def __init__(self, db, packages=(), *, dt_min=0.0, dt_max=math.inf, dt_growth=2.0,
                 dt_check_frac=0.5, allow_dt_check=True, update_boundary_frequency=1,
                 rigorous_boundaries=False, cull_ghost_nodes=False, last_dt=math.inf,
                 current_time=0.0, current_cycle=0, check_contracts=True, clamp_dt_min=False,
                 dt_check_multiplier=True, redistribute_every=0):
        if not isinstance(db, DataBase):
            raise ValidationError(
                f"{type(self).__name__}: parameter 'db' must be a spheral.DataBase, got "
                f"{type(db).__name__}")
        self.db = db
        self.dt_max = dt_max
        self.dt_min = dt_min
        self.dt_growth = dt_growth
        self.dt_check_frac = dt_check_frac
        self.allow_dt_check = allow_dt_check
        self.update_boundary_frequency = update_boundary_frequency
        self.rigorous_boundaries = rigorous_boundaries
        self.cull_ghost_nodes = cull_ghost_nodes
        self.clamp_dt_min = clamp_dt_min
        self.dt_check_multiplier = dt_check_multiplier
        self.redistribute_every = redistribute_every
        self._divided_at = None      # the cycle of the last redistribution
        self._domain = None          # the DataBase's DistributedBoundary (each step)
        self.last_dt = last_dt
        self.current_time = current_time
        self.current_cycle = current_cycle
        self.dt_multiplier = 1.0
        self.check_contracts = check_contracts
        self.dt_limiter = None
        self.dt_reason = None
        self.stats = IntegratorStats()
        self.require_connectivity = False
        self.require_ghost_connectivity = False
        self.require_overlap_connectivity = False
        self.require_intersection_connectivity = False
        self._packages = []
        self._hooks_change_state = False
        self._boundaries = ()
        self._state0 = None          # the owned beginning-of-step snapshot during a step
        self._caches0 = []           # (package, Physics.save_cache()) at the step's beginning
        self._cached_packages = ()
        self._step_t0 = None         # clock at the beginning of the current try
        self._max_time = None
        self._lands = False          # the selected dt ends the step at max_time
        self._checking = False       # the dt check is active for the current try
        self._check_vote = None      # (label, reason) of the last vote that rejected a try
        self._dt_choice = (None, None, None)
        self._where = None           # (hook, package) being run, for error messages
        self._force_ghost_reset = False
        self._initial_checked = False  # the state of the first step was checked
        self._last_votes = []        # (package, vote, reason) of the last dt selection
        self._failure_cause = None   # exception behind the last failed try, if any
        self._failure_where = ""     # where it was raised
        self._eos_floors = False     # some EOS has a thermal-energy floor (_gather_requirements)
        self._ghosts0 = ()
        self._snapshots = {}         # slot -> owned snapshot refilled every step
        packages = list(packages) if not isinstance(packages, Physics) else [packages]
        for p in packages:
            self._append(p, quiet=False)
        self._package_list_changed()
        if packages:
            self._run_contract_check(packages[-1])

    # -- packages ----------------------------------------------------------------------------
    @property
    def packages(self):
        """The physics packages in execution order (subpackages included)."""
        return tuple(self._packages)

    def have_physics_package(self, package):
        """True if ``package`` (by identity) is in :attr:`packages`."""
        return any(p is package for p in self._packages)

    def _append(self, package, quiet):
        if not isinstance(package, Physics):
            raise ValidationError(
                f"{type(self).__name__}: physics packages must be spheral.Physics instances, "
                f"got {type(package).__name__}")
        if self.have_physics_package(package):
            if not quiet:
                warnings.warn(
                    f"{type(self).__name__}: package {package.label()!r} is already in the "
                    "package list; not appended twice", SpheralWarning, stacklevel=4)
            return
        for sub in package.pre_subpackages():
            self._append(sub, quiet=True)
        if self.have_physics_package(package):  # a subpackage listed it (cycle)
            return
        cfl = getattr(package, "cfl", None)
        if (not self.implicit and isinstance(cfl, (int, float)) and not isinstance(cfl, bool)
                and cfl > 1.0):
            warnings.warn(
                f"{type(self).__name__}: package {package.label()!r} has a Courant factor "
                f"cfl = {cfl!r} > 1; an explicit method is unstable there (its dt votes allow "
                "steps longer than a signal crosses a smoothing length)", SpheralWarning,
                stacklevel=4)
        self._packages.append(package)
        for sub in package.post_subpackages():
            self._append(sub, quiet=True)

    def append_physics_package(self, package):
        """Append ``package`` with its pre- and post-subpackages around it.

        The package list is the execution order: every pre-subpackage (recursively) right
        before the package, every post-subpackage right after. A package already in the
        list is not appended again (a warning says so for the package passed here).
        When ``check_contracts`` is set, the whole list is then checked with
        :func:`spheral.plugins.check` (see :meth:`_check_package`).

        Raises
        ------
        ValidationError
            ``package`` is not a :class:`~spheral.Physics`.
        ContractError
            The package list's state, derivatives and policies do not fit together.
        """
        before = list(self._packages)
        self._append(package, quiet=False)
        self._package_list_changed()
        try:
            self._run_contract_check(package)
        except Exception:
            self._packages = before
            self._package_list_changed()
            raise

    def reset_physics_packages(self, packages):
        """Replace the package list (Spheral's ``resetPhysicsPackages``), checked as a whole."""
        before = list(self._packages)
        self._packages = []
        try:
            for p in packages:
                self._append(p, quiet=False)
            self._package_list_changed()
            if self._packages:
                self._run_contract_check(self._packages[-1])
        except Exception:
            self._packages = before
            self._package_list_changed()
            raise

    def _package_list_changed(self):
        self._snapshots = {}
        self._writes_cache = None
        self._hooks_change_state = any(
            _overrides(p, h) for p in self._packages for h in _STATE_CHANGING_HOOKS)
        # the packages with an apply_ghost_boundaries hook of their own
        self._ghost_hooks = tuple(
            p for p in self._packages if _overrides(p, "apply_ghost_boundaries"))

    def _stage_writes(self, state):
        """Field names the packages' state-changing hooks may have written since the
        beginning of the step, or None if some package does not say (see
        :attr:`Physics.hook_writes`)."""
        keys = tuple(state.sorted_keys())
        cached = self._writes_cache
        if cached is None or cached[0] != keys:
            # the same for the same registered keys while the package list stays
            cached = self._writes_cache = (keys, _hook_writes(self._packages,
                                                              state.field_names()))
        return cached[1]

    def _run_contract_check(self, package):
        if self.check_contracts:
            self._check_package(package)

    def _check_package(self, package):
        """Contract check run when ``package`` was appended: the single hook point.

        Checks the *whole* current package list (cross-package conventions such as a
        gravity package's ``"delta velocity gravity"`` feeding the hydro velocity policy
        are only visible together) with :func:`spheral.plugins.check`, if that function
        exists. Append a package that only contributes derivatives after the package whose
        policy consumes them, or pass them together to the constructor.
        """
        try:
            from ..plugins import check as contract_check
        except ImportError:  # the plugin registry is optional
            return
        contract_check(list(self._packages), self.db)

    # -- the public step ------------------------------------------------------------------------
    def step(self, max_time):
        """Advance one step, not past ``max_time``; returns True.

        Parameters
        ----------
        max_time : float
            The step ends at ``max_time`` exactly if the selected dt reaches it.

        Returns
        -------
        bool
            True: the step was taken (a step that cannot be taken raises).

        Raises
        ------
        ValidationError
            ``max_time`` is not a number greater than :attr:`current_time`.
        InitialStateError
            At the first call: the state does not describe a physical start (see
            :mod:`spheral.integrators._initial`); nothing was changed.
        StepFailedError
            A package or policy raised, a value became NaN/inf, or every try was rejected.
            The state, clock and multiplier are as they were before the call; the cause is
            chained.
        """
        start = _perf()
        max_time = self._check_max_time(max_time)
        if not self._initial_checked:
            self._check_initial_state()
            self._initial_checked = True
        self._max_time = max_time
        self._check_vote = None
        self._failure_cause = None
        clock = (self._current_time, self._current_cycle, self._last_dt, self._dt_multiplier)
        db = self.db
        conn0 = (db.connectivity_map, db.connectivity_options)
        state, success = None, False
        try:
            state, derivs = self._begin_step()
            # the beginning of the step is after the ghost and connectivity set-up: retries
            # and failures restore this connectivity, which numbers the current ghosts
            conn0 = (db.connectivity_map, db.connectivity_options)
            success = self._tries(max_time, state, derivs, clock, conn0)
        except BaseException as exc:
            self._fail_step(exc, state, clock, conn0, start)
        if not success:
            self._restore_clock(clock, multiplier=True)
            self._end_step()
            self.stats["seconds"] += _perf() - start
            error = StepFailedError(
                f"{self.name}: step {clock[1]} from t={clock[0]!r} failed {MAX_TRIES} tries "
                f"({self._failure_reason()}); the state was restored to the beginning of the "
                "step")
            fail_together(self.db, error)
            raise error from self._failure_cause
        self._after_success()
        self._end_step()
        self.stats["steps"] += 1
        self.stats["seconds"] += _perf() - start
        return True

    def _begin_step(self):
        """Ghosts and connectivity as the cycle needs, the step's State and StateDerivatives
        with their ghosts refreshed, and the beginning-of-step snapshot."""
        ps = self.stats["phase_seconds"]
        if (self._redistribute_every and self._current_cycle > 0
                and self._current_cycle % self._redistribute_every == 0
                and self._current_cycle != self._divided_at
                and domain_boundary(self.db) is not None):
            self._redistribute()
        self._gather_requirements()
        if self._rigorous_boundaries:
            pass  # apply_ghost_boundaries below recreates ghosts and connectivity
        elif (self._current_cycle % self._update_boundary_frequency == 0
              or self._force_ghost_reset):
            self._set_ghost_nodes()
        elif self._connectivity_stale():
            self._update_connectivity()
        t0 = _perf()
        self._where = ("register_state/register_derivatives", None)
        state = State(self.db, self._packages)
        derivs = StateDerivatives(self.db, self._packages)
        self._where = None
        ps["setup"] += _perf() - t0
        self.apply_ghost_boundaries(state, derivs)
        t0 = _perf()
        self._state0 = self._reused_snapshot("beginning of step", state)
        self._caches0 = [(p, p.save_cache()) for p in self._cached_packages]
        self._ghosts0 = tuple(nl.n_ghost for nl in self.db.node_lists)
        self.stats["snapshots"] += 1
        ps["snapshot"] += _perf() - t0
        return state, derivs

    def _check_initial_state(self):
        # on a divided problem every rank learns of another's refusal (its nodes are its own)
        domain = domain_boundary(self.db)
        with agreed(None if domain is None else domain.comm, lambda r, what: InitialStateError(
                f"the initial state of MPI rank {r} is refused: {what}")):
            check_initial_state(self.db, self.boundaries)

    def _redistribute(self):
        """Divide the nodes between the MPI ranks again as they now lie
        (:func:`spheral.parallel.distribute`): what the method keeps in node order moves
        with the nodes (:meth:`_node_arrays`), or is dropped (:meth:`forget_history`) when
        it cannot, and the ghosts are made anew."""
        t0 = _perf()
        carried = self._node_arrays()
        parallel.distribute(self.db, carry=carried)
        self._divided_at = self._current_cycle
        if carried is None:
            self.forget_history()
        else:
            self._set_node_arrays(carried)
        self._force_ghost_reset = True
        self.stats["redistributions"] += 1
        self.stats["phase_seconds"]["boundaries"] += _perf() - t0

    def forget_history(self):
        """Drop what the method keeps between steps in node order (nothing here; the
        methods that keep something, such as CheapSynchronousRK2's midpoint derivatives,
        say what)."""

    def _node_arrays(self):
        """What the method keeps between steps over the internal nodes, ``{node list name:
        {label: array}}``, for a redistribution to carry with the nodes (None: it keeps
        something it cannot hand out, and :meth:`forget_history` drops it instead)."""
        return {}

    def _set_node_arrays(self, carried):
        """Take back :meth:`_node_arrays` after a redistribution moved them."""

    def _tries(self, max_time, state, derivs, clock, conn0):
        """Up to MAX_TRIES tries of the concrete step, each from the beginning state with
        half the previous multiplier; True once one is accepted."""
        stats = self.stats
        for attempt in range(1, MAX_TRIES + 1):
            self._checking = self._allow_dt_check and attempt < MAX_TRIES
            if attempt == MAX_TRIES and self._allow_dt_check and self._check_vote:
                self._warn_unchecked_try()
            self._step_t0 = self._current_time
            stats["tries"] += 1
            self._failure_cause = None
            try:
                if self._step(max_time, state, derivs):
                    return True
            except (DomainError, NonFiniteError) as exc:
                # an update left the equation of state's domain (domain_tolerance) or
                # produced NaN/inf: a failed try, retried with a smaller dt unless
                # retry_nonfinite is off (then the step fails at once, as in Spheral)
                if isinstance(exc, NonFiniteError) and not self.retry_nonfinite:
                    raise
                self._failure_cause = exc
                self._failure_where = self._describe_where()
            stats["rejected_steps"] += 1
            self._restore(state, clock, conn0, multiplier=False)
            self._after_rejection(attempt)
            if self._domain is not None:
                # every rank of a divided problem recreates its ghosts, or none does
                self._force_ghost_reset = bool(parallel.allreduce_max(
                    int(self._force_ghost_reset)))
            if self._force_ghost_reset:
                self.set_ghost_nodes()
                self.apply_ghost_boundaries(state, derivs)
        return False

    def _fail_step(self, exc, state, clock, conn0, start):
        """Put the beginning of the step back after ``exc`` and raise StepFailedError (or
        ``exc`` itself when it is not an Exception: KeyboardInterrupt, SystemExit)."""
        where = self._describe_where()
        restore_error = None
        if state is not None and self._state0 is not None:
            try:
                self._restore(state, clock, conn0, multiplier=True)
            except Exception as rexc:  # pragma: no cover - defensive
                restore_error = rexc
        else:
            self._restore_clock(clock, multiplier=True)
        self._end_step()
        self.stats["seconds"] += _perf() - start
        if not isinstance(exc, Exception):
            raise exc
        restored = ("the state was restored to the beginning of the step"
                    if restore_error is None else
                    f"restoring the beginning state also failed ({restore_error!r})")
        error = StepFailedError(
            f"{self.name}: step {clock[1]} from t={clock[0]!r} failed{where}: "
            f"{type(exc).__name__}: {exc}; {restored}")
        fail_together(self.db, error)        # the other ranks of a divided problem
        raise error from exc

    def _step(self, max_time, state, derivs):
        """Take one try of the concrete method; return False to reject it.

        Subclasses implement this. The beginning-of-step snapshot is restored by the base
        step after a rejection, so a rejecting method only returns False.
        """
        raise NotImplementedError(f"{type(self).__name__} must implement _step(max_time, state, derivs)")

    def _check_max_time(self, max_time):
        try:
            m = float(max_time)
        except (TypeError, ValueError):
            raise ValidationError(
                f"{self.name}.step: parameter 'max_time' must be a number greater than "
                f"current_time ({self._current_time!r}), got {max_time!r}") from None
        if not m > self._current_time:
            raise ValidationError(
                f"{self.name}.step: parameter 'max_time' must be a number greater than "
                f"current_time ({self._current_time!r}), got {max_time!r}")
        return m

    def _after_rejection(self, attempt):
        self._dt_multiplier = 0.5 * self._dt_multiplier

    def _after_success(self):
        self._dt_multiplier = 1.0

    def _failure_reason(self):
        if self._failure_cause is not None:
            exc = self._failure_cause
            return f"the last try failed{self._failure_where}: {type(exc).__name__}: {exc}"
        if self._check_vote is not None:
            label, reason = self._check_vote
            return f"last rejected by the dt vote of package {label!r}: {reason}"
        return "the concrete step reported failure"

    def _warn_unchecked_try(self):
        label, reason = self._check_vote
        warnings.warn(
            f"{self.name}: step {self._current_cycle} at t={self._current_time!r} was rejected "
            f"{MAX_TRIES - 1} times by the dt check (limiting package {label!r}: {reason}); "
            f"taking it with dt_multiplier={self._dt_multiplier!r} and no dt check",
            TimeStepWarning, stacklevel=3)

    def _describe_where(self):
        if self._where is None:
            return ""
        hook, pkg = self._where
        if pkg is None:
            return f" in {hook}"
        try:
            label = pkg.label()
        except Exception:
            label = type(pkg).__name__
        return f" in {hook} of package {label!r}"

    def _end_step(self):
        self._state0 = None
        self._caches0 = []
        self._checking = False
        self._step_t0 = None
        self._where = None
        self._max_time = None

    def _restore_clock(self, clock, multiplier):
        self._current_time, self._current_cycle, self._last_dt = clock[:3]
        if multiplier:
            self._dt_multiplier = clock[3]

    def _restore(self, state, clock, conn0, multiplier):
        """Put the beginning-of-step values, clock and connectivity back."""
        snap = self._state0
        db = self.db
        if tuple(nl.n_ghost for nl in db.node_lists) != self._ghosts0:
            # ghosts were recreated mid-step (rigorous boundaries): restore the layout the
            # snapshot was taken with and recreate ghosts before the next use
            for nl, n in zip(db.node_lists, self._ghosts0):
                nl.set_ghost_count(n)
            self._force_ghost_reset = True
        state.time_advance_only = False
        state.assign(snap)
        for p, saved in self._caches0:
            p.restore_cache(saved)
        if db.connectivity_map is not conn0[0] or db.connectivity_options != conn0[1]:
            db.connectivity_map, db.connectivity_options = conn0
        self._restore_clock(clock, multiplier)

    def finish_step(self, t, dt):
        """Advance the clock after an accepted step from ``t`` by ``dt``."""
        self._current_cycle += 1
        self._current_time = self._max_time if self._lands else t + dt
        self._last_dt = dt

    def step_end_time(self, t, dt):
        """The time at the end of the step from ``t`` (``max_time`` exactly when landing)."""
        return self._max_time if self._lands else t + dt

    def complete_full_update(self, state, derivs, t, dt):
        """Update from ``t`` by the full ``dt`` with ``derivs``, then end the step.

        The common tail of ForwardEuler and the RK2 methods: the state update, the clock at
        the end time, post-update hooks and ghosts, ``post_step_finalize``, boundary
        enforcement, and the clock advance. Returns True (the step was taken).
        """
        self.update_state(state, derivs, dt, t, dt)
        t1 = self.step_end_time(t, dt)
        self.current_time = t1
        self.after_state_update(t1, dt, state, derivs)
        self.post_step_finalize(t1, dt, state, derivs)
        self.enforce_boundaries(state, derivs)
        self.finish_step(t, dt)
        return True

    # -- restart ----------------------------------------------------------------------------------
    def dump_state(self):
        """The integrator's clock and time controls as a plain dict (Spheral ``dumpState``)."""
        return {
            "class": type(self).__name__,
            "current_time": self._current_time,
            "current_cycle": self._current_cycle,
            "last_dt": self._last_dt,
            "dt_multiplier": self._dt_multiplier,
            "dt_min": self._dt_min,
            "dt_max": self._dt_max,
            "dt_growth": self._dt_growth,
            "dt_check_frac": self._dt_check_frac,
            "allow_dt_check": self._allow_dt_check,
            "update_boundary_frequency": self._update_boundary_frequency,
            "rigorous_boundaries": self._rigorous_boundaries,
            "cull_ghost_nodes": self._cull_ghost_nodes,
            "clamp_dt_min": self._clamp_dt_min,
            "dt_check_multiplier": self._dt_check_multiplier,
        }

    def restore_dump(self, values):
        """Set the clock and time controls from :meth:`dump_state` output (validated)."""
        unknown = sorted(set(values) - set(self.dump_state()))
        if unknown:
            raise ValidationError(f"{self.name}.restore_dump: unknown entries {unknown}")
        for k, v in values.items():
            if k != "class":
                setattr(self, k, v)

    def __repr__(self):
        return (f"{type(self).__name__}(t={self._current_time!r}, cycle={self._current_cycle}, "
                f"packages={[p.label() for p in self._packages]})")
