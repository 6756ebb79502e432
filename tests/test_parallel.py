"""spheral.parallel: lazy mpi4py, one-rank stand-in, reductions (also under mpiexec)."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from spheral import parallel

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = shutil.which("mpiexec") or (
    str(Path(sys.executable).parent / "mpiexec")
    if (Path(sys.executable).parent / "mpiexec").exists() else None)


def run_python(code, env_extra=None, timeout=120):
    env = dict(os.environ)
    env.pop(parallel.NO_MPI_ENV, None)
    for k, v in (env_extra or {}).items():
        if v is None:
            env.pop(k, None)          # None: not set at all
        else:
            env[k] = v
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env,
                         capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_does_not_initialise_mpi():
    out = run_python("""
        import sys
        import spheral, spheral.parallel, spheral.integrators
        print('mpi4py' in sys.modules)
    """)
    assert out == "False"


def test_a_process_no_launcher_started_runs_without_mpi():
    """Serial runs do not pay for MPI: without a launcher's environment mpi4py is not
    imported; SPHERAL_MPI=1 asks for it (a one-rank MPI run), SPHERAL_NO_MPI wins."""
    code = """
        import sys
        from spheral import parallel
        print(parallel.size, parallel.mpi_enabled(), 'mpi4py' in sys.modules)
    """
    clean = {k: None for k in parallel.LAUNCHER_ENV}
    assert run_python(code, clean) == "1 False False"
    pytest.importorskip("mpi4py")
    assert run_python(code, {**clean, parallel.MPI_ENV: "1"}) == "1 True True"
    assert run_python(code, {**clean, parallel.MPI_ENV: "1", parallel.NO_MPI_ENV: "1"}) == \
        "1 False False"


def test_no_mpi_switch_gives_a_serial_communicator_without_mpi4py():
    out = run_python("""
        import sys
        import numpy as np
        from spheral import parallel
        a = np.array([1.0, -2.0])
        print(parallel.size, parallel.rank, type(parallel.comm).__name__,
              parallel.allreduce_min(3.5), parallel.allreduce_sum(2),
              parallel.allreduce_max(a) is a, parallel.barrier(), parallel.mpi_enabled(),
              'mpi4py' in sys.modules)
    """, {parallel.NO_MPI_ENV: "1"})
    assert out == "1 0 SerialComm 3.5 2 True None False False"


def test_one_rank_reductions_return_their_argument():
    a = np.arange(3.0)
    assert parallel.size == 1 and parallel.rank == 0
    assert parallel.allreduce_min(0.25) == 0.25
    assert parallel.allreduce_max(7) == 7
    np.testing.assert_array_equal(parallel.allreduce_sum(a), a)
    parallel.barrier()
    with pytest.raises(AttributeError, match="no attribute"):
        parallel.not_a_thing


def test_serial_comm_has_the_one_rank_meaning():
    c = parallel.SerialComm()
    assert (c.Get_rank(), c.Get_size(), c.rank, c.size) == (0, 1, 0, 1)
    assert c.allreduce(4.0) == 4.0 and c.bcast("x") == "x"
    assert c.gather(1) == [1] and c.allgather(2) == [2] and c.Barrier() is None


@pytest.mark.mpi
@pytest.mark.skipif(MPIEXEC is None, reason="mpiexec not found")
def test_reductions_over_two_ranks():
    code = textwrap.dedent("""
        import numpy as np
        from spheral import parallel
        r = parallel.rank
        vals = (parallel.allreduce_min(r + 1.5), parallel.allreduce_max(r + 1.5),
                parallel.allreduce_sum(r + 1), parallel.allreduce_sum(np.array([r, 1.0])).tolist())
        parallel.barrier()
        lines = parallel.comm.gather(" ".join(map(str, (parallel.size, r) + vals)), root=0)
        if r == 0:  # one writer: no interleaved output
            print("\\n".join(lines), flush=True)
    """)
    env = dict(os.environ)
    env.pop(parallel.NO_MPI_ENV, None)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([MPIEXEC, "-n", "2", sys.executable, "-c", code], env=env,
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = sorted(out.stdout.strip().splitlines())
    assert lines == ["2 0 1.5 2.5 3 [1.0, 2.0]", "2 1 1.5 2.5 3 [1.0, 2.0]"]


def test_a_launcher_without_mpi4py_is_said_not_silent(monkeypatch):
    """mpiexec -n 4 with mpi4py missing used to give four silent serial runs writing the
    same files; now every rank warns (and a launcher of one rank stays quiet)."""
    import warnings

    import spheral.parallel as par
    from imports import block_import

    block_import(monkeypatch, "mpi4py")
    for env in ("SPHERAL_NO_MPI", "SPHERAL_MPI", "PMI_SIZE", "PMI_RANK"):
        monkeypatch.delenv(env, raising=False)
    monkeypatch.setenv("PMI_RANK", "0")
    monkeypatch.setenv("PMI_SIZE", "4")
    monkeypatch.setattr(par, "_backend", None)
    from spheral.errors import SpheralWarning

    with pytest.warns(SpheralWarning, match="started 4 ranks, but mpi4py could not be"):
        assert par.size == 1
    monkeypatch.setenv("PMI_SIZE", "1")
    monkeypatch.setattr(par, "_backend", None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert par.size == 1
    monkeypatch.setattr(par, "_backend", None)
