"""Controller: problem start-up, advancing to a goal time, restarts, progress, conservation.

The Controller drives an integrator the way Spheral's ``SpheralController`` does: it runs
the packages' start-up hooks once, then calls ``integrator.step(goal_time)`` until the goal
is reached, dropping restart files every ``restart_step`` cycles, recording the conserved
totals after every step, and showing a progress bar on a terminal. Run statistics are
printed when an advance ends, also when a step raised.
"""

import math
import os
import sys
import time as _time

import numpy as np

from . import parallel
from .boundaries import DistributedBoundary, PeriodicBoundary
from .boundaries.distributed import agreed, domain_boundary, fail_together
from .errors import RestartError, StepFailedError, ValidationError
from .nodes import FluidNodeList

__all__ = ["Controller", "conserved_totals"]


def _rank():
    try:
        from . import parallel
    except ImportError:
        return 0
    r = getattr(parallel, "rank", 0)
    return int(r() if callable(r) else r)


def conserved_totals(db):
    """Total mass, linear momentum and energies over the internal nodes of ``db``.

    Parameters
    ----------
    db : DataBase

    Returns
    -------
    dict
        ``mass`` (float), ``momentum`` (array of shape ``(dim,)``), ``momentum_scale``
        (:math:`\\sum_i m_i |v_i|`, the scale momentum drifts are measured against),
        ``kinetic_energy``, ``thermal_energy`` and ``total_energy`` (floats).

    Notes
    -----
    .. math::

        M = \\sum_i m_i, \\quad \\mathbf{P} = \\sum_i m_i \\mathbf{v}_i, \\quad
        E = \\sum_i m_i \\left(\\tfrac12 |\\mathbf{v}_i|^2 + \\varepsilon_i\\right),

    with the specific thermal energy :math:`\\varepsilon_i` counted for fluid node lists
    only. Under MPI the sums run over the nodes each rank owns and are added over the
    ranks when :func:`spheral.parallel.distribute` divided the nodes; otherwise every rank
    holds every node, and the sums are this rank's (the same on every rank).
    """
    dim = db.dim or 1
    mass = 0.0
    mom = np.zeros(dim)
    scale = ke = te = 0.0
    for nl in db.node_lists:
        m = np.asarray(nl.mass.values)
        v = np.asarray(nl.velocity.values)
        mass += float(m.sum())
        mom += (m[:, None] * v).sum(axis=0)
        speed2 = np.einsum("ij,ij->i", v, v)
        scale += float(np.sum(m * np.sqrt(speed2)))
        ke += 0.5 * float(np.sum(m * speed2))
        if isinstance(nl, FluidNodeList):
            te += float(np.sum(m * np.asarray(nl.specific_thermal_energy.values)))
    if domain_boundary(db) is not None:
        sums = parallel.allreduce_sum(np.concatenate([[mass, scale, ke, te], mom]))
        mass, scale, ke, te = (float(a) for a in sums[:4])
        mom = sums[4:]
    return {"mass": mass, "momentum": mom, "momentum_scale": scale, "kinetic_energy": ke,
            "thermal_energy": te, "total_energy": ke + te}


def _call_hooks(objects, name, *args):
    for obj in objects:
        hook = getattr(obj, name, None)
        if callable(hook):
            hook(*args)


