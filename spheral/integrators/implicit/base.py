"""ImplicitIntegrator: serialized independent state, implicit dt votes, adaptive multiplier.

Implicit methods solve for the *independent* state: the fields whose policies report
``policy.independent()`` (``IncrementState`` and family). Their values are packed in
``State.update_order()`` order into one float64 vector with ``policy.serialize``;
``policy.deserialize`` unpacks a candidate vector and ``State.update(...,
dependent_only=True)`` then recomputes the dependent state; ``policy.serialize_derivatives``
packs the matching time derivatives in the same layout (Spheral's implicit integrators).
"""

import math

import numpy as np

from ... import parallel
from ...errors import DomainError, IntegratorError, NonFiniteError, ValidationError
from ..base import Integrator
from .._params import Integer, Real, check
from ..synchronous_rk2 import SynchronousRK2

__all__ = ["ImplicitIntegrator", "DT_LAWS", "RankVectors"]


class Unevaluable(Exception):
    """A candidate state produced NaN/inf: the try has failed (dt will be reduced)."""


class _ExplicitNotAdmissible(Exception):
    """The explicit start-up step would be shorter than dt_min: take the implicit one."""


class _OnRank:
    """The limiter of a dt that another MPI rank's package voted: its label and rank."""

    __slots__ = ("_label",)

    def __init__(self, label):
        self._label = label

    def label(self):
        return self._label


