"""The package hooks of the Integrator: each calls every package in execution order.

Spec, "Integrator Base Object": concrete integrators drive the packages only through these
(``pre_step_initialize``, ``initialize_derivatives``, ``evaluate_derivatives``,
``finalize_derivatives``, ``post_state_update``, ``post_step_finalize``), plus the
combined stage helpers and restore points built on them. Each hook records which package
it is running (for error messages) and adds its wall time to ``stats["phase_seconds"]``.
"""

import time

import numpy as np

from .._kernels import _policy_ops as _ops
from ..boundaries.distributed import wait_or_abort
from ..errors import DomainError, NonFiniteError, PhysicsError
from ..field import Field
from ..field_names import KEY_SEPARATOR
from ..field_names import HydroFieldNames as HFN

__all__ = ["PackageHooks"]

_perf = time.perf_counter
_RHO = HFN.mass_density + KEY_SEPARATOR
_EPS = HFN.specific_thermal_energy + KEY_SEPARATOR
_TINY = 5e-324      # the smallest positive double: rho < it means rho <= 0


def eos_floor(eos):
    """The thermal-energy floor of ``eos`` (``specific_thermal_energy_floor()``), or None."""
    floor = getattr(eos, "specific_thermal_energy_floor", None)
    return None if floor is None else floor()


def _domain_error(field, nl, lo, hi, wanted):
    v = field.values
    bad = np.flatnonzero(~((v >= lo) & (v <= hi)))
    raise DomainError(
        f"the update left {field.name!r} of node list {nl.name!r} outside the equation of "
        f"state's domain ({field.name} {wanted}) at {bad.size} node(s), first indices "
        f"{bad[:8].tolist()}, values {v[bad[:4]].tolist()}")


def _agree(domain, code, failure):
    """The largest ``code`` over the ranks of a divided problem: a non-blocking reduction,
    which a failed rank gives up on after the failure wait, ending the job with its error
    (:func:`spheral.boundaries.distributed.wait_or_abort`)."""
    from mpi4py import MPI

    comm = domain.comm
    send = np.array([code], dtype=np.int64)
    out = np.zeros(1, dtype=np.int64)
    req = comm.Iallreduce(send, out, op=MPI.MAX)
    if failure is None:
        req.Wait()
    else:
        wait_or_abort(comm, req, failure)
    return int(out[0])


