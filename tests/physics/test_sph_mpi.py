"""SPH runs under ``mpiexec -n 2`` of a set-up not distributed (every rank runs the whole
problem) give the serial result bit for bit: the ranks agree on every dt through the global
minimum. The divided runs are tested in tests/mpi."""

import textwrap

import pytest
from mpirun import MPIEXEC, needs_mpiexec, stdout

pytestmark = needs_mpiexec

# a walled 1D Sod run and a few steps of the 2D Noh quarter disc (wall ghosts, edges)
SCRIPT = textwrap.dedent("""
    import hashlib
    import numpy as np
    from spheral import parallel
    from spheral.scenes.noh import Noh
    from spheral.scenes.sod import Sod

    def digest(problem, steps=None):
        integ = problem.integrator
        taken = 0
        while integ.current_time < problem.goal_time * (1 - 1e-12) and taken != steps:
            integ.step(problem.goal_time)
            taken += 1
        h = hashlib.sha256()
        for nl in problem.db.node_lists:
            for a in (nl.position.values, nl.velocity.values, nl.mass_density[:],
                      nl.specific_thermal_energy[:], nl.H.values):
                h.update(np.ascontiguousarray(a).tobytes())
        return f"{integ.current_cycle}:{integ.current_time!r}:{h.hexdigest()}"

    line = " ".join([str(parallel.size), digest(Sod(n=100).build()),
                     digest(Noh(geometry="cylindrical", n=20).build(), steps=15)])
    lines = parallel.comm.gather(line, root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def _stdout(cmd, no_mpi, script=SCRIPT, args=()):
    return stdout(cmd, no_mpi, script, args)


def _run(cmd, no_mpi):
    return _stdout(cmd, no_mpi).split()


def test_two_ranks_reproduce_the_serial_run():
    serial = _run([], no_mpi=True)
    parallel = _run([str(MPIEXEC), "-n", "2"], no_mpi=False)
    assert serial[0] == "1" and parallel[0::3] == ["2", "2"]
    assert parallel[1::3] == [serial[1]] * 2 and parallel[2::3] == [serial[2]] * 2
    assert float(serial[1].split(":")[1]) == 0.2        # the Sod run went to its end
    assert int(serial[2].split(":")[0]) == 15


# the conservation totals and summary.json of a 2-rank run: a set-up built on every rank
# holds every node there (its totals are one copy's, not the sum of the copies), and
# `spheral run` divides the nodes between the ranks, whose totals add up to the serial ones
TOTALS = textwrap.dedent("""
    import json, sys
    from spheral import parallel
    from spheral.cli import main
    from spheral.controller import conserved_totals
    from spheral.scenes.sod import Sod

    masses = parallel.comm.gather(repr(conserved_totals(Sod(n=50).build().db)["mass"]), root=0)
    out = sys.argv[1] + "/run" + str(parallel.size)
    assert main(["run", "sod", "--set", "n=50", "--set", "goal_time=0.01", "--out", out,
                 "--no-plot"]) == 0
    parallel.comm.barrier()
    if parallel.rank == 0:              # rank 0 wrote summary.json; it alone prints
        s = json.load(open(out + "/summary.json"))
        print("RESULT", " ".join(masses), s["n_nodes"], s["ranks"], s["nodes_per_rank"],
              repr(s["conservation"]["mass"]["final"]), flush=True)
""")


def test_two_ranks_report_the_whole_problems_totals(tmp_path):
    res = {}
    for cmd in ([], [str(MPIEXEC), "-n", "2"]):
        out = _stdout(cmd, not cmd, TOTALS, [str(tmp_path)])
        res[len(cmd) > 0] = [ln for ln in out.splitlines() if ln.startswith("RESULT ")]
    (serial,), (two,) = res[False], res[True]
    _, m, n, ranks, n_list, final = serial.split(" ", 5)
    assert n == "56" and ranks == "1" and n_list == "[56]" and float(final) == float(m)
    # the same mass on both ranks' copies, the serial one; the run's nodes divided between
    # the ranks, and the summary's mass the whole tube's
    _, m0, m1, n2, ranks2, rest = two.split(" ", 5)
    per_rank, final2 = rest.rsplit(" ", 1)
    assert m0 == m1 == m and n2 == n and ranks2 == "2"
    counts = [int(c) for c in per_rank.strip("[]").split(",")]
    assert len(counts) == 2 and min(counts) > 0 and sum(counts) == 56
    assert float(final2) == pytest.approx(float(final), rel=1e-12)
