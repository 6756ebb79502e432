"""What keeps a command-line run's work from being lost: the output directory checked and
cleared before the run, stop requests (SIGTERM, the ``--max-wall`` budget) honoured at a
completed step, and the state at the start of a failed step kept when a run fails; under
mpiexec, a rank that fails alone ends the job instead of leaving the others waiting. Used by
:mod:`spheral.cli`.
"""

import json
import os
import sys

__all__ = ["UsageError", "EXIT_STOPPED", "StopRequests", "wall_budget", "prepare_out",
           "clear_old_run", "write_failed_state", "failure_comm", "leave_together"]

#: a run stopped early on request (SIGTERM, --max-wall) with a restart file written
EXIT_STOPPED = 3


class UsageError(Exception):
    """Bad command-line usage: exit status 2."""


def wall_budget(text):
    """Seconds of an ``HH:MM`` or ``HH:MM:SS`` budget (None for None)."""
    if text is None:
        return None
    parts = str(text).split(":")
    try:
        if len(parts) not in (2, 3) or any(not p.isdigit() for p in parts):
            raise ValueError
        h, m, s = (int(p) for p in (parts + ["0"])[:3])
        if m >= 60 or s >= 60:
            raise ValueError
    except ValueError:
        raise UsageError(f"--max-wall expects HH:MM or HH:MM:SS, got {text!r}") from None
    return 3600.0 * h + 60.0 * m + s


class StopRequests:
    """The stop requests of a command-line run: SIGTERM (what batch schedulers send before
    they kill a job) and the end of the --max-wall budget, asked before every step."""

    def __init__(self, budget):
        import time

        self._clock = time.monotonic
        self.budget = budget
        self.start = self._clock()
        self.asked = 0
        self.signalled = False
        self._previous = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, self._on_term)
        return self

    def __exit__(self, *exc):
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGTERM, self._previous)
        return False

    def _on_term(self, signum, frame):
        self.signalled = True

    def __call__(self, ctrl):
        from . import parallel

        self.asked += 1
        why = None
        if self.signalled:
            why = "SIGTERM"
        elif self.budget is not None:
            elapsed = self._clock() - self.start
            per_step = elapsed / max(self.asked - 1, 1)
            if elapsed + 2.0 * per_step >= self.budget:
                why = f"the --max-wall budget ({self.budget:g} s; {elapsed:.1f} s used)"
        # every rank stops at the same step, or the next collective call would hang
        if parallel.allreduce_max(1.0 if why else 0.0) > 0.0 and why is None:
            why = "a stop request on another MPI rank"
        return why


# what a run writes into --out (files, then directories)
_RUN_FILES = ("summary.json", "profiles.png", "final.h5", "failed.h5")
_RUN_DIRS = ("restart", "snapshots")


def clear_old_run(out, overwrite):
    """Refuse an --out that holds an earlier run's outputs (its restarts could be taken for
    this run's), unless ``overwrite``: then remove them, and any temporary files that a
    killed run left behind, first."""
    from . import parallel

    if parallel.size > 1:
        # rank 0 looks and removes; every rank then gives its verdict (the ranks would race
        # to remove the same files, and one fail on a file another removed)
        said = None
        if parallel.rank == 0:
            try:
                _clear_old_run(out, overwrite)
            except UsageError as exc:
                said = str(exc)
            except OSError as exc:
                said = f"--out {out!r}: the earlier run's outputs cannot be removed ({exc})"
        said = parallel.comm.bcast(said, root=0)
        if said is not None:
            raise UsageError(said)
        return
    _clear_old_run(out, overwrite)


def _clear_old_run(out, overwrite):
    import glob
    import shutil

    if not os.path.isdir(out):
        return
    old = [n for n in _RUN_FILES + _RUN_DIRS if os.path.exists(os.path.join(out, n))]
    stale = glob.glob(os.path.join(out, ".*.tmp")) + glob.glob(os.path.join(out, "*", ".*.tmp"))
    if old and not overwrite:
        what = ""
        try:
            with open(os.path.join(out, "summary.json")) as f:
                s = json.load(f)
            what = (f" (scene {s.get('scene')!r}, {s.get('status')}, t = {s.get('time')}, "
                    f"{s.get('steps')} steps)")
        except (OSError, ValueError, AttributeError):
            pass
        raise UsageError(f"--out {out!r} holds an earlier run{what}: {', '.join(old)}; give "
                         "another --out, or --overwrite to remove that run's outputs first")
    for path in stale:
        os.unlink(path)
    for name in old:
        path = os.path.join(out, name)
        if os.path.isdir(path):
            shutil.rmtree(path)
        else:
            os.unlink(path)


def prepare_out(out):
    """Create the output directory ``out`` and prove it writable, before any work is done:
    a run whose outputs cannot be written would otherwise be lost at its end."""
    import tempfile

    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out {out!r} exists and is not a directory; name a directory")
    try:
        os.makedirs(out, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".spheral-probe-"):
            pass
    except OSError as exc:
        raise UsageError(f"--out {out!r} cannot be written ({exc.strerror or exc}); name a "
                         "writable directory") from None
    return out


def write_failed_state(ctrl, out):
    """After a failed step (the state is that of the beginning of the failed step: the last
    one the integrator accepted), write it as a restart file ``failed.h5`` in ``out``;
    ``{}`` if it cannot be written (the error of the run is what is reported)."""
    try:
        return {"failed_state": ctrl.write_restart(os.path.join(out, "failed.h5"))}
    except Exception:  # pragma: no cover - e.g. a state that cannot be serialised
        return {}


def failure_comm():
    """Under mpiexec, a communicator of its own for the ranks' last meeting after a failure
    (:func:`leave_together`); None in a serial process."""
    from . import parallel

    return parallel.comm.Dup() if parallel.size > 1 else None


def leave_together(comm, error):
    """A rank that fails leaves when every rank has failed too; when the others do not
    within :data:`~spheral.boundaries.distributed.FAILURE_WAIT_SECONDS` (they wait in an
    exchange this rank will never join, or go on alone), it ends the MPI job, which would
    otherwise hang."""
    if comm is None:
        return
    from .boundaries.distributed import wait_or_abort

    sys.stderr.flush()
    wait_or_abort(comm, comm.Ibarrier(), error)
