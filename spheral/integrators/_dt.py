"""Time-step selection of the Integrator: the packages' votes, the bounds, the dt check.

The smallest positive package vote, times the multiplier, limited by the growth factor and
``[dt_min, dt_max]`` (a vote below ``dt_min`` fails the step unless ``clamp_dt_min``), the
global minimum over MPI ranks; the limiter and its reason (with the limiting rank, when it
is another) are kept for messages and ``summary.json``.
"""

import math
import time

from .. import parallel
from ..errors import TimeStepError

__all__ = ["DtSelection"]

_perf = time.perf_counter


class DtSelection:
    """Mixin of :class:`~spheral.integrators.Integrator`: dt votes, bounds and the dt check."""

    def _vote(self, package, state, derivs, t):
        self._where = ("dt", package)
        vote = package.dt(self.db, state, derivs, t)
        if isinstance(vote, tuple) and len(vote) == 2:
            dt, reason = vote
        else:
            dt, reason = vote, ""
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise TimeStepError(
                f"package {package.label()!r} voted dt={dt!r}; dt() must return "
                "(dt, reason) with a number dt") from None
        if math.isnan(dt):
            raise TimeStepError(f"package {package.label()!r} voted dt=NaN ({reason})")
        return dt, reason

    @property
    def last_votes(self):
        """The votes of the last dt selection: ``(package label, dt, reason)`` per package,
        in package order (what a blow-up's error and ``summary.json`` report)."""
        out = []
        for p, vote, why in self._last_votes:
            try:
                label = p.label()
            except Exception:
                label = type(p).__name__
            out.append((label, vote, why))
        return tuple(out)

    def _votes_text(self):
        """The positive votes of the last selection, for error messages."""
        return "; ".join(f"{label}: {vote!r} ({why})" for label, vote, why in self.last_votes
                         if vote > 0.0) or "none"

    def select_dt(self, dt_min, dt_max, state, derivs):
        """The smallest positive package vote, with multiplier, growth limit and bounds.

        Parameters
        ----------
        dt_min, dt_max : float
            Bounds for this step (already reduced to the time left before ``max_time``).
        state : State
        derivs : StateDerivatives

        Returns
        -------
        float
            The dt (the global minimum over MPI ranks). The package (or bound) that limited
            it is left in ``self._dt_choice`` as ``(dt, limiter, reason)``.

        Raises
        ------
        TimeStepError
            A package voted NaN or a non-number, or no finite dt results (no positive vote
            and ``dt_max`` infinite).
        """
        t0 = _perf()
        failure = None
        try:
            dt, label, reason = self._local_dt(dt_min, dt_max, state, derivs)
        except Exception as exc:
            if parallel.size == 1:
                raise
            failure, dt, label, reason = exc, math.inf, "", ""
        if parallel.size > 1:
            dt, label, reason = self._global_dt(dt, label, reason, failure)
        self._dt_choice = (dt, label, reason)
        self.stats["phase_seconds"]["dt"] += _perf() - t0
        return dt

    def _local_dt(self, dt_min, dt_max, state, derivs):
        t = self._current_time
        dt, limiter, reason = dt_max, "integrator", "dt_max"
        votes = self._last_votes = []
        for p in self._packages:
            vote, why = self._vote(p, state, derivs, t)
            votes.append((p, vote, why))
            if 0.0 < vote < dt:
                dt, limiter, reason = vote, p, why
        self._where = None
        return self._bound_dt(dt, limiter, reason, dt_min, dt_max)

    def _global_dt(self, dt, label, reason, failure):
        # the minimum over the ranks, with the limiting rank's limiter and reason
        (dt, label, reason), rank = self._rank_minima(failure, [(dt, label, reason)])[0]
        if rank != parallel.rank:
            label = f"{label} on MPI rank {rank}"
        return dt, label, reason

    def _rank_minima(self, failure, votes):
        """For each vote of ``votes`` (tuples whose first entry is a dt), the smallest over
        the MPI ranks and the rank it came from (the first such rank on a tie), as
        ``(vote, rank)``. A collective call; a rank whose selection failed (``failure``)
        fails it on every rank with a TimeStepError (the others would wait for it in the
        next exchange)."""
        said = parallel.comm.allgather(
            (votes, None if failure is None else f"{type(failure).__name__}: {failure}"))
        failed = [r for r, (_, f) in enumerate(said) if f is not None]
        if failed:
            if isinstance(failure, TimeStepError):
                raise failure
            if failure is not None:     # the same kind of failure on every rank
                raise TimeStepError(f"{self.name}: the dt selection failed: "
                                    f"{said[parallel.rank][1]}") from failure
            raise TimeStepError(f"{self.name}: the dt selection failed on MPI rank "
                                f"{failed[0]}: {said[failed[0]][1]}")
        out = []
        for k in range(len(votes)):
            rank = min(range(len(said)), key=lambda r: (said[r][0][k][0], r))
            out.append((said[rank][0][k], rank))
        return out

    def _bound_dt(self, dt, limiter, reason, dt_min, dt_max):
        dt *= self._dt_multiplier
        cap = self._dt_growth * self._last_dt
        if dt > cap:
            dt, limiter, reason = cap, "integrator", (
                f"growth limit dt_growth*last_dt = {self._dt_growth!r}*{self._last_dt!r}")
        if dt > dt_max:
            dt, limiter, reason = dt_max, "integrator", "dt_max"
        if dt < dt_min:
            if not (self._clamp_dt_min or isinstance(limiter, str)):
                # a package (not the growth limit) asks for less than the smallest dt
                raise TimeStepError(
                    f"{self.name}: dt = {dt!r} from {limiter.label()} ({reason}) is below "
                    f"dt_min = {dt_min!r}: the solution has blown up, or dt_min is too large "
                    f"(clamp_dt_min=True takes dt_min instead, as Spheral does); the votes: "
                    f"{self._votes_text()}")
            dt, limiter, reason = dt_min, "integrator", "dt_min"
        if not (math.isfinite(dt) and dt > 0.0):
            raise TimeStepError(
                f"{self.name}: no finite positive dt (got {dt!r}): no package voted a positive "
                "dt and dt_max is infinite; set dt_max or give a package a dt vote")
        label = limiter if isinstance(limiter, str) else limiter.label()
        self._dt_choice = (dt, label, reason)
        return dt, label, reason

    def select_step_dt(self, max_time, state, derivs):
        """Select the dt of this try: :meth:`select_dt` within ``[dt_min, dt_max]`` reduced
        to the time left before ``max_time``; records :attr:`dt_limiter` and :attr:`dt_reason`."""
        t = self._current_time
        remaining = max_time - t
        dt = self.select_dt(min(self._dt_min, remaining), min(self._dt_max, remaining),
                            state, derivs)
        self._lands = dt >= remaining
        _, self.dt_limiter, self.dt_reason = self._dt_choice
        if not self._lands and not t + dt > t:
            raise TimeStepError(
                f"{self.name}: dt = {dt!r} from {self.dt_limiter} ({self.dt_reason}) does not "
                f"advance t = {t!r} in floating point: the solution has blown up or a package "
                f"votes a vanishing step (dt_min = {self._dt_min!r}); the votes: "
                f"{self._votes_text()}")
        return dt

    def dt_check_rejects(self, max_time, state, derivs, dt):
        """True if the dt check is on and the vote at the current trial stage is below
        ``dt_check_frac * dt`` (the step must then be rejected)."""
        if not self._checking:
            return False
        remaining = max_time - self._step_t0
        multiplier = self._dt_multiplier
        if not self._dt_check_multiplier:
            self._dt_multiplier = 1.0       # the packages' own vote against this try's dt
        try:
            dt_new = self.select_dt(min(self._dt_min, remaining), min(self._dt_max, remaining),
                                    state, derivs)
        finally:
            self._dt_multiplier = multiplier
        if dt_new < self._dt_check_frac * dt:
            _, label, reason = self._dt_choice
            self._check_vote = (label, reason)
            return True
        return False
