"""The content of ``summary.json`` and how it is written: shared by ``spheral run`` and
``spheral bench`` (spheral.cli, spheral.bench)."""

import json
import math

from . import parallel
from ._version import __version__
from .boundaries.distributed import domain_boundary

__all__ = ["build_summary", "finite", "one_line", "write_summary"]


def one_line(exc):
    """``exc`` as one line: its type and its message with the whitespace collapsed."""
    msg = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def finite(obj):
    """JSON-safe copy: numpy scalars/arrays to Python, NaN/inf to None."""
    import numpy as np

    if isinstance(obj, dict):
        return {str(k): finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    return str(obj)


def _nodes_per_rank(db):
    """The internal nodes each rank owns: gathered over the ranks when the nodes were
    distributed (every rank builds the summary then), else every rank holds all of them."""
    if domain_boundary(db) is None:
        return [int(db.n_internal)] * int(parallel.size)
    return [int(n) for n in parallel.comm.allgather(int(db.n_internal))]


def build_summary(ctrl, problem, scene, status="ok", error=None, files=None, goal_time=None):
    """The content of ``summary.json`` (the keys are listed in the output guide)."""
    stats = ctrl.run_stats()
    errors = {}
    if problem.errors is not None and error is None:
        with parallel.gathered(problem.db):
            errors = problem.errors(problem.db, ctrl.time)
    spec = scene.spec()
    spec.pop("text", None)
    per_rank = _nodes_per_rank(problem.db)
    integ = ctrl.integrator
    counters = {k: v for k, v in stats.items()
                if k not in ("steps", "cycle", "time", "wall_s", "startup_s", "steps_per_s",
                             "phase_seconds")}
    summary = {
        "scene": scene.name,
        "status": status,
        "error": None if error is None else one_line(error),
        "options": dict(scene.params),
        "scene_spec": spec,
        "spheral_version": __version__,
        "integrator": type(integ).__name__,
        "n_nodes": int(sum(per_rank)),
        # MPI ranks, and the internal nodes each owns
        "ranks": int(parallel.size),
        "nodes_per_rank": per_rank,
        "dimension": problem.db.dim,
        "goal_time": goal_time if goal_time is not None else problem.goal_time,
        "time": ctrl.time,
        "cycle": ctrl.cycle,
        "steps": stats["steps"],
        "reached_goal_time": bool(ctrl._done(goal_time if goal_time is not None
                                             else problem.goal_time)),
        "wall_s": stats["wall_s"],
        "startup_s": stats["startup_s"],
        "steps_per_s": stats["steps_per_s"],
        "phase_seconds": stats["phase_seconds"],
        "counters": counters,
        "errors": errors,
        # the dt votes of the last selection, and what limited dt: why a run stalled
        "dt_votes": [{"package": label, "dt": dt, "reason": why}
                     for label, dt, why in getattr(integ, "last_votes", ())],
        "dt_limiter": getattr(integ, "dt_limiter", None),
        "dt_reason": getattr(integ, "dt_reason", None),
        "conservation": ctrl.conservation(),
        "info": dict(problem.info or {}),
        "restarted_from": ctrl.restored_from,
        "files": files or {},
    }
    return finite(summary)


def write_summary(path, summary):
    """Write ``summary`` as JSON (atomically: a hidden temporary file, fsynced, renamed)."""
    from .io._tree import write_atomically

    text = json.dumps(summary, indent=2, sort_keys=False, allow_nan=False) + "\n"
    return write_atomically(path, lambda fh: fh.write(text.encode("utf-8")))
