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
            f"{be.last_dt} {be.dt_limiter} {cvode}")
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
    # BackwardEuler: rank 1's vote times the multiplier on both ranks, named alike
    assert lines == ["0 0.04 0.08 rank1 on MPI rank 1 0.08 rank1 on MPI rank 1 refused",
                     "1 0.04 0.08 rank1 0.08 rank1 refused"]


FAILED_VOTE = textwrap.dedent("""
    import sys
    sys.path.insert(0, "tests/integrators")
    import spheral as sph
    from spheral import parallel
    from spheral.errors import NonFiniteError
    from spheral.integrators import SynchronousRK2, BackwardEuler
    from _odes import Decay

    calls = [0]

    def vote(t, state):
        calls[0] += 1
        if parallel.rank == 1 and calls[0] == 3:
            raise NonFiniteError("planted in rank 1's dt vote")
        return 0.04

    nl = sph.NodeList("line", n=2, dim=1)
    cls = {"SynchronousRK2": SynchronousRK2, "BackwardEuler": BackwardEuler}[sys.argv[1]]
    integ = cls(sph.DataBase([nl]), [Decay(nl, vote=vote)])
    try:
        for _ in range(4):
            integ.step(1.0)
        line = f"{parallel.rank} ok"
    except sph.StepFailedError as exc:
        line = f"{parallel.rank} {type(exc.__cause__ or exc).__name__}"
    lines = parallel.comm.gather(line, root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


@pytest.mark.parametrize("method", ["SynchronousRK2", "BackwardEuler"])
def test_a_dt_vote_failed_on_one_rank_fails_the_step_on_every_rank(method):
    env = dict(os.environ)
    env.pop("SPHERAL_NO_MPI", None)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([str(MPIEXEC), "-n", "2", sys.executable, "-c", FAILED_VOTE, method],
                         env=env, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["0", "TimeStepError", "1", "TimeStepError"]


FAILED_SOLVE = textwrap.dedent("""
    import re
    from spheral import parallel
    from spheral.integrators import BackwardEuler
    from spheral.scenes import load

    p = load("conduction", n=40).build()
    integ = BackwardEuler(p.db, [p.integrator.packages[0]], max_iterations=1, rtol=1e-15,
                          explicit_startup_cycles=0, explicit_fallback=False, dt_max=0.1,
                          preconditioner="none")
    if parallel.size > 1:
        parallel.distribute(p.db)
    try:
        integ.step(1.0)
        line = "ok"
    except Exception as exc:
        line = re.search(r"is in '[^']*' at [a-z ]*\\d+", str(exc)).group(0)
    lines = parallel.comm.gather(line, root=0) if parallel.size > 1 else [line]
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_a_divided_solve_that_fails_names_the_node_of_the_whole_problem():
    """Every rank names the largest residual of the whole problem, by global id: the node
    the serial solve names."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")

    def said(cmd, no_mpi):
        e = dict(env)
        e.pop("SPHERAL_NO_MPI", None)
        if no_mpi:
            e["SPHERAL_NO_MPI"] = "1"
        out = subprocess.run(cmd + [sys.executable, "-c", FAILED_SOLVE], env=e,
                             capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        return out.stdout.split("\n")[:-1]

    serial = said([], True)
    node = serial[0].rpartition(" ")[2]
    assert serial == [f"is in 'specific thermal energy|gas' at node {node}"]
    assert said([str(MPIEXEC), "-n", "2"], False) == [
        f"is in 'specific thermal energy|gas' at the node of global id {node}"] * 2
