"""MPI through mpi4py, or a one-rank stand-in when mpi4py or MPI is absent.

Everything here works in a serial Python without mpi4py: ``size`` is 1, ``rank`` is 0 and
the reductions return their argument. mpi4py is imported lazily, on the first use of
:data:`comm`, :data:`rank`, :data:`size` or a reduction, and only in a process an MPI
launcher started (``mpiexec``/``mpirun`` of MPICH or Open MPI, ``srun``, Cray's PALS: it
finds their environment variables, :data:`LAUNCHER_ENV`), so that neither ``import
spheral`` nor a serial run pays for initialising MPI (about 0.1 s). ``SPHERAL_MPI=1``
initialises it in any process (a one-rank MPI run without a launcher); ``SPHERAL_NO_MPI``
(any non-empty value other than ``"0"``) never, and wins over ``SPHERAL_MPI``.

Attributes
----------
comm : mpi4py.MPI.Comm or SerialComm
    ``MPI.COMM_WORLD``, or a :class:`SerialComm` when running without MPI.
rank : int
    This process's rank in :data:`comm` (0 without MPI).
size : int
    Number of ranks (1 without MPI).

Examples
--------
>>> from spheral import parallel
>>> parallel.allreduce_min(0.25) if parallel.size == 1 else 0.25
0.25
>>> float(parallel.allreduce_sum(2.0)) == 2.0 * parallel.size
True
"""

import os
import threading

import numpy as np

from .errors import ParallelError

__all__ = [
    "NO_MPI_ENV",
    "MPI_ENV",
    "LAUNCHER_ENV",
    "SerialComm",
    "comm",
    "rank",
    "size",
    "mpi_enabled",
    "allreduce_min",
    "allreduce_max",
    "allreduce_sum",
    "barrier",
    "distribute",
    "gathered",
]

NO_MPI_ENV = "SPHERAL_NO_MPI"
MPI_ENV = "SPHERAL_MPI"

#: Environment variables one of which every MPI launcher sets in the processes it starts
#: (MPICH's Hydra: PMI_RANK, PMI_SIZE; Open MPI: OMPI_COMM_WORLD_SIZE; PMIx: PMIX_RANK;
#: MVAPICH: MV2_COMM_WORLD_SIZE; Cray PALS: PALS_RANKID; Slurm's PMI: PMI_SIZE too)
LAUNCHER_ENV = ("PMI_RANK", "PMI_SIZE", "PMIX_RANK", "OMPI_COMM_WORLD_SIZE",
                "MV2_COMM_WORLD_SIZE", "PALS_RANKID", "MPI_LOCALNRANKS")

_lock = threading.Lock()
_backend = None  # (comm, MPI module or None), resolved once


class SerialComm:
    """The one-rank communicator used when MPI is not available (or disabled).

    It offers the few ``mpi4py.MPI.Comm`` methods spheral uses, with their one-rank
    meaning: reductions and broadcasts return their argument, barriers return at once.
    """

    rank = 0
    size = 1

    def Get_rank(self):
        return 0

    def Get_size(self):
        return 1

    def allreduce(self, obj, op=None):
        return obj

    def bcast(self, obj, root=0):
        return obj

    def gather(self, obj, root=0):
        return [obj]

    def allgather(self, obj):
        return [obj]

    def Barrier(self):
        return None

    barrier = Barrier

    def __repr__(self):
        return "SerialComm(rank=0, size=1)"


def _flag(name):
    return os.environ.get(name, "").strip() not in ("", "0")


def _disabled():
    if _flag(NO_MPI_ENV):
        return True
    return not (_flag(MPI_ENV) or any(os.environ.get(k) for k in LAUNCHER_ENV))


def _launched_size():
    """The number of ranks a launcher's environment announces (1 if none does)."""
    for key in ("PMI_SIZE", "OMPI_COMM_WORLD_SIZE", "MV2_COMM_WORLD_SIZE"):
        value = os.environ.get(key)
        if value:
            try:
                return max(int(value), 1)
            except ValueError:
                continue
    return 1


