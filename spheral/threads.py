"""Threads of the compiled pair passes.

The SPH package's pair passes (density, hydrodynamics, compatible energy, conduction) and
the smoothing-scale moments run block by block on up to :func:`get_num_threads` threads
(OpenMP, where the build had it; see :mod:`spheral._kernels._pair_blocks`), and so do the
neighbour search (over runs of its cells, then over its blocks of owners) and the per-node
passes of the hydro and smoothing-scale packages (in runs of at least 4096 nodes). Their
results are the same bit for bit for every thread count, so the count is only a matter of
speed.

The default is the number of cores this process may use (``os.sched_getaffinity``),
divided by the number of MPI ranks on the same host (at least 1), so that ranks times
threads do not oversubscribe the machine. The environment variable
``SPHERAL_NUM_THREADS`` sets it at start-up; :func:`set_num_threads` at any time, also
between two steps of a run.

A process started by ``fork`` runs its pair passes on one thread: GNU OpenMP's threads do
not survive a fork, and a parallel region in a child forked after the parent used threads
can hang, so raising the count there is at the caller's risk (start workers with
``multiprocessing``'s "spawn" or "forkserver" instead).

``import spheral`` sets ``OMP_WAIT_POLICY=PASSIVE`` unless the variable is set already (it
has no effect when another library loaded an OpenMP runtime first, and processes started
from this one inherit it):
threads that spin between parallel regions (the runtime's default) made two processes of
two threads each on a two-core machine 2.0x slower per pass than one thread each; waiting
passively they take the same time as one thread each, and a single process is as fast.

Examples
--------
>>> import spheral as sph
>>> sph.set_num_threads(1)
>>> sph.get_num_threads()
1
"""

import os
import sys
import warnings

from .errors import SpheralWarning, ValidationError

__all__ = ["ENV", "LOCAL_RANKS_ENV", "PAIRS_PER_THREAD", "get_num_threads", "set_num_threads",
           "default_num_threads", "available_cores", "ranks_on_host", "threads_for", "openmp"]

ENV = "SPHERAL_NUM_THREADS"
#: Variables in which MPI launchers give the number of ranks on this host (MPICH's Hydra,
#: Open MPI, MVAPICH, Cray PALS, Slurm when every node runs the same number of tasks)
LOCAL_RANKS_ENV = ("MPI_LOCALNRANKS", "OMPI_COMM_WORLD_LOCAL_SIZE", "MV2_COMM_WORLD_LOCAL_SIZE",
                   "PALS_LOCAL_SIZE", "SLURM_NTASKS_PER_NODE")

#: Fewest pairs per thread for a pass to start threads: below, handing the work out costs
#: more than it saves (the sums are the same either way)
PAIRS_PER_THREAD = 8192

_n = None


def available_cores():
    """Cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def ranks_on_host():
    """MPI ranks on this host: from the launcher's environment, else, when MPI is already
    running with more than one rank, all of them (the count of one host would need a
    collective call, which the ranks need not all reach together), else 1."""
    for name in LOCAL_RANKS_ENV:
        value = os.environ.get(name, "").strip()
        if value.isdigit() and int(value) > 0:
            return int(value)
    # MPI runs through spheral.parallel only once that module has started it; looked up,
    # not imported (the thread count is asked for by the neighbour search, below it)
    parallel = sys.modules.get(__name__.rpartition(".")[0] + ".parallel")
    if (parallel is not None and parallel._backend is not None
            and parallel._backend[1] is not None):
        return max(1, parallel._backend[0].Get_size())
    return 1


def default_num_threads():
    """``SPHERAL_NUM_THREADS`` if set (a positive integer; anything else warns and is
    ignored), else the available cores over the ranks on this host, at least 1."""
    value = os.environ.get(ENV, "").strip()
    if value:
        if value.isdigit() and int(value) > 0:
            return int(value)
        warnings.warn(f"{ENV}={os.environ[ENV]!r} is not a positive integer; ignored",
                      SpheralWarning, stacklevel=2)
    return max(1, available_cores() // ranks_on_host())


def get_num_threads():
    """Threads the pair passes use."""
    global _n
    if _n is None:
        _n = default_num_threads()
    return _n


def set_num_threads(n):
    """Use ``n`` threads (an integer >= 1) in the pair passes from now on.

    Raises
    ------
    ValidationError
        ``n`` is not an integer >= 1.
    """
    global _n
    if isinstance(n, bool) or not isinstance(n, int) and not (
            hasattr(n, "__index__") and not isinstance(n, float)):
        raise ValidationError(f"set_num_threads: n must be an integer >= 1, got {n!r}")
    n = int(n)
    if n < 1:
        raise ValidationError(f"set_num_threads: n must be an integer >= 1, got {n!r}")
    _n = n


def threads_for(npairs, widest):
    """Threads a blocked pass of ``npairs`` pairs runs on when its widest colour has
    ``widest`` blocks: at most :func:`get_num_threads`, one per :data:`PAIRS_PER_THREAD`
    pairs and one per block of that colour, at least 1."""
    return max(1, min(get_num_threads(), int(npairs) // PAIRS_PER_THREAD, int(widest)))


#: the schedule of a pass that runs once over every pair, on one thread
_UNBLOCKED = {"blocks": None, "ghost_rows": None, "nthreads": 1}


def _at_most_now(schedule):
    """``schedule`` (a pass's ``blocks``, ``ghost_rows``, ``nthreads``) with no more threads
    than the process uses now: a schedule kept from an earlier evaluation (the pair
    accelerations') runs on one thread in a child forked since."""
    n = _n
    if schedule["nthreads"] > 1 and (n is None or n < schedule["nthreads"]):
        return dict(schedule, nthreads=1 if n is None else n)
    return schedule


def openmp():
    """True if the pair passes were built with OpenMP (else they run on one thread)."""
    from ._kernels import _pair_blocks

    return _pair_blocks.openmp()


def _after_fork_in_child():
    global _n
    _n = 1


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)