class Controller:
    """Advance a problem: start-up, stepping to a goal time, restarts, history, progress.

    Parameters
    ----------
    integrator : Integrator
        Holds the database (``integrator.db``), the packages in execution order
        (``integrator.packages``) and the clock.
    restart_step : int, optional
        Write a restart file every this many cycles during :meth:`advance` (and once at its
        end). Default None: only when :meth:`write_restart` is called.
    restart_base : str, optional
        Restart files are ``<restart_base>_cycle<cycle:06d>.h5`` (one per rank under MPI).
        Default ``"restart/spheral"`` in the working directory.
    progress : bool, optional
        Show a tqdm progress bar (time, dt, limiting package, steps/s). It is shown only
        when the output stream is a terminal. Default True.
    initialize : bool, optional
        Run the problem start-up now (see Notes). Default True. Pass False when the problem
        was started already, or use ``restore=`` to continue from a restart file.
    restore : str, optional
        Continue from this restart file: the packages allocate their fields, then the file
        is restored (the ideal-H iteration is skipped: H comes from the file).
    iterate_h : bool, optional
        Run the packages' start-up iterations (SPH's ideal-H iteration). Default True.
    history : bool, optional
        Record conserved totals after every step (:attr:`history`). Default True.
    print_stats : bool, optional
        Print run statistics when :meth:`advance` or :meth:`step` ends (on rank 0 only
        under MPI). Default True.
    stream : file-like, optional
        Where the progress bar and statistics go; default ``sys.stdout``.
    metadata : dict, optional
        JSON-serialisable facts stored in every restart file (the command line stores how
        to rebuild the scene there).
    snapshot_step : int, optional
        Write an HDF5 snapshot (:func:`spheral.io.write_snapshot`) every this many cycles.
    snapshot_base : str, optional
        Snapshots are ``<snapshot_base>_cycle<cycle:06d>.h5``; default ``"snapshots/spheral"``.

    Attributes
    ----------
    history : dict of numpy arrays
        One row per recorded step (the first row is the start): ``time``, ``cycle``, ``dt``,
        ``mass``, ``momentum`` (``(rows, dim)``), ``momentum_scale``, ``kinetic_energy``,
        ``thermal_energy``, ``potential_energy``, ``total_energy``, ``wall_s``. The
        potential energy is the sum of ``package.potential_energy(db)`` over the packages
        that define it (e.g. self-gravity); the total energy includes it.
    restart_files : list of str
        Restart files written by this controller.
    wall_seconds : float
        Time spent inside :meth:`advance` / :meth:`step` so far.

    Notes
    -----
    Start-up follows Spheral's controller: for each package ``initialize_problem_startup(db)``
    (allocate package fields); then, unless ``iterate_h`` is False, the start-up iteration
    of every package that offers one (:meth:`run_startup_iterations`); then the integrator's
    ghost nodes and a fresh State/StateDerivatives, and each package's
    ``initialize_problem_startup_dependencies(db, state, derivs)`` (derived data such as
    pressure). An integrator that implements ``initialize_problem_startup(db)`` or
    ``initialize_problem_startup_dependencies(db, state, derivs)`` itself is called instead
    of the package loop for that phase.

    Examples
    --------
    >>> ctrl = sph.Controller(integ, restart_step=100, restart_base="out/sod")  # doctest: +SKIP
    >>> ctrl.advance(goal_time=0.2)                                             # doctest: +SKIP
    >>> ctrl.conservation()["total_energy"]["relative_drift"]                    # doctest: +SKIP
    """

    def __init__(self, integrator, restart_step=None, restart_base=None, progress=True, *,
                 initialize=True, restore=None, iterate_h=True, history=True,
                 print_stats=True, stream=None, metadata=None, snapshot_step=None,
                 snapshot_base=None):
        #: ``stop_request(controller) -> reason or None``, asked before every step of
        #: :meth:`advance`: a reason stops the loop there (:attr:`stopped` holds it), with
        #: the state that of a completed step. The command line uses it for SIGTERM and
        #: ``--max-wall``.
        self.stop_request = None
        self.stopped = None
        for attr in ("db", "packages", "step", "current_time", "current_cycle"):
            if not hasattr(integrator, attr):
                raise ValidationError(
                    f"Controller: {type(integrator).__name__} has no {attr!r}; expected a "
                    "spheral Integrator")
        self.integrator = integrator
        self.restart_step = _positive_int_or_none("restart_step", restart_step)
        self.restart_base = os.fspath(restart_base) if restart_base is not None else os.path.join(
            "restart", "spheral")
        self.snapshot_step = _positive_int_or_none("snapshot_step", snapshot_step)
        self.snapshot_base = os.fspath(snapshot_base) if snapshot_base is not None else os.path.join(
            "snapshots", "spheral")
        self.progress = bool(progress)
        self.print_stats = bool(print_stats)
        self.stream = stream
        self.metadata = dict(metadata or {})
        self.restart_files = []
        self.snapshot_files = []
        self._series = None          # (path, time, cycle, description) for series_file
        self.wall_seconds = 0.0
        self._wall_base = 0.0
        self.startup_seconds = 0.0
        self.restored_from = None
        self.last_error = None
        self.startup_results = {}
        self._record_history = bool(history)
        self._rows = []
        self._allocated = False
        self._started = False
        self._steps_taken = 0
        self._last_restart_cycle = None
        self._last_restart_written = None      # (cycle, path) of the last restart written
        if restore is not None:
            self.restore(restore)
        elif initialize:
            self.initialize_problem(iterate_h=iterate_h)
        else:
            self._started = True
            self._record()

    # -- conveniences ----------------------------------------------------------------------
    @property
    def db(self):
        return self.integrator.db

    @property
    def packages(self):
        return list(self.integrator.packages)

    @property
    def time(self):
        return float(self.integrator.current_time)

    @property
    def cycle(self):
        return int(self.integrator.current_cycle)

    def _out(self):
        return self.stream if self.stream is not None else sys.stdout

    # -- start-up --------------------------------------------------------------------------
    def _allocate(self):
        if self._allocated:
            return
        integ = self.integrator
        hook = getattr(integ, "initialize_problem_startup", None)
        if callable(hook):
            hook(self.db)
        else:
            _call_hooks(self.packages, "initialize_problem_startup", self.db)
        self._allocated = True

    def run_startup_iterations(self):
        """Run each package's start-up iteration (SPH: the ideal-H iteration), in order.

        A package takes part by defining ``startup_iteration(db, integrator)``: called once,
        in package order, after every package allocated its fields
        (``initialize_problem_startup``) and before derived start-up data are computed
        (``initialize_problem_startup_dependencies``). The integrator is passed for its
        boundaries (``integrator.boundaries``) and ghost machinery. Its return value, if
        any, is kept in :attr:`startup_results` under the package label.
        """
        for p in self.packages:
            hook = getattr(p, "startup_iteration", None)
            if callable(hook):
                self.startup_results[p.label()] = hook(self.db, self.integrator)

    def _dependencies(self):
        from .state import State, StateDerivatives

        integ = self.integrator
        packages = self.packages
        set_ghosts = getattr(integ, "set_ghost_nodes", None)
        if callable(set_ghosts):
            set_ghosts()
        state = State(self.db, packages)
        derivs = StateDerivatives(self.db, packages)
        apply_ghosts = getattr(integ, "apply_ghost_boundaries", None)
        if callable(apply_ghosts):
            apply_ghosts(state, derivs)
        hook = getattr(integ, "initialize_problem_startup_dependencies", None)
        if callable(hook):
            hook(self.db, state, derivs)
        else:
            _call_hooks(packages, "initialize_problem_startup_dependencies", self.db, state,
                        derivs)
        return state, derivs

    def initialize_problem(self, iterate_h=True):
        """Run the problem start-up (see the class Notes) and record the first history row."""
        t0 = _time.perf_counter()
        self._allocate()
        if iterate_h:
            self.run_startup_iterations()
        self._dependencies()
        self._started = True
        self.startup_seconds += _time.perf_counter() - t0
        self._rows.clear()
        self._record()

    # -- restarts --------------------------------------------------------------------------
    def restart_path(self, cycle=None):
        """Logical restart file name for ``cycle`` (default: the current cycle)."""
        from .io.restart import restart_path

        return restart_path(self.restart_base, self.cycle if cycle is None else cycle)

    def write_restart(self, path=None):
        """Write a restart file now (atomically); returns the file written.

        Parameters
        ----------
        path : str, optional
            Default :meth:`restart_path` of the current cycle.
        """
        from .io.restart import write_restart

        written = write_restart(path or self.restart_path(), self.integrator, self.metadata)
        self.restart_files.append(written)
        self._last_restart_cycle = self.cycle
        self._last_restart_written = (self.cycle, written)
        return written

    def restart_of_this_cycle(self):
        """The restart file of the current cycle: the one written last if it is of this
        cycle (a periodic restart that fell on it), else a new one (:meth:`write_restart`)."""
        last = self._last_restart_written
        if last is not None and last[0] == self.cycle and last[1] in self.restart_files:
            return last[1]
        return self.write_restart()

    def restore(self, path):
        """Continue from a restart file.

        The packages allocate their fields if they have not yet, the file is checked against
        the running problem and restored, derived start-up data are recomputed, and then the
        stored values are applied once more, so a stored value always wins over a recomputed
        one. Nothing is changed when the file is refused.

        Returns
        -------
        spheral.io.Restart

        Raises
        ------
        RestartError
            The file is unreadable, corrupted, of another format, or does not match.
        """
        from .io.restart import read_restart

        t0 = _time.perf_counter()
        # every rank of a divided problem learns of another's refusal
        with agreed(self._domain_comm(), lambda r, what: RestartError(
                f"MPI rank {r} refused the restore: {what}")):
            restart = read_restart(path)
            self._allocate()
            restart.restore(self.integrator)
        self._dependencies()
        restart.restore(self.integrator)
        self._started = True
        self.restored_from = restart.path
        self._last_restart_cycle = self.cycle
        self.startup_seconds += _time.perf_counter() - t0
        self._rows.clear()
        self._record()
        return restart

    def _maybe_dump(self):
        c = self.cycle
        # every rank of a divided problem writes at the same cycles: they learn of another's
        # failed write here and fail together
        with agreed(self._domain_comm(), lambda r, what: OSError(
                f"MPI rank {r} failed to write its file: {what}")):
            if self.restart_step and c % self.restart_step == 0 and c != self._last_restart_cycle:
                self.write_restart()
            if self.snapshot_step and c % self.snapshot_step == 0:
                self.write_snapshot()

    def _domain_comm(self):
        # the communicator of a problem divided between MPI ranks, None when undivided
        domain = domain_boundary(self.db)
        return None if domain is None else domain.comm

    def write_snapshot(self, path=None, extra=None):
        """Write an HDF5 snapshot of the current fields; returns the path.

        Without ``path`` the snapshot is one of the run's series,
        ``<snapshot_base>_cycle<cycle>.h5``, and :attr:`series_file`
        (``<snapshot_base>.xdmf``, which ParaView and VisIt open as a time series, see
        :mod:`spheral.io.xdmf`) is rewritten to include it.
        """
        from . import parallel
        from .io.restart import rank_path
        from .io.snapshot import write_snapshot

        series = path is None
        path = path or rank_path(f"{self.snapshot_base}_cycle{self.cycle:06d}.h5")
        arrays = lists = None
        if series:
            from .io.xdmf import xdmf_arrays

            arrays, lists = xdmf_arrays(self.db)
        comm = self._domain_comm() if series else None
        # a divided problem: every rank learns of another's failed write, and the series
        # shows every rank's part, each from its file
        with agreed(comm, lambda r, what: OSError(
                f"MPI rank {r} failed to write its snapshot: {what}")):
            written = write_snapshot(path, self.db, time=self.time, cycle=self.cycle,
                                     packages=self.packages, extra=extra,
                                     metadata=self.metadata, for_series=arrays)
            self.snapshot_files.append(written)
        if comm is not None:
            parts = comm.allgather((os.path.abspath(written), lists))
            lists = [(f"{item[0]} (rank {r})",) + tuple(item[1:4]) + (own,)
                     for r, (own, ls) in enumerate(parts) for item in ls]
        if series and parallel.rank == 0:
            self._write_series(os.path.abspath(written), lists)
        return written

    def _write_series(self, written, lists):
        from .io.xdmf import read_series, write_series

        if self._series is None:
            # a run continued from a restart keeps the series it had up to this cycle
            self._series = [e for e in read_series(self.series_file)
                            if e[2] < self.cycle and os.path.exists(e[0])]
        self._series = [e for e in self._series if e[0] != written]
        self._series.append((written, self.time, self.cycle, lists))
        write_series(self.series_file, self._series)

    @property
    def series_file(self):
        """The XDMF time series of the snapshots written every ``snapshot_step`` cycles."""
        return f"{self.snapshot_base}.xdmf"

    # -- history ---------------------------------------------------------------------------
    def _record(self):
        if not self._record_history:
            return
        totals = conserved_totals(self.db)
        pe = 0.0
        for p in self.packages:
            hook = getattr(p, "potential_energy", None)
            if callable(hook):
                pe += float(hook(self.db))
        totals["potential_energy"] = pe
        totals["total_energy"] += pe
        totals.update(time=self.time, cycle=self.cycle,
                      dt=float(getattr(self.integrator, "last_dt", float("nan"))),
                      wall_s=self.wall_seconds)
        self._rows.append(totals)

    @property
    def history(self):
        """Conserved totals per recorded step as a dict of numpy arrays (see class docs)."""
        keys = ("time", "cycle", "dt", "mass", "momentum", "momentum_scale", "kinetic_energy",
                "thermal_energy", "potential_energy", "total_energy", "wall_s")
        dim = self.db.dim or 1
        out = {}
        for k in keys:
            vals = [r[k] for r in self._rows]
            if k == "momentum":
                out[k] = np.array(vals, dtype=float).reshape(len(vals), dim)
            elif k == "cycle":
                out[k] = np.array(vals, dtype=np.int64)
            else:
                out[k] = np.array(vals, dtype=float)
        return out

    def conservation(self):
        """Drifts of the conserved totals between the first and the last recorded row.

        Returns
        -------
        dict
            ``{"mass": {...}, "momentum": {...}, "total_energy": {...}}``, each with
            ``initial``, ``final``, ``drift`` (final - initial; for momentum the norm of the
            vector difference) and ``relative_drift``: mass and energy relative to the
            magnitude of the initial value, momentum relative to the largest
            :math:`\\sum_i m_i |v_i|` seen (the initial momentum of a symmetric problem is
            zero). Empty when no history was recorded.
        """
        if not self._rows:
            return {}
        first, last = self._rows[0], self._rows[-1]
        out = {}
        for k in ("mass", "total_energy"):
            a, b = first[k], last[k]
            out[k] = {"initial": a, "final": b, "drift": b - a,
                      "relative_drift": (b - a) / abs(a) if a != 0 else b - a}
        dp = float(np.linalg.norm(last["momentum"] - first["momentum"]))
        scale = max(r["momentum_scale"] for r in self._rows)
        out["momentum"] = {"initial": first["momentum"].tolist(),
                           "final": last["momentum"].tolist(), "drift": dp,
                           "relative_drift": dp / scale if scale > 0 else dp}
        return out

    # -- advancing -------------------------------------------------------------------------
    def advance(self, goal_time, max_steps=None):
        """Step until ``goal_time`` (or ``max_steps`` steps), then write a final restart.

        Parameters
        ----------
        goal_time : float
        max_steps : int, optional
            Stop after this many steps even if the goal was not reached.

        Returns
        -------
        bool
            True when the goal time was reached.

        Raises
        ------
        StepFailedError
            A step reported failure or did not advance the clock. Errors raised by the
            integrator propagate; statistics are printed either way.
        """
        goal_time = float(goal_time)
        if not math.isfinite(goal_time):
            raise ValidationError(f"Controller.advance: goal_time must be finite, got {goal_time}")
        max_steps = _positive_int_or_none("max_steps", max_steps, allow_zero=True)
        reached = self._run(goal_time, max_steps)
        if self.restart_step and self.cycle != self._last_restart_cycle:
            self.write_restart()
        return reached

    def step(self, n=1):
        """Take ``n`` steps with no goal time (the packages' votes choose dt)."""
        n = _positive_int_or_none("n", n, allow_zero=True) or 0
        self._run(math.inf, n)
        return self

    def _done(self, goal_time):
        t = self.time
        return t >= goal_time - 1e-12 * max(1.0, abs(goal_time))

    def _run(self, goal_time, max_steps):
        if not self._started:
            self.initialize_problem()
        integ = self.integrator
        bar = self._bar(goal_time)
        start_wall = _time.perf_counter()
        start_steps = self._steps_taken
        t_start = self.time
        error = None
        try:
            while not self._done(goal_time):
                if max_steps is not None and self._steps_taken - start_steps >= max_steps:
                    break
                if self.stop_request is not None:
                    why = self.stop_request(self)
                    if why:
                        self.stopped = why
                        break
                t_before, c_before = self.time, self.cycle
                ok = integ.step(goal_time)
                if ok is False:
                    raise StepFailedError(
                        f"{type(integ).__name__}.step failed at cycle {c_before}, t={t_before!r} "
                        f"(last dt {getattr(integ, 'last_dt', '?')!r}); the state is as before "
                        "the step")
                if not (self.time > t_before):
                    raise StepFailedError(
                        f"{type(integ).__name__}.step returned success at cycle {c_before} but "
                        f"the time did not advance (t={t_before!r}); stopping instead of "
                        "looping forever")
                self._steps_taken += 1
                self.wall_seconds = self._wall_base + (_time.perf_counter() - start_wall)
                self._record()
                self._maybe_dump()
                if bar is not None:
                    self._update_bar(bar, t_start, goal_time, start_wall, start_steps)
        except BaseException as exc:
            error = exc
            self.last_error = exc
            if isinstance(exc, Exception):
                # a divided problem: the other ranks fail with this one, or the job ends
                fail_together(self.db, exc)
            raise
        finally:
            elapsed = _time.perf_counter() - start_wall
            self._wall_base += elapsed
            self.wall_seconds = self._wall_base
            if bar is not None:
                bar.close()
            if self.print_stats and _rank() == 0:
                self.report(self._steps_taken - start_steps, elapsed, error=error)
        return self._done(goal_time)

    # -- progress bar ----------------------------------------------------------------------
    def progress_enabled(self):
        """True when a progress bar will be shown: ``progress``, a terminal stream, rank 0."""
        if not self.progress or _rank() != 0:
            return False
        isatty = getattr(self._out(), "isatty", None)
        try:
            return bool(isatty and isatty())
        except (ValueError, OSError):  # closed stream
            return False

    def _bar(self, goal_time):
        if not self.progress_enabled():
            return None
        from tqdm import tqdm

        total = goal_time - self.time if math.isfinite(goal_time) else None
        return tqdm(total=total, file=self._out(), unit="t", unit_scale=False,
                    bar_format="{l_bar}{bar}| t {n:.4g}/{total:.4g} [{elapsed}<{remaining}{postfix}]"
                    if total is not None else "{desc} {n:.4g} [{elapsed}{postfix}]",
                    desc=type(self.integrator).__name__, leave=True, dynamic_ncols=True)

    def limiter(self):
        """What limited the last time step, as the integrator reports it (or '')."""
        integ = self.integrator
        for attr in ("dt_limiter", "dt_reason"):
            v = getattr(integ, attr, None)
            if v:
                return str(v)
        return ""

    def _update_bar(self, bar, t_start, goal_time, start_wall, start_steps):
        elapsed = max(_time.perf_counter() - start_wall, 1e-12)
        done = self.time - t_start
        if bar.total is not None:
            done = min(done, bar.total)
        bar.n = done
        limiter = self.limiter()
        if len(limiter) > 32:
            limiter = limiter[:31] + "…"
        bar.set_postfix_str(
            f"t={self.time:.5g}, dt={float(self.integrator.last_dt):.3g}, limiter={limiter}, "
            f"{(self._steps_taken - start_steps) / elapsed:.1f} steps/s", refresh=False)
        bar.refresh()

    # -- statistics ------------------------------------------------------------------------
    def run_stats(self):
        """Run statistics: steps, wall time, integrator counters and phase times."""
        integ = self.integrator
        stats = dict(getattr(integ, "stats", None) or {})
        phases = dict(stats.pop("phase_seconds", {}) or {})
        wall = self.wall_seconds
        steps = self._steps_taken
        out = {
            "steps": steps,
            "cycle": self.cycle,
            "time": self.time,
            "wall_s": wall,
            "startup_s": self.startup_seconds,
            "steps_per_s": steps / wall if wall > 0 else 0.0,
            "phase_seconds": {k: float(v) for k, v in phases.items()},
        }
        for k, v in stats.items():
            if isinstance(v, (int, float, np.integer, np.floating)):
                out[k] = v.item() if hasattr(v, "item") else v
        return out

    def report(self, steps=None, elapsed=None, error=None, file=None):
        """Print run statistics (called automatically at the end of every advance)."""
        out = file or self._out()
        s = self.run_stats()
        steps = s["steps"] if steps is None else steps
        elapsed = s["wall_s"] if elapsed is None else elapsed
        rate = steps / elapsed if elapsed > 0 else 0.0
        head = "run stopped by an error" if error is not None else "run finished"
        lines = [f"{head}: {steps} steps to t={self.time:.6g} (cycle {self.cycle}) in "
                 f"{elapsed:.3f} s, {rate:.1f} steps/s"]
        counters = [f"{k.replace('_', ' ')} {s[k]}" for k in
                    ("rejected_steps", "derivative_evaluations", "neighbor_updates",
                     "ghost_updates") if k in s]
        if counters:
            lines.append("  " + ", ".join(counters))
        phases = s["phase_seconds"]
        if phases:
            total = sum(phases.values()) or 1.0
            parts = [f"{k} {v:.3f} s ({100 * v / total:.0f}%)"
                     for k, v in sorted(phases.items(), key=lambda kv: -kv[1]) if v > 0]
            lines.append("  phases: " + ", ".join(parts))
        cons = self.conservation()
        if cons:
            line = "  conservation (relative drift): " + ", ".join(
                f"{k.replace('_', ' ')} {v['relative_drift']:.3e}" for k, v in cons.items())
            walls = sorted({type(b).__name__ for b in getattr(self.integrator, "boundaries", ())
                            if not isinstance(b, (PeriodicBoundary, DistributedBoundary))})
            if walls and "momentum" in cons:
                # walls and driven nodes exchange momentum with the gas: a change, not a drift
                line += f" (momentum is not conserved with {', '.join(walls)})"
            lines.append(line)
        if error is not None:
            lines.append(f"  error: {type(error).__name__}: {error}")
        try:
            print("\n".join(lines), file=out, flush=True)
        except (ValueError, OSError):
            pass

    def __repr__(self):
        return (f"Controller({type(self.integrator).__name__}, t={self.time!r}, "
                f"cycle={self.cycle})")


def _positive_int_or_none(name, value, allow_zero=False):
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValidationError(f"Controller: {name} must be an integer or None, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ValidationError(f"Controller: {name} must be {'>= 0' if allow_zero else '> 0'}, "
                              f"got {value!r}")
    return int(value)