def _warn_if_launched(exc):
    """A launcher started several ranks but mpi4py cannot be imported: each rank would run
    the whole problem alone and write the same output files. Say so (every rank)."""
    n = _launched_size()
    if n > 1:
        import warnings

        from .errors import SpheralWarning

        warnings.warn(
            f"spheral: an MPI launcher started {n} ranks, but mpi4py could not be imported "
            f"({type(exc).__name__}: {exc}); every rank runs the whole problem on its own and "
            f"writes the same files. Install the 'mpi' extra, or run one process "
            f"({NO_MPI_ENV}=1 silences this)", SpheralWarning, stacklevel=3)


def _resolve():
    global _backend
    if _backend is None:
        with _lock:
            if _backend is None:
                backend = (SerialComm(), None)
                if not _disabled():
                    try:
                        from mpi4py import MPI  # noqa: PLC0415  (lazy on purpose)
                    except Exception as exc:  # mpi4py missing, or its MPI library cannot load
                        _warn_if_launched(exc)
                    else:
                        backend = (MPI.COMM_WORLD, MPI)
                _backend = backend
    return _backend


def mpi_enabled():
    """True when mpi4py is in use (even with a single rank)."""
    return _resolve()[1] is not None


def __getattr__(name):
    # PEP 562: comm, rank and size are resolved on first access, not at import
    if name == "comm":
        return _resolve()[0]
    if name == "rank":
        return int(_resolve()[0].Get_rank())
    if name == "size":
        return int(_resolve()[0].Get_size())
    raise AttributeError(f"module 'spheral.parallel' has no attribute {name!r}")


def _reduce(x, opname):
    c, mpi = _resolve()
    if mpi is None or c.Get_size() == 1:
        return x
    op = getattr(mpi, opname)
    try:
        if isinstance(x, np.ndarray):
            send = np.ascontiguousarray(x)
            out = np.empty_like(send)
            c.Allreduce(send, out, op=op)
            return out
        return c.allreduce(x, op=op)
    except Exception as exc:
        raise ParallelError(
            f"allreduce ({opname}) of {type(x).__name__} failed on rank {c.Get_rank()} of "
            f"{c.Get_size()}: {exc}"
        ) from exc


def allreduce_min(x):
    """Minimum of ``x`` over all ranks (``x`` itself with one rank).

    Parameters
    ----------
    x : float, int or numpy.ndarray
        The local value; arrays are reduced elementwise.

    Returns
    -------
    same type as ``x``

    Raises
    ------
    ParallelError
        If the MPI reduction fails.
    """
    return _reduce(x, "MIN")


def allreduce_max(x):
    """Maximum of ``x`` over all ranks (``x`` itself with one rank); see :func:`allreduce_min`."""
    return _reduce(x, "MAX")


def allreduce_sum(x):
    """Sum of ``x`` over all ranks (``x`` itself with one rank); see :func:`allreduce_min`."""
    return _reduce(x, "SUM")


def barrier():
    """Wait for every rank (returns at once with one rank)."""
    c, mpi = _resolve()
    if mpi is None or c.Get_size() == 1:
        return
    try:
        c.Barrier()
    except Exception as exc:
        raise ParallelError(f"MPI barrier failed on rank {c.Get_rank()}: {exc}") from exc


def distribute(db, weights=None, comm=None, carry=None):
    """Divide the nodes of ``db`` over the MPI ranks along a Morton curve; see
    :func:`spheral._domains.distribute` (a no-op returning None with one rank)."""
    from ._domains import distribute as _distribute
    return _distribute(db, _resolve()[0] if comm is None else comm, weights=weights,
                       carry=carry)


def gathered(db, comm=None):
    """Context manager: the whole problem's nodes on every rank, in global-id order, inside
    the block; see :func:`spheral._domains.gathered`."""
    from ._domains import gathered as _gathered
    return _gathered(db, _resolve()[0] if comm is None else comm)


def _reset_for_tests():
    """Forget the resolved backend (tests toggling ``SPHERAL_NO_MPI`` in-process)."""
    global _backend
    with _lock:
        _backend = None
