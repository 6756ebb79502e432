"""Running a Python script under ``mpiexec`` from the tests (the mpi marker)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MPIEXEC = Path(sys.executable).parent / "mpiexec"

needs_mpiexec = [pytest.mark.mpi,
                 pytest.mark.skipif(not MPIEXEC.exists(), reason="mpiexec not found")]


def launcher(ranks):
    """The command prefix that starts ``ranks`` processes ([] for a serial run)."""
    return [] if ranks is None else [str(MPIEXEC), "-n", str(ranks)]


def stdout(cmd, no_mpi, script, args=(), timeout=300):
    """What ``script`` prints, run under ``cmd`` (a launcher, or [] for a serial run
    without MPI when ``no_mpi``)."""
    out = run(cmd, no_mpi, script, args, timeout)
    assert out.returncode == 0, out.stderr
    return out.stdout


def run(cmd, no_mpi, script, args=(), timeout=300):
    """The finished process of ``script`` under ``cmd`` (see :func:`stdout`)."""
    env = dict(os.environ)
    env.pop("SPHERAL_NO_MPI", None)
    if no_mpi:
        env["SPHERAL_NO_MPI"] = "1"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    # one thread per rank: two ranks on a two-core machine
    env.setdefault("SPHERAL_NUM_THREADS", "1")
    return subprocess.run(cmd + [sys.executable, "-c", script, *map(str, args)], env=env,
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          check=False)