class PackageHooks:
    """Mixin of :class:`~spheral.integrators.Integrator`: package hooks and restore points."""

    # -- package hooks ----------------------------------------------------------------------------
    def pre_step_initialize(self, state, derivs):
        """Call ``pre_step_initialize`` of every package, once per try."""
        t0 = _perf()
        db = self.db
        for p in self._packages:
            self._where = ("pre_step_initialize", p)
            p.pre_step_initialize(db, state, derivs)
        self._where = None
        self.stats["phase_seconds"]["hooks"] += _perf() - t0

    def initialize_derivatives(self, t, dt, state, derivs):
        """Zero the node lists' work fields, call every package's ``initialize``, and
        refresh ghosts if any package asks (it returns True)."""
        t0 = _perf()
        db = self.db
        for nl in db.node_lists:
            nl.work.zero()
        refresh = False
        for p in self._packages:
            self._where = ("initialize", p)
            refresh = bool(p.initialize(t, dt, db, state, derivs)) or refresh
        self._where = None
        self.stats["phase_seconds"]["derivatives"] += _perf() - t0
        if refresh:
            self.apply_ghost_boundaries(state, derivs)
        elif self._boundaries:
            self.finalize_ghost_boundaries()

    def evaluate_derivatives(self, t, dt, state, derivs):
        """Call every package's ``evaluate_derivatives`` (one derivative evaluation)."""
        t0 = _perf()
        db = self.db
        for p in self._packages:
            self._where = ("evaluate_derivatives", p)
            p.evaluate_derivatives(t, dt, db, state, derivs)
        self._where = None
        self.stats["derivative_evaluations"] += 1
        self.stats["phase_seconds"]["derivatives"] += _perf() - t0

    def finalize_derivatives(self, t, dt, state, derivs):
        """Call every package's ``finalize_derivatives``."""
        t0 = _perf()
        db = self.db
        for p in self._packages:
            self._where = ("finalize_derivatives", p)
            p.finalize_derivatives(t, dt, db, state, derivs)
        self._where = None
        self.stats["phase_seconds"]["derivatives"] += _perf() - t0

    def compute_derivatives(self, t, dt, state, derivs):
        """One full derivative evaluation: initialize, zero, evaluate, finalize."""
        self.initialize_derivatives(t, dt, state, derivs)
        t0 = _perf()
        derivs.zero()
        self.stats["phase_seconds"]["derivatives"] += _perf() - t0
        self.evaluate_derivatives(t, dt, state, derivs)
        self.finalize_derivatives(t, dt, state, derivs)

    def update_state(self, state, derivs, multiplier, t, dt, dependent_only=False):
        """``state.update(derivs, multiplier, t, dt, dependent_only)``, timed and counted."""
        t0 = _perf()
        self._where = ("State.update", None)
        if self._domain is None:
            state.update(derivs, multiplier, t, dt, dependent_only=dependent_only)
            if self.domain_tolerance is not None or self._eos_floors:
                self._check_domain(state)
        else:
            self._update_on_every_rank(state, derivs, multiplier, t, dt, dependent_only)
        self._where = None
        self.stats["state_updates"] += 1
        self.stats["phase_seconds"]["update"] += _perf() - t0

    def _update_on_every_rank(self, state, derivs, multiplier, t, dt, dependent_only):
        # a divided problem: a failed try on one rank is a failed try on all (they retry
        # together; a rank going on alone would wait for the others' ghosts for ever)
        failure = None
        try:
            state.update(derivs, multiplier, t, dt, dependent_only=dependent_only)
            if self.domain_tolerance is not None or self._eos_floors:
                self._check_domain(state)
        except Exception as exc:
            failure = exc
        mine = (0 if failure is None else 1 if isinstance(failure, DomainError) else
                2 if isinstance(failure, NonFiniteError) else 3)
        code = _agree(self._domain, mine, failure)
        if not code:
            return
        # every rank acts on the worst failure: a value out of range (a failed try, retried),
        # NaN (retried unless retry_nonfinite is off), or any other (a failed step)
        said = self._domain.comm.allgather(
            (mine, None if failure is None else f"{type(failure).__name__}: {failure}"))
        if mine == code:
            raise failure
        rank = next(r for r, (m, _) in enumerate(said) if m == code)
        cls = {1: DomainError, 2: NonFiniteError}.get(code, PhysicsError)
        raise cls(f"the update failed on MPI rank {rank}: {said[rank][1]}")

    def _check_domain(self, state):
        """Hold the density and thermal energy of every fluid node list to the equation of
        state's domain after an update.

        A value outside by at most ``domain_tolerance`` times the field's scale (its
        largest magnitude on that node list) is round-off: it is set to the domain's edge
        and counted in ``stats["domain_clamps"]``. Further outside, the update is a failed
        try (:class:`~spheral.errors.DomainError`, naming field, node list and nodes),
        retried with a smaller dt like a non-finite value. An EOS with a floor
        (``specific_thermal_energy_floor()``, e.g. ``GammaLawGas(eps_floor=...)``) has
        every value below it raised to it instead, counted the same way. Runs when
        ``domain_tolerance`` is a number (1e-10 by default).
        """
        tol = self.domain_tolerance
        storage = state._storage
        for nl in self.db.fluid_node_lists:
            eos = nl.eos
            if eos is None:
                continue
            rho = storage.get(_RHO + nl.name)
            if tol is not None and isinstance(rho, Field) and rho.values.size:
                _, bad = _ops.clamp_to_domain(rho.values, _TINY, np.inf, 0.0)
                if bad >= 0:
                    _domain_error(rho, nl, _TINY, np.inf, "> 0")
            eps = storage.get(_EPS + nl.name)
            if not (isinstance(eps, Field) and eps.values.size):
                continue
            domain = getattr(eos, "specific_thermal_energy_domain", None)
            lo, hi = domain() if domain is not None else (-np.inf, np.inf)
            floor = eos_floor(eos)
            v = eps.values
            if floor is not None:
                below = v < floor
                n_below = int(np.count_nonzero(below))
                if n_below:
                    v[below] = floor
                    self.stats["domain_clamps"] += n_below
                lo = max(lo, floor)
            if tol is None or (lo == -np.inf and hi == np.inf):
                continue            # the floor only, or no domain to hold to
            clamped, bad = _ops.clamp_to_domain(v, lo, hi, tol)
            if bad >= 0:
                _domain_error(eps, nl, lo, hi,
                              f"in [{lo!r}, {hi!r}] within {tol!r} of its largest magnitude")
            self.stats["domain_clamps"] += clamped

    def post_state_update(self, t, dt, state, derivs):
        """Call every package's ``post_state_update``; refresh ghosts if any asks.

        Returns
        -------
        bool
            True if some package asked for a ghost refresh.
        """
        t0 = _perf()
        db = self.db
        refresh = False
        for p in self._packages:
            self._where = ("post_state_update", p)
            refresh = bool(p.post_state_update(t, dt, db, state, derivs)) or refresh
        self._where = None
        self.stats["phase_seconds"]["hooks"] += _perf() - t0
        if refresh:
            self.apply_ghost_boundaries(state, derivs)
        return refresh

    def post_step_finalize(self, t, dt, state, derivs):
        """Call every package's ``finalize`` once for a completed step."""
        t0 = _perf()
        db = self.db
        for p in self._packages:
            self._where = ("finalize", p)
            p.finalize(t, dt, db, state, derivs)
        self._where = None
        self.stats["phase_seconds"]["hooks"] += _perf() - t0

    def after_state_update(self, t, dt, state, derivs):
        """The sequence after each staged update: refresh ghosts, then ``post_state_update``."""
        self.apply_ghost_boundaries(state, derivs)
        self.post_state_update(t, dt, state, derivs)

    # -- restore points ---------------------------------------------------------------------------
    def _reused_snapshot(self, slot, registry):
        """An owned snapshot of ``registry`` in ``slot``: the slot's snapshot of the last
        step refilled in place (``copy_state_from``), or a new one."""
        snap = self._snapshots.get(slot)
        if snap is None or type(snap) is not type(registry):
            snap = registry.copy()
            snap.copy_state()
            self._snapshots[slot] = snap
        else:
            snap.copy_state_from(registry)
        return snap

    def stage_snapshot(self, state):
        """An owned snapshot of ``state`` as it is now, for a method's restore point.

        The beginning-of-step snapshot is reused when no package overrides a hook that may
        change the state before this point (``pre_step_initialize``, ``initialize``,
        ``finalize_derivatives``). Where every package that does declares the fields its
        hooks write (:attr:`Physics.hook_writes`), only those fields are copied and the
        others are shared with the beginning snapshot; otherwise the integrator's stage
        snapshot is refilled with every current value. Either way the snapshot belongs to
        the integrator, is read-only, and is valid until the next step begins.
        """
        state0 = self._state0
        if not self._hooks_change_state and state0 is not None:
            return state0
        t0 = _perf()
        written = self._stage_writes(state) if state0 is not None else None
        if written is None:
            snap = self._reused_snapshot("stage", state)
        else:
            # the packages declared what their hooks write: only those fields are copied,
            # the others are the beginning snapshot's (they still hold the same values)
            snap = self._snapshots.get("stage changes")
            if snap is None or type(snap) is not type(state):
                snap = self._snapshots["stage changes"] = state.copy()
            snap.copy_changes_from(state, state0, written)
        self.stats["snapshots"] += 1
        self.stats["phase_seconds"]["snapshot"] += _perf() - t0
        return snap

    def owned_copy(self, registry, slot=None):
        """An owned snapshot of a State or StateDerivatives (``copy()`` then ``copy_state()``).

        Parameters
        ----------
        registry : State or StateDerivatives
        slot : hashable, optional
            With a slot, the snapshot the integrator took in that slot before is refilled
            in place instead of allocating a new one, so it is valid only until the same
            slot is asked for again (in practice: until the next step). Methods pass one
            slot per copy they hold at the same time (``"k1"``, ``"k2"``...). Without a
            slot the copy is new and the caller's to keep.
        """
        t0 = _perf()
        if slot is None:
            snap = registry.copy()
            snap.copy_state()
        else:
            snap = self._reused_snapshot(("owned", slot), registry)
        self.stats["snapshots"] += 1
        self.stats["phase_seconds"]["snapshot"] += _perf() - t0
        return snap

    def restore_state(self, state, snapshot, before_update=False):
        """``state.assign(snapshot)``, timed as part of the snapshot phase.

        ``before_update=True`` says that the next thing to touch the state is
        :meth:`update_state` (not as increment): the internal values of fields whose
        policy overwrites them (``state.overwritten_keys()``) are then not copied, only
        their ghost rows.
        """
        t0 = _perf()
        if before_update and not state.time_advance_only:
            state.assign(snapshot, ghosts_only=state.overwritten_keys())
        else:
            state.assign(snapshot)
        self.stats["phase_seconds"]["snapshot"] += _perf() - t0
