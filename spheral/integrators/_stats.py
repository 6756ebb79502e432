"""Work counters and phase timers of an integrator (``integrator.stats``)."""

__all__ = ["IntegratorStats", "COUNTERS", "PHASES"]

#: Counters every integrator keeps.
COUNTERS = (
    "steps",                    # completed steps
    "rejected_steps",           # tries rejected by the dt check or a failed implicit solve
    "tries",                    # concrete-step attempts (steps + rejected_steps when all succeed)
    "derivative_evaluations",   # calls of the evaluate_derivatives hook (all packages once)
    "state_updates",            # calls of State.update
    "snapshots",                # owned State/StateDerivatives copies taken (copy_state)
    "neighbor_updates",         # rebuilds of the connectivity map
    "ghost_updates",            # ghost creations (set_ghost_nodes) and refreshes
    "redistributions",          # divisions of the nodes between MPI ranks (redistribute_every)
    "domain_clamps",            # values an update left outside the EOS domain by round-off,
                                # set to its edge (Integrator.domain_tolerance)
    "newton_iterations",        # BackwardEuler: Newton iterations of its nonlinear solves
    "krylov_iterations",        # BackwardEuler: inner Krylov (LGMRES) iterations of those
    "solver_steps",             # CVODEIntegrator: CVODE's internal steps (all tries)
    "solver_rhs_evaluations",   # CVODEIntegrator: CVODE's right-hand-side calls (all tries)
)

#: Phases timed in ``stats["phase_seconds"]`` (wall seconds, time.perf_counter).
PHASES = (
    "setup",        # State/StateDerivatives construction (package registration)
    "snapshot",     # owned copies for restore points
    "dt",           # time-step votes
    "derivatives",  # initialize / zero / evaluate / finalize derivatives
    "update",       # State.update (the policy loop)
    "boundaries",   # ghost creation, ghost refresh, boundary enforcement
    "neighbors",    # connectivity map rebuilds
    "hooks",        # pre_step_initialize, post_state_update, finalize
    "solver",       # nonlinear solves of implicit methods (their residual work excluded)
)


class IntegratorStats(dict):
    """Mapping of work counters plus ``phase_seconds`` (phase -> seconds) and ``seconds``.

    Keys: every name of :data:`COUNTERS` (ints), ``"phase_seconds"`` (a dict over
    :data:`PHASES`) and ``"seconds"`` (wall time spent inside ``Integrator.step``).

    Examples
    --------
    >>> s = IntegratorStats()
    >>> s["steps"], s["phase_seconds"]["dt"]
    (0, 0.0)
    """

    def __init__(self):
        super().__init__()
        self.reset()

    def reset(self):
        """Set every counter and timer back to zero."""
        self.clear()
        for name in COUNTERS:
            self[name] = 0
        self["phase_seconds"] = dict.fromkeys(PHASES, 0.0)
        self["seconds"] = 0.0

    def per_step(self):
        """Counters divided by the number of completed steps (empty if none)."""
        n = self["steps"]
        if not n:
            return {}
        return {name: self[name] / n for name in COUNTERS if name != "steps"}

    def summary(self):
        """One human-readable line per counter and per timed phase."""
        lines = [f"{name:24s} {self[name]}" for name in COUNTERS]
        total = self["seconds"]
        lines.append(f"{'seconds':24s} {total:.6f}")
        for phase, sec in self["phase_seconds"].items():
            share = f" ({100.0 * sec / total:5.1f}%)" if total > 0 else ""
            lines.append(f"  {phase:22s} {sec:.6f}{share}")
        return "\n".join(lines)