class RankVectors:
    """The unknowns of a solve on a problem divided between MPI ranks as one vector that
    every rank holds whole, in the serial layout: each field's segment over all the nodes
    of its node list in global-id order. A solver run alike on every rank then takes the
    same decisions on every rank (and those of the serial solve, but for round-off), each
    residual is evaluated on the ranks' own nodes (together: the ghost exchanges) and
    gathered, and the vector algebra needs no reductions of its own.

    ``index`` maps this rank's serialized values to their places in the whole vector;
    :meth:`column_of` gives the place of a value of any node by global id (the columns of
    a Jacobian that couples to other ranks' nodes).
    """

    def __init__(self, comm, state, pairs):
        self.comm = comm
        sizes, lists = [], []
        for key, p in pairs:
            nl = getattr(state[key], "node_list", None)
            if nl is None:
                raise IntegratorError(
                    f"an implicit solve on a divided problem needs Field keys for its "
                    f"unknowns; {key!r} is not one")
            sizes.append((p.serial_size(key, state), nl.n_internal))
            lists.append(nl)
        every = comm.allgather((sizes, [np.asarray(nl.global_ids) for nl in lists]))
        self._ids, self._comps, self._start = [], [], []
        start = 0
        for k, nl in enumerate(lists):
            n_all = sum(r[0][k][0] for r in every)
            ni_all = sum(r[0][k][1] for r in every)
            comps = n_all // ni_all if ni_all else 0
            if comps * ni_all != n_all or any(r[0][k][0] != comps * r[0][k][1]
                                              for r in every):
                raise IntegratorError(
                    f"an implicit solve on a divided problem needs a whole number of values "
                    f"per node for {pairs[k][0]!r}")
            self._ids.append(np.sort(np.concatenate([r[1][k] for r in every])))
            self._comps.append(comps)
            self._start.append(start)
            start += n_all
        self.size = start
        pieces = [self.column_of(k, nl.global_ids).reshape(-1) for k, nl in enumerate(lists)]
        self.index = (np.concatenate(pieces) if pieces else np.zeros(0)).astype(np.int64)
        # each rank's count of values: its serial sizes
        self._counts = np.array([sum(n for n, _ in r[0]) for r in every], dtype=np.int64)
        self._every = np.empty(self.size, dtype=np.int64)
        comm.Allgatherv(self.index, [self._every, self._counts])

    def column_of(self, k, gids):
        """The places in the whole vector of the values of segment ``k`` (``pairs[k]``) at
        the nodes of global ids ``gids``: (len(gids), comps) int64."""
        pos = np.searchsorted(self._ids[k], gids)
        c = self._comps[k]
        return self._start[k] + pos[:, None] * c + np.arange(c)

    def locate(self, k):
        """``(segment, global id)`` of entry ``k`` of a whole vector: the field
        (``pairs[segment]``) and the node it is a value of."""
        seg = int(np.searchsorted(self._start, k, side="right") - 1)
        return seg, int(self._ids[seg][(k - self._start[seg]) // max(self._comps[seg], 1)])

    def whole(self, v):
        """Every rank's ``v`` (its own serialized values) in one vector."""
        got = np.empty(self.size)
        self.comm.Allgatherv(np.ascontiguousarray(v, dtype=np.float64), [got, self._counts])
        out = np.empty(self.size)
        out[self._every] = got
        return out

    def mine(self, v):
        """This rank's values of a whole vector, as rank 0 holds it (so that every rank
        works on the same values, whatever the solver's arithmetic did on each)."""
        v = np.array(v, dtype=np.float64)
        self.comm.Bcast(v, root=0)
        return v[self.index]


_PARAMS = {
    "max_allowed_dt_multiplier": Real(low=1.0, allow_inf=True),
    "multiplier_growth": Real(low=1.0),
    "multiplier_hold": Integer(low=0),
    "rtol": Real(low=0.0, low_open=True),
    "atol": Real(low=0.0),
    "explicit_startup_cycles": Integer(low=0),
}
#: the laws of the dt multiplier (ImplicitIntegrator.dt_law)
DT_LAWS = ("grow", "spheral")
# what a failed try multiplies the multiplier by under each law
_SHRINK = {"grow": 0.5, "spheral": 0.95}


class ImplicitIntegrator(Integrator):
    r"""Base of implicit integrators (Spheral ``ImplicitIntegrator``).

    Differences from :class:`~spheral.integrators.Integrator`:

    * :meth:`select_dt` takes the smallest explicit vote (``Physics.dt``)
      :math:`\Delta t_e` as the baseline and lets a persistent multiplier :math:`m`
      exceed 1: :math:`\Delta t = m\,\Delta t_e`, never above the smallest implicit vote
      (``Physics.dt_implicit``; a package that does not vote abstains), where the
      multiplier is cut to :math:`\Delta t_i/\Delta t_e` for good. Then the growth limit
      and the bounds of :class:`~spheral.integrators.Integrator` apply.
    * ``dt_law="grow"`` (default): an accepted implicit step multiplies :math:`m` by
      ``multiplier_growth`` (default 2), a failed try by 1/2, so the step reaches the
      implicit vote within a few steps; after a failed try the next
      ``multiplier_hold`` (8) accepted implicit steps keep :math:`m` (on the Sod tube
      BackwardEuler then needs 24k evaluations instead of 52k). ``dt_law="spheral"``:
      Spheral's law, x1.01 per accepted step (its x1.2 branch cannot fire), x0.95 per
      failed try, capped at ``max_allowed_dt_multiplier`` (100). Deliberate change: Spheral's law gives a few
      times fewer steps than an explicit method over a few hundred steps, not the factor
      a stiff problem allows.
    * The first ``explicit_startup_cycles`` cycles (default 4, Spheral's
      ``currentCycle() < 4``), and every step while :math:`m < 1` (with
      ``explicit_fallback``, the default), are explicit
      SynchronousRK2 steps of :math:`\min(m, 1)\,\Delta t_e`, as Spheral's
      BackwardEuler does: an explicit step at the explicit vote is stable by the votes'
      own definition, and it starts the implicit one from a consistent state. Skipped
      where that dt would be below ``dt_min``.
    * :meth:`compute_residuals` is the global maximum of the packages' ``max_residual``.
    * Policies that offer an ``implicit_form`` (the compatible specific thermal energy)
      are replaced by it for the step: the implicit methods solve for the independent
      state, and the compatible split is an update between two explicit stages.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`~spheral.integrators.Integrator`.
    rtol, atol : float, optional
        Convergence of the nonlinear solve: every component of the residual within
        ``atol + rtol * m``, ``m`` a magnitude of the component's field (see the concrete
        method). ``rtol > 0``; defaults 1e-10 and 0.
    dt_law : {"grow", "spheral"}, optional
        The multiplier's law (above; default "grow").
    multiplier_growth : float, optional
        Factor per accepted implicit step under ``dt_law="grow"`` (default 2).
    multiplier_hold : int, optional
        Accepted implicit steps without growth after a failed try (default 8; "grow").
    max_allowed_dt_multiplier : float, optional
        Largest multiplier (default: 100, Spheral's ``mMaxAllowedDtMultiplier``, under
        "spheral"; unbounded under "grow", where the implicit votes and ``dt_max`` bound
        the step).
    explicit_startup_cycles : int, optional
        Explicit cycles at the start (default 4; 0 for none).
    explicit_fallback : bool, optional
        Explicit steps while the multiplier is below 1 (default True).

    Notes
    -----
    Under MPI every rank takes the smallest explicit and implicit votes over the ranks, so
    the dt and the multiplier are the same on all of them.
    """

    implicit = True
    #: No domain rule by default (Spheral's behaviour): a Newton-Krylov solve evaluates its
    #: residual at probe states that may leave the domain on the way to a solution that
    #: does not, and refusing those probes fails the solve. A number turns the explicit
    #: integrators' rule on (:attr:`Integrator.domain_tolerance`).
    domain_tolerance = None
    checks_dt = False

    def __init__(self, db, packages=(), *, rtol=1e-10, atol=0.0, dt_law="grow",
                 multiplier_growth=2.0, multiplier_hold=8, max_allowed_dt_multiplier=None,
                 explicit_startup_cycles=4, explicit_fallback=True, **time_controls):
        super().__init__(db, packages, **time_controls)
        owner = type(self).__name__
        self.rtol = check(owner, "rtol", rtol, _PARAMS)
        self.atol = check(owner, "atol", atol, _PARAMS)
        if dt_law not in DT_LAWS:
            raise ValidationError(f"{owner}: parameter 'dt_law' must be one of "
                                  f"{list(DT_LAWS)}, got {dt_law!r}")
        self.dt_law = dt_law
        self.multiplier_growth = check(owner, "multiplier_growth", multiplier_growth, _PARAMS)
        self.multiplier_hold = check(owner, "multiplier_hold", multiplier_hold, _PARAMS)
        self._hold = 0               # accepted implicit steps left without growth
        if max_allowed_dt_multiplier is None:
            max_allowed_dt_multiplier = 100.0 if dt_law == "spheral" else math.inf
        self.max_allowed_dt_multiplier = check(
            owner, "max_allowed_dt_multiplier", max_allowed_dt_multiplier, _PARAMS)
        self.explicit_startup_cycles = check(owner, "explicit_startup_cycles",
                                             explicit_startup_cycles, _PARAMS)
        self.explicit_fallback = bool(explicit_fallback)
        self.max_good_dt_multiplier = 1.0
        self.num_explicit_steps = 0
        self.num_implicit_steps = 0
        self.solver_iterations = 0
        self._explicit_now = False
        self._fallback = False       # a failed try took the multiplier below 1

    # -- multiplier ----------------------------------------------------------------------
    def _after_rejection(self, attempt):
        self._dt_multiplier = min(self.max_allowed_dt_multiplier,
                                  _SHRINK[self.dt_law] * self._dt_multiplier)
        # below 1 after a failure the next tries are explicit (a cap from the implicit
        # votes below the explicit one is not a failure, and keeps the implicit steps)
        self._fallback = self._dt_multiplier < 1.0
        if self.dt_law == "grow":
            self._hold = self.multiplier_hold

    def _after_success(self):
        m = self._dt_multiplier
        if self._explicit_now:
            # an explicit step (at most the explicit vote) grows the multiplier back to 1
            # by the law's own factor, not past it
            grow = self.multiplier_growth if self.dt_law == "grow" else 1.01
            self._dt_multiplier = max(m, min(1.0, m * grow))
            self._fallback = self._dt_multiplier < 1.0
            return
        self._fallback = False
        if self.dt_law == "grow":
            if self._hold > 0:
                # a failed try not long ago: the multiplier stays where it succeeded
                self._hold -= 1
                return
            grow = self.multiplier_growth
        else:
            # Spheral sets the good multiplier to the current one and then grows by 1.2
            # only below 0.9 of it, i.e. never: the net rule is a 1% growth per step
            self.max_good_dt_multiplier = m
            grow = 1.2 if m < 0.9 * self.max_good_dt_multiplier else 1.01
        self._dt_multiplier = min(self.max_allowed_dt_multiplier, m * grow)

    def _warn_unchecked_try(self):
        pass  # implicit methods have no dt check to switch off


    def _implicit_policies(self, state):
        """Replace the policies that offer an ``implicit_form`` by it for the solve (this
        step's State; the next step builds its own). :meth:`_explicit_policies` puts them
        back for the update that closes the step."""
        swapped = []
        for key, policy in list(state.update_order()):
            form = getattr(policy, "implicit_form", None)
            if form is not None:
                state.remove_policy(key)
                new = list(form(key, state))
                for k, p in new:
                    state.add_policy(k, p)
                swapped.append((key, policy, [k for k, _ in new]))
        self._swapped = (state, swapped)

    def _explicit_policies(self, state, held_only=False):
        """Undo :meth:`_implicit_policies`: the step's closing update through the policies
        (BackwardEuler's) then takes the compatible energy, which conserves the total
        energy of the solved velocities exactly, and the replacements (an ideal H) held
        during the solve. With ``held_only`` only those held policies come back (CVODE,
        whose solution already holds the unknowns)."""
        swapped = getattr(self, "_swapped", None)
        if swapped is None or swapped[0] is not state:
            self._swapped = None
            return                          # another step's State: nothing swapped here
        keep = []
        for entry in swapped[1]:
            key, policy, new = entry
            if held_only and new:
                keep.append(entry)
                continue
            for k in new:
                state.remove_policy(k)
            state.add_policy(key, policy)
        self._swapped = (state, keep) if keep else None

    def _step(self, max_time, state, derivs):
        """An explicit SynchronousRK2 step in the start-up cycles and below multiplier 1,
        else the concrete implicit step (:meth:`_implicit_step`)."""
        self._explicit_now = False
        self._explicit_policies(state)      # a failed implicit try leaves its swap
        if (self._current_cycle < self.explicit_startup_cycles
                or (self.explicit_fallback and self._fallback)):
            self._explicit_now = True
            try:
                if SynchronousRK2._step(self, max_time, state, derivs):
                    self.num_explicit_steps += 1
                    return True
                return False
            except _ExplicitNotAdmissible:
                self._explicit_now = False
        self._implicit_policies(state)
        return self._implicit_step(max_time, state, derivs)

    def _implicit_step(self, max_time, state, derivs):
        raise NotImplementedError(f"{type(self).__name__} must implement _implicit_step")

    # -- dt ---------------------------------------------------------------------------------
    def select_dt(self, dt_min, dt_max, state, derivs):
        """Explicit vote times the multiplier, the multiplier bounded by the implicit votes.

        Parameters and return as :meth:`Integrator.select_dt`.
        """
        t = self.current_time
        dt_exp, limiter, reason = dt_max, "integrator", "dt_max"
        dt_imp, imp_limiter, imp_reason = math.inf, None, None
        votes = self._last_votes = []
        failure = None
        try:
            for p in self._packages:
                vote, why = self._vote(p, state, derivs, t)
                votes.append((p, vote, why))
                if 0.0 < vote < dt_exp:
                    dt_exp, limiter, reason = vote, p, why
                self._where = ("dt_implicit", p)
                ivote = p.dt_implicit(self.db, state, derivs, t)
                ivote, iwhy = ivote if isinstance(ivote, tuple) else (ivote, "")
                ivote = float(ivote)
                if 0.0 < ivote < dt_imp:
                    dt_imp, imp_limiter, imp_reason = ivote, p, iwhy
        except Exception as exc:
            if parallel.size == 1:
                raise
            failure = exc
        self._where = None
        if parallel.size > 1:
            # the smallest votes over the ranks, so that every rank takes the same dt and
            # keeps the same multiplier
            (dt_exp, limiter, reason), (dt_imp, imp_limiter, imp_reason) = \
                self._global_votes(failure, (dt_exp, limiter, reason),
                                   (dt_imp, imp_limiter, imp_reason))
        m = self._dt_multiplier
        if math.isfinite(dt_imp) and dt_exp * m > dt_imp:
            # a true cap (explicit steps too), kept: the next growth starts from it
            m = dt_imp / dt_exp
            if not self._explicit_now:
                self._dt_multiplier = m
            limiter, reason = imp_limiter, f"implicit vote: {imp_reason}"
        if self._explicit_now:
            m = min(m, 1.0)
            # at the beginning of the try only: the midpoint's dt check is a check
            if dt_exp * m < dt_min and self._current_time == self._step_t0:
                raise _ExplicitNotAdmissible()
        saved = self._dt_multiplier
        self._dt_multiplier = m
        try:
            dt, _, _ = self._bound_dt(dt_exp, limiter, reason, dt_min, dt_max)
        finally:
            self._dt_multiplier = saved
        if not self._explicit_now and dt < dt_exp * m and self._current_time == self._step_t0:
            # dt_max, the growth limit or the end of the run cut the step: the multiplier
            # is the one used, so that a failed try shrinks the step it took
            self._dt_multiplier = min(self._dt_multiplier, dt / dt_exp)
        return dt

    def _global_votes(self, failure, *votes):
        """Each ``(dt, limiter, reason)`` of ``votes`` as the smallest over the MPI ranks
        (:meth:`_rank_minima`); a package of another rank is named with that rank, as the
        explicit integrators name it."""
        def label(who):
            try:
                return who.label()
            except Exception:
                return type(who).__name__

        # a package by its label, anything else ("integrator", None) as it is
        mine = []
        for dt, who, why in votes:
            plain = who is None or isinstance(who, str)
            mine.append((dt, plain, who if plain else label(who), why))
        out = []
        for local, ((dt, plain, who, why), rank) in zip(votes, self._rank_minima(failure,
                                                                                 mine)):
            if rank == parallel.rank:
                who = local[1]
            elif not plain:
                who = _OnRank(f"{who} on MPI rank {rank}")
            out.append((dt, who, why))
        return out

    # -- serialized independent state --------------------------------------------------
    @staticmethod
    def independent_policies(state):
        """The (key, policy) pairs of independent policies, in update order."""
        return [(k, p) for k, p in state.update_order() if p.independent()]

    def serialize_independent(self, state, pairs=None):
        """The independent state as one float64 vector."""
        pairs = self.independent_policies(state) if pairs is None else pairs
        parts = [p.serialize(k, state) for k, p in pairs]
        return np.concatenate(parts) if parts else np.zeros(0)

    def deserialize_independent(self, state, vector, pairs=None):
        """Write ``vector`` (layout of :meth:`serialize_independent`) into the state."""
        pairs = self.independent_policies(state) if pairs is None else pairs
        k0 = 0
        for key, p in pairs:
            n = p.serial_size(key, state)
            p.deserialize(key, state, vector[k0:k0 + n])
            k0 += n
        if k0 != len(vector):
            raise IntegratorError(
                f"{self.name}: a vector of {len(vector)} values does not match the "
                f"{k0} independent state values")

    def serialize_derivatives(self, state, derivs, pairs=None):
        """The time derivatives of the independent state, same layout."""
        pairs = self.independent_policies(state) if pairs is None else pairs
        parts = [p.serialize_derivatives(k, derivs, state) for k, p in pairs]
        return np.concatenate(parts) if parts else np.zeros(0)

    def _check_finite(self, state, pairs, f):
        """Raise NonFiniteError naming the first field whose derivatives are NaN/inf."""
        if np.all(np.isfinite(f)):
            return
        k0 = 0
        for key, p in pairs:
            n = p.serial_size(key, state)
            seg = f[k0:k0 + n]
            if not np.all(np.isfinite(seg)):
                bad = np.flatnonzero(~np.isfinite(seg))[:8]
                raise NonFiniteError(
                    f"{self.name}: the derivatives of {key!r} are NaN/inf at serialized "
                    f"entries {bad.tolist()} of that field")
            k0 += n

    def _weights(self, state, pairs, x0, dx0):
        """Per-component weight ``m + atol / rtol`` (1 where that is 0): ``m`` is the largest
        magnitude of the component's field (its policy's segment) at the beginning of the
        step, or of its explicit increment where the field is all zero, so a field's zeros
        do not demand an absolute 0."""
        w = np.empty_like(x0)
        sizes = [p.serial_size(key, state) for key, p in pairs]
        # the magnitudes of every field, over the ranks on a divided problem
        m = np.zeros((2, len(pairs)))
        k0 = 0
        for i, n in enumerate(sizes):
            if n:
                m[0, i] = np.max(np.abs(x0[k0:k0 + n]))
                m[1, i] = np.max(np.abs(dx0[k0:k0 + n]))
            k0 += n
        if self._domain is not None:
            from mpi4py import MPI

            self._domain.comm.Allreduce(MPI.IN_PLACE, m, op=MPI.MAX)
        k0 = 0
        for i, n in enumerate(sizes):
            w[k0:k0 + n] = (m[0, i] if m[0, i] != 0.0 else m[1, i]) + self.atol / self.rtol
            k0 += n
        w[w == 0.0] = 1.0
        return w

    def evaluate_candidate(self, x, t, t_eval, dt, state, derivs, pairs):
        """Time derivatives of the independent state at candidate ``x`` (time ``t_eval``).

        Writes ``x`` into the state, updates the dependent state
        (``State.update(..., dependent_only=True)``), refreshes ghosts, runs the
        post-update hooks and evaluates the derivatives; returns them serialized.

        Raises
        ------
        Unevaluable
            The update or the derivatives were not finite; the cause (a NonFiniteError
            naming the field) is kept for the step's failure report.
        """
        self.deserialize_independent(state, x, pairs)
        try:
            self.update_state(state, derivs, dt, t, dt, dependent_only=True)
            self.after_state_update(t_eval, dt, state, derivs)
            self.compute_derivatives(t_eval, dt, state, derivs)
        except (NonFiniteError, DomainError) as exc:
            self._failure_cause = exc
            raise Unevaluable(str(exc)) from exc
        f = self.serialize_derivatives(state, derivs, pairs)
        if not np.all(np.isfinite(f)):
            try:
                self._check_finite(state, pairs, f)
            except NonFiniteError as exc:
                self._failure_cause = exc
            raise Unevaluable("the derivatives are not finite")
        return f

    # -- residuals --------------------------------------------------------------------------
    def compute_residuals(self, state1, state0, tol=None):
        """Largest ``max_residual`` over packages and MPI ranks.

        Raises
        ------
        PhysicsError
            From a package that does not support implicit integration.
        """
        tol = self.rtol if tol is None else tol
        best = -1.0
        for p in self._packages:
            self._where = ("max_residual", p)
            r = p.max_residual(self.db, state1, state0, tol)
            r = r[0] if isinstance(r, tuple) else r
            best = max(best, float(r))
        self._where = None
        return parallel.allreduce_max(best)

    # -- restart ---------------------------------------------------------------------------
    def restart_state(self):
        """Multiplier bookkeeping beyond the clock."""
        return {"max_good_dt_multiplier": float(self.max_good_dt_multiplier),
                "num_explicit_steps": int(self.num_explicit_steps),
                "num_implicit_steps": int(self.num_implicit_steps),
                "multiplier_hold_left": int(self._hold),
                "explicit_fallback_on": int(self._fallback)}

    def restore_restart_state(self, values):
        """Inverse of :meth:`restart_state` (missing entries keep their values)."""
        self.max_good_dt_multiplier = float(values.get("max_good_dt_multiplier",
                                                       self.max_good_dt_multiplier))
        self.num_explicit_steps = int(values.get("num_explicit_steps", self.num_explicit_steps))
        self.num_implicit_steps = int(values.get("num_implicit_steps", self.num_implicit_steps))
        self._hold = int(values.get("multiplier_hold_left", self._hold))
        self._fallback = bool(values.get("explicit_fallback_on", self._fallback))
