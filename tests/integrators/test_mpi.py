"""Under mpiexec every rank takes the global minimum dt; BackwardEuler's explicit and
implicit votes included; CVODE refuses to run."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MPIEXEC = Path(sys.executable).parent / "mpiexec"

pytestmark = [pytest.mark.mpi,
              pytest.mark.skipif(not MPIEXEC.exists(), reason="mpiexec not found")]

SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, "tests/integrators")
    import spheral as sph
    from spheral import parallel
    from spheral.integrators import SynchronousRK2, BackwardEuler, CVODEIntegrator
    from _odes import Decay

    nl = sph.NodeList("line", n=2, dim=1)
    db = sph.DataBase([nl])
    vote = 0.1 if parallel.rank == 0 else 0.04   # rank 1 limits the step
    integ = SynchronousRK2(db, [Decay(nl, vote=vote, name=f"rank{parallel.rank}")])
    integ.step(1.0)
    integ.step(1.0)
    be = BackwardEuler(db, [Decay(nl, vote=vote, name=f"rank{parallel.rank}")],
                       explicit_startup_cycles=1)
    be.step(1.0)                                   # explicit start-up
    be.step(1.0)                                   # implicit, multiplier 1
    be.step(1.0)                                   # implicit, multiplier 2
    try:
        CVODEIntegrator(db, [Decay(nl, vote=vote)]).step(1.0)
        cvode = "ran"
    except sph.IntegratorError as exc:
        cvode = "refused" if "MPI" in str(exc) else repr(exc)
    line = (f"{parallel.rank} {integ.last_dt} {integ.current_time} {integ.dt_limiter} "
            f"{be.last_dt} {be.dt_limiter} {be.dt_reason.endswith('(on MPI rank 1)')} {cvode}")
    lines = parallel.comm.gather(line, root=0)   # one writer: no interleaved output
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_dt_is_the_global_minimum_over_ranks():
    env = dict(os.environ)
    env.pop("SPHERAL_NO_MPI", None)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-c", SCRIPT], env=env,
                         capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    lines = sorted(out.stdout.strip().splitlines())
    # rank 0 names the package of the rank that limited the step
    # BackwardEuler: rank 1's vote times the multiplier on both ranks (the limiter is the
    # package at the limiting rank's place in each rank's list)
    assert lines == ["0 0.04 0.08 rank1 on MPI rank 1 0.08 rank0 True refused",
                     "1 0.04 0.08 rank1 0.08 rank1 False refused"]
