"""Domain decomposition under ``mpiexec``: each rank owns part of the nodes
(:func:`spheral.parallel.distribute`), pairs across ranks go through the
DistributedBoundary, and the gathered result is the serial run's.

The runs are short (two cores): a whole Sod tube, 40 steps of the 2D Noh quarter disc, 30
of the 3D Sedov octant and a whole 1D conduction pulse (BackwardEuler), on 2 ranks, and a
Sod tube on 3.
"""

import json
import os
import textwrap

import numpy as np
import pytest
from mpirun import launcher, needs_mpiexec, run, stdout

pytestmark = needs_mpiexec

# runs a scene for some steps, distributed when there are several ranks, and writes the
# gathered fields (in global-id order), the totals and the error norms
RUN = textwrap.dedent("""
    import json, sys
    import numpy as np
    from spheral import parallel
    from spheral.controller import conserved_totals
    from spheral.scenes import load

    out, scene, steps, opts = sys.argv[1], sys.argv[2], int(sys.argv[3]), json.loads(sys.argv[4])
    p = load(scene, **opts).build()
    if parallel.size > 1:
        assert parallel.distribute(p.db) is not None
    integ = p.integrator
    for k, v in json.loads(sys.argv[5]).items():      # integrator settings
        setattr(integ, k, v)
    taken = 0
    while integ.current_time < p.goal_time * (1 - 1e-12) and taken != steps:
        integ.step(p.goal_time)
        taken += 1
    totals = conserved_totals(p.db)
    owned = parallel.comm.allgather(p.db.n_internal) if parallel.size > 1 else [p.db.n_internal]
    with parallel.gathered(p.db):
        fields = {nl.name + ":" + k: np.array(getattr(nl, k).values)
                  for nl in p.db.node_lists
                  for k in ("position", "velocity", "mass_density", "specific_thermal_energy",
                            "H")}
        ids = {nl.name: np.array(nl.global_ids) for nl in p.db.node_lists}
        errors = {k: v["L1"] for k, v in p.errors(p.db, integ.current_time).items()}
    if parallel.rank == 0:
        np.savez(out + ".npz", **fields)
        json.dump({"cycle": integ.current_cycle, "time": integ.current_time,
                   "mass": totals["mass"], "energy": totals["total_energy"],
                   "momentum": list(map(float, totals["momentum"])), "errors": errors,
                   "owned": owned, "ids": {k: v.tolist() == list(range(v.size))
                                           for k, v in ids.items()},
                   "redistributions": integ.stats["redistributions"],
                   "evaluations": integ.stats["derivative_evaluations"]},
                  open(out + ".json", "w"))
""")

CASES = {
    "sod": ("sod", -1, {"n": 100}),
    "noh-2d": ("noh", 40, {"geometry": "cylindrical", "n": 20}),
    "sedov-3d": ("sedov", 30, {"geometry": "spherical", "n": 8}),
    # BackwardEuler's Newton-Krylov solve over the unknowns of both ranks
    "conduction": ("conduction", -1, {"n": 100}),
}


def _run(tmp_path, case, ranks, settings=None):
    scene, steps, opts = CASES[case]
    out = tmp_path / f"{case}-{ranks or 1}"
    stdout(launcher(ranks), ranks is None, RUN,
           [out, scene, steps, json.dumps(opts), json.dumps(settings or {})])
    with open(str(out) + ".json") as f:
        return np.load(str(out) + ".npz"), json.load(f)


@pytest.mark.parametrize("case,ranks", [("sod", 2), ("noh-2d", 2), ("sedov-3d", 2),
                                        ("conduction", 2), ("sod", 3)])
def test_distributed_run_gives_the_serial_result(tmp_path, case, ranks):
    serial, s_info = _run(tmp_path, case, None)
    dist, d_info = _run(tmp_path, case, ranks)
    assert d_info["cycle"] == s_info["cycle"] and d_info["time"] == s_info["time"]
    # the same work: the same steps, and for BackwardEuler the serial solve's iterations
    # (its preconditioner couples the ranks' nodes)
    assert d_info["evaluations"] == s_info["evaluations"]
    # every rank owned some of the nodes, each node once, in the serial order when gathered
    assert len(d_info["owned"]) == ranks and min(d_info["owned"]) > 0
    assert sum(d_info["owned"]) == sum(s_info["owned"])
    assert all(d_info["ids"].values())
    for k in serial.files:
        a, b = serial[k], dist[k]
        assert a.shape == b.shape, k
        assert np.abs(a - b).sum() <= 1e-10 * np.abs(a).sum(), k
    for k in ("mass", "energy"):
        assert d_info[k] == pytest.approx(s_info[k], rel=1e-12, abs=0.0), k
    assert np.allclose(d_info["momentum"], s_info["momentum"], rtol=1e-12, atol=1e-14)
    for k, v in s_info["errors"].items():
        assert d_info["errors"][k] == pytest.approx(v, rel=1e-8), k


def test_redistribution_as_the_nodes_move_keeps_the_serial_result(tmp_path):
    """The Noh quarter disc falls in on itself; dividing it again every 5 cycles moves
    CheapSynchronousRK2's midpoint derivatives with the nodes (a fresh predictor would
    change the result), so the run still gives the serial fields."""
    serial, _ = _run(tmp_path, "noh-2d", None)
    dist, info = _run(tmp_path, "noh-2d", 2, {"redistribute_every": 5})
    assert info["redistributions"] == 7                   # cycles 5, 10, ..., 35
    for k in serial.files:
        assert np.abs(serial[k] - dist[k]).sum() <= 1e-10 * np.abs(serial[k]).sum(), k


# a 2D lattice against a wall at y = 0 (the Morton split runs across it, between x < 1/2
# and x > 1/2, so both ranks touch the wall): linear vector and tensor fields, refreshed through
# the wall and the domain boundary; every ghost must carry the value of the point it
# stands for (its own position, or its mirror image through the wall for wall ghosts that
# another rank made and sent)
GHOSTS = textwrap.dedent("""
    import numpy as np
    import spheral as sph
    from spheral import parallel
    from spheral.boundaries import refresh_ghosts

    n = 12
    g = (np.arange(n) + 0.5) / n
    x = np.stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")], axis=1)
    nl = sph.NodeList("gas", n=x.shape[0], dim=2)
    nl.position.values[...] = x
    nl.H.values[...] = np.eye(2)[None] * n / 1.5
    db = sph.DataBase([nl])
    domain = parallel.distribute(db)
    A = np.array([[1.0, 2.0], [3.0, -1.0]])
    vec = lambda y: y @ A.T + np.array([0.25, -0.5])
    ten = lambda y: np.einsum("ka,kb->kab", vec(y), y)
    nl.velocity.values[...] = vec(nl.position.values)
    T = sph.Field("T", nl, (2, 2))
    T.values[...] = ten(nl.position.values)
    wall = sph.ReflectingBoundary((0.0, 0.0), (0.0, 1.0))
    refresh_ghosts(db, [wall, domain])
    refresh_ghosts(db, [wall, domain], [nl.velocity, T])
    R = np.diag([1.0, -1.0])
    ok = bad = remote_mirrors = 0
    xg = nl.position.all_values[nl.n_internal:]
    vg = nl.velocity.all_values[nl.n_internal:]
    Tg = T.all_values[nl.n_internal:]
    mirror = xg[:, 1] < 0.0
    y = np.where(mirror[:, None], xg @ R, xg)
    want_v = np.where(mirror[:, None], vec(y) @ R, vec(y))
    want_T = np.where(mirror[:, None, None], np.einsum("ab,kbc,cd->kad", R, ten(y), R), ten(y))
    recv = domain.ghost_nodes(nl) - nl.n_internal
    remote_mirrors = int(mirror[recv].sum())
    err = max(np.abs(vg - want_v).max(initial=0.0), np.abs(Tg - want_T).max(initial=0.0))
    lines = parallel.comm.gather(f"RESULT {parallel.rank} {recv.size} {remote_mirrors} "
                                 f"{float(err)!r}", root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_ghost_exchange_carries_vectors_and_tensors_through_a_wall_on_another_rank():
    lines = [ln.split() for ln in stdout(launcher(2), False, GHOSTS).splitlines()
             if ln.startswith("RESULT")]
    assert sorted(int(r[1]) for r in lines) == [0, 1]
    for _, rank, received, mirrors, err in lines:
        assert int(received) > 0, rank
        assert float(err) < 1e-13, rank
    # the wall ghosts a rank made were sent to the other where they are in reach
    assert sum(int(r[3]) for r in lines) > 0


# nodes moved after a first split are divided again as they lie: every id once
REDISTRIBUTE = textwrap.dedent("""
    import numpy as np
    import spheral as sph
    from spheral import parallel

    rng = np.random.default_rng(4)
    N = 300
    a = sph.NodeList("a", n=N, dim=3)
    b = sph.NodeList("b", n=N // 3, dim=3)
    for k, nl in enumerate((a, b)):
        nl.position.values[...] = np.random.default_rng(k).random((nl.n_internal, 3))
        nl.mass.values[...] = np.arange(nl.n_internal) + 1000.0 * k
    db = sph.DataBase([a, b])
    parallel.distribute(db)
    first = [nl.n_internal for nl in db.node_lists]
    for nl in db.node_lists:
        nl.position.values[...] = 1.0 - nl.position.values      # every node moves
    parallel.distribute(db)
    for nl in db.node_lists:
        ids = np.concatenate(parallel.comm.allgather(np.array(nl.global_ids)))
        mass = np.concatenate(parallel.comm.allgather(np.array(nl.mass.values)))
        once = bool(np.array_equal(np.sort(ids), np.arange(ids.size)))
        kept = bool(np.array_equal(mass[np.argsort(ids)] % 1000.0, np.arange(ids.size)))
        lines = parallel.comm.gather(f"RESULT {parallel.rank} {nl.name} {nl.n_internal} "
                                     f"{ids.size} {once} {kept}", root=0)
        if parallel.rank == 0:
            print("\\n".join(lines), flush=True)
""")


def test_redistribution_keeps_every_node_exactly_once():
    lines = [ln.split()[1:] for ln in stdout(launcher(2), False, REDISTRIBUTE).splitlines()
             if ln.startswith("RESULT")]
    assert len(lines) == 4
    for rank, name, owned, total, once, kept in lines:
        assert once == "True" and kept == "True", (rank, name)
        assert int(owned) > 0
    for name, total in (("a", 300), ("b", 100)):
        assert sum(int(r[2]) for r in lines if r[1] == name) == total


def _summary(out):
    with open(out / "summary.json") as f:
        return json.load(f)


def _cli(cmd, *args):
    script = ("import sys; from spheral.cli import main; "
              "raise SystemExit(main(sys.argv[1:]))")
    return stdout(cmd, not cmd, script, args)


def test_cli_run_restart_and_summary_on_two_ranks(tmp_path):
    """``mpiexec -n 2 spheral run sod`` divides the tube, says so in summary.json, writes a
    restart file per rank, and ``spheral restart`` of one of them ends where the
    uninterrupted serial run ends."""
    serial, two, again = tmp_path / "serial", tmp_path / "two", tmp_path / "again"
    _cli([], "run", "sod", "--set", "n=50", "--out", serial, "--no-plot", "--no-progress")
    _cli(launcher(2), "run", "sod", "--set", "n=50", "--out", two, "--no-plot",
         "--no-progress", "--restart-every", "20", "--snapshot-every", "10",
         "--redistribute-every", "7")
    files = sorted(p.name for p in (two / "restart").iterdir())
    assert "sod_cycle000020_rank0000.h5" in files and "sod_cycle000020_rank0001.h5" in files
    s = _summary(two)
    assert s["ranks"] == 2 and sum(s["nodes_per_rank"]) == s["n_nodes"] == 56
    assert s["counters"]["redistributions"] == 5                # cycles 7, 14, ..., 35
    assert min(s["nodes_per_rank"]) > 0
    # the snapshots' series shows both ranks' parts, each read from its rank's file
    from spheral.io.xdmf import read_series

    series = read_series(two / "snapshots" / "sod.xdmf")
    assert len(series) >= 3
    for snap, _, cycle, lists in series:
        assert [item[0] for item in lists] == ["gas (rank 0)", "gas (rank 1)"]
        assert sum(item[1] for item in lists) == 56
        assert snap.endswith(f"sod_cycle{cycle:06d}_rank0000.h5")
        assert lists[1][4].endswith(f"sod_cycle{cycle:06d}_rank0001.h5")
        assert all(os.path.exists(p) for p in (snap, lists[1][4]))
    _cli(launcher(2), "restart", two / "restart" / "sod_cycle000020.h5", "--out", again,
         "--no-plot", "--no-progress")
    a, b = _summary(serial), _summary(again)
    assert b["status"] == "ok" and b["cycle"] == a["cycle"]
    for k, v in a["errors"].items():
        assert b["errors"][k]["L1"] == pytest.approx(v["L1"], rel=1e-8), k
    assert b["conservation"]["mass"]["final"] == pytest.approx(
        a["conservation"]["mass"]["final"], rel=1e-12)


# a try that fails on rank 1 alone: a planted DomainError in the domain check that follows
# its third update, or (INSIDE) in its third State.update itself, before the compatible
# energy's ghost exchange that rank 0 then waits in
FAILED_TRY = textwrap.dedent("""
    import sys
    from spheral import parallel
    from spheral.errors import DomainError
    from spheral.boundaries import distributed
    from spheral.integrators.base import Integrator
    from spheral.scenes import load
    from spheral.state import State

    inside = sys.argv[1] == "inside"
    distributed.FAILURE_WAIT_SECONDS = 3.0
    calls = [0]

    def planted(real):
        def fn(self, *args, **kwargs):
            calls[0] += 1
            if parallel.rank == 1 and calls[0] == 3:
                raise DomainError("planted on rank 1")
            return real(self, *args, **kwargs)
        return fn

    if inside:
        State.update = planted(State.update)
    else:
        Integrator._check_domain = planted(Integrator._check_domain)
    p = load("sod", n=50).build()
    parallel.distribute(p.db)
    for _ in range(5):
        p.integrator.step(p.goal_time)
    s = p.integrator.stats
    lines = parallel.comm.gather(f"RESULT {s['rejected_steps']} {p.integrator.current_cycle} "
                                 f"{p.integrator.current_time!r}", root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_a_try_failed_on_one_rank_is_retried_on_every_rank():
    lines = [ln for ln in stdout(launcher(2), False, FAILED_TRY, ["after"], timeout=120)
             .splitlines() if ln.startswith("RESULT")]
    assert len(lines) == 2 and lines[0] == lines[1]
    _, rejected, cycle, _ = lines[0].split()
    assert rejected == "1" and cycle == "5"


def test_a_failure_the_other_ranks_cannot_hear_of_ends_the_job_with_its_error():
    with pytest.raises(AssertionError, match="planted on rank 1.*ending the MPI job"):
        stdout(launcher(2), False, FAILED_TRY, ["inside"], timeout=120)


# a Noh run (divided by uneven weights under MPI) writes a restart at cycle 10; a new run
# restores it (each rank's file holds other nodes than the set-up's division by node count
# gives it) and goes on to cycle 30, divided again every 4 cycles; or continues from the
# files gathered into one serial file, or from a serial run's file scattered to 2 ranks
RESTART = textwrap.dedent("""
    import sys
    import numpy as np
    from spheral import Controller, parallel
    from spheral.scenes import load

    out, part = sys.argv[1], sys.argv[2]
    p = load("noh", geometry="cylindrical", n=20).build()
    if parallel.size > 1:
        parallel.distribute(p.db)
    if part == "first":
        if parallel.size > 1:
            n = int(parallel.allreduce_sum(p.db.node_lists[0].n_internal))
            parallel.distribute(p.db, weights={"gas": 1.0 + 3.0 * (np.arange(n) < n // 2)})
        ctrl = Controller(p.integrator, restart_base=out + f"/ranks{parallel.size}",
                          progress=False, print_stats=False)
        ctrl.advance(p.goal_time, max_steps=10)
        ctrl.write_restart()
        sys.exit(0)
    # the continuation of the first run's own files is divided again every 4 cycles; the
    # scattered files' continuation keeps the division it restores
    if part == "second":
        p.integrator.redistribute_every = 4
    restore = {"serial": None, "second": out + "/ranks2_cycle000010.h5"}.get(
        part, out + "/" + part + ".h5")
    ctrl = Controller(p.integrator, progress=False, print_stats=False, restore=restore)
    ctrl.advance(p.goal_time, max_steps=30 if part == "serial" else 20)
    with parallel.gathered(p.db):
        nl = p.db.node_lists[0]
        fields = {k: np.array(getattr(nl, k).values) for k in ("position", "velocity",
                  "mass_density", "specific_thermal_energy", "H")}
    if parallel.rank == 0:
        np.savez(out + "/" + part + ".npz", cycle=p.integrator.current_cycle,
                 time=p.integrator.current_time, **fields)
""")


def _same_as_serial(tmp_path, parts):
    a = np.load(tmp_path / "serial.npz")
    for part in parts:
        b = np.load(tmp_path / f"{part}.npz")
        assert int(a["cycle"]) == int(b["cycle"]) == 30, part
        assert float(b["time"]) == float(a["time"]), part
        for k in ("position", "velocity", "mass_density", "specific_thermal_energy", "H"):
            assert np.abs(a[k] - b[k]).sum() <= 1e-10 * np.abs(a[k]).sum(), (part, k)


def test_restart_gives_each_rank_the_nodes_of_its_file_whatever_the_division(tmp_path):
    stdout(launcher(None), True, RESTART, [tmp_path, "serial"])
    stdout(launcher(2), False, RESTART, [tmp_path, "first"])
    stdout(launcher(2), False, RESTART, [tmp_path, "second"])
    _same_as_serial(tmp_path, ["second"])


def test_a_restart_gathered_from_two_ranks_or_scattered_to_them_continues_the_run(tmp_path):
    from spheral.io import gather_restart, scatter_restart

    stdout(launcher(None), True, RESTART, [tmp_path, "serial"])
    stdout(launcher(2), False, RESTART, [tmp_path, "first"])
    stdout(launcher(None), True, RESTART, [tmp_path, "first"])
    gather_restart(tmp_path / "ranks2_cycle000010.h5", out=tmp_path / "gathered.h5")
    scatter_restart(tmp_path / "ranks1_cycle000010.h5", 2, out=tmp_path / "scattered.h5")
    stdout(launcher(None), True, RESTART, [tmp_path, "gathered"])
    stdout(launcher(2), False, RESTART, [tmp_path, "scattered"])
    _same_as_serial(tmp_path, ["gathered", "scattered"])


def test_redivide_moves_a_two_rank_runs_restart_to_one_and_to_three_ranks(tmp_path):
    """``spheral redivide`` gathers the per-rank files into one serial file, or divides them
    between 3 ranks; ``spheral restart`` of either ends where the uninterrupted serial run
    ends."""
    serial, two = tmp_path / "serial", tmp_path / "two"
    _cli([], "run", "sod", "--set", "n=50", "--out", serial, "--no-plot", "--no-progress")
    _cli(launcher(2), "run", "sod", "--set", "n=50", "--out", two, "--no-plot",
         "--no-progress", "--restart-every", "20")
    logical = two / "restart" / "sod_cycle000020.h5"
    # the set divided between 3 ranks (gathered, then divided), into a new directory
    three = tmp_path / "three" / "restart" / "sod_cycle000020.h5"
    said = _cli([], "redivide", logical, "--ranks", "3", "--out", three)
    assert "mpiexec -n 3 spheral restart" in said
    assert sorted(p.name for p in three.parent.iterdir()) == [
        f"sod_cycle000020_rank000{r}.h5" for r in range(3)]
    one = _cli([], "redivide", logical, "--ranks", "1")
    assert f"spheral restart {logical}" in one and logical.exists()
    _cli([], "restart", logical, "--out", tmp_path / "again1", "--no-plot", "--no-progress")
    _cli(launcher(3), "restart", three, "--out", tmp_path / "again3", "--no-plot",
         "--no-progress")
    a = _summary(serial)
    for again in ("again1", "again3"):
        b = _summary(tmp_path / again)
        assert b["status"] == "ok" and b["cycle"] == a["cycle"], again
        for k, v in a["errors"].items():
            assert b["errors"][k]["L1"] == pytest.approx(v["L1"], rel=1e-8), (again, k)


def test_overwrite_of_an_earlier_run_on_two_ranks(tmp_path):
    """The ranks do not race to remove the earlier run's files (rank 0 does)."""
    out = tmp_path / "run"
    for extra in ((), ("--overwrite",), ("--overwrite",)):
        _cli(launcher(2), "run", "sod", "--set", "n=50", "--out", out, "--no-plot",
             "--no-progress", "--restart-every", "10", *extra)
    assert _summary(out)["status"] == "ok"


# rank 1 fails alone before the problem is divided while rank 0 waits in an exchange
LONE_FAILURE = textwrap.dedent("""
    import sys
    from spheral import cli, parallel
    from spheral.boundaries import distributed

    distributed.FAILURE_WAIT_SECONDS = 3.0

    def dispatch(argv):
        if parallel.rank == 1:
            raise RuntimeError("planted on rank 1")
        parallel.comm.barrier()

    cli._dispatch = dispatch
    sys.exit(cli.main(["run", "sod"]))
""")


def test_a_command_that_fails_on_one_rank_ends_the_job_instead_of_hanging():
    out = run(launcher(2), False, LONE_FAILURE, timeout=120)
    assert out.returncode != 0
    assert "planted on rank 1" in out.stderr and "ending the MPI job" in out.stderr


# a package that does not declare its work local (here SPH with the flag taken away) is
# refused on a divided problem, by name, before the first step runs
NOT_LOCAL = textwrap.dedent("""
    import spheral as sph
    from spheral import parallel
    from spheral.physics.hydro import SPH
    from spheral.scenes import load

    SPH.local_physics = False
    p = load("sod", n=50).build()
    parallel.distribute(p.db)
    try:
        p.integrator.step(p.goal_time)
        result = "stepped"
    except sph.StepFailedError as exc:
        result = "refused" if "local_physics" in str(exc) and "'SPH'" in str(exc) else str(exc)
    lines = parallel.comm.gather(f"RESULT {result} {p.integrator.current_cycle}", root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_a_package_that_may_read_every_node_is_refused_on_a_divided_problem():
    lines = [ln for ln in stdout(launcher(2), False, NOT_LOCAL).splitlines()
             if ln.startswith("RESULT")]
    assert lines == ["RESULT refused 0", "RESULT refused 0"]


# rank 1's viscosity votes a dt below dt_min (a local blow-up) from the third vote on,
# in `spheral run`; or rank 0's plot fails (a full disk): every rank fails alike, and the
# summary says why, instead of ranks waiting for each other or pairing mismatched
# collectives
LOCAL_FAILURE = textwrap.dedent("""
    import sys
    from spheral import parallel
    from spheral.boundaries import distributed
    from spheral.cli import main
    from spheral.physics.hydro import SPH
    from spheral.physics.viscosity import MonaghanGingoldViscosity as Q
    import spheral.io.snapshot
    import spheral.plotting

    distributed.FAILURE_WAIT_SECONDS = 3.0

    calls, real = [0], Q.dt

    def dt(self, *args, **kwargs):
        calls[0] += 1
        vote = real(self, *args, **kwargs)
        return (1e-30, "planted blow-up") if parallel.rank == 1 and calls[0] >= 3 else vote

    def full_disk(*args, **kwargs):
        raise OSError("disk full (planted)")

    real_snapshot, real_evaluate = spheral.io.snapshot.write_snapshot, SPH.evaluate_derivatives

    def snapshot(*args, **kwargs):
        if parallel.rank == 1:
            raise OSError("disk full (planted)")
        return real_snapshot(*args, **kwargs)

    def evaluate(self, *args, **kwargs):
        calls[0] += 1
        if parallel.rank == 1 and calls[0] == 5:
            raise ValueError("planted in evaluate_derivatives")
        return real_evaluate(self, *args, **kwargs)

    what, flags = sys.argv[1], []
    if what == "dt":
        Q.dt = dt
    elif what == "plot":
        spheral.plotting.plot_profiles = full_disk
    elif what == "snapshot":
        spheral.io.snapshot.write_snapshot = snapshot
        flags = ["--snapshot-every", "5"]
    else:
        SPH.evaluate_derivatives = evaluate
    raise SystemExit(main(["run", "sod", "--set", "n=50", "--out", sys.argv[2],
                           "--no-progress", *flags]))
""")


@pytest.mark.parametrize("what,said", [("dt", "planted blow-up"),
                                       ("plot", "disk full (planted)"),
                                       ("snapshot", "disk full (planted)")])
def test_a_failure_on_one_rank_fails_the_run_on_every_rank(tmp_path, what, said):
    out = run(launcher(2), False, LOCAL_FAILURE, [what, tmp_path], timeout=120)
    assert out.returncode != 0 and said in out.stderr
    s = _summary(tmp_path)
    assert s["status"] == "failed" and said in s["error"]


def test_a_failure_no_other_rank_can_learn_of_ends_the_job_with_its_error(tmp_path):
    """An exception in one rank's derivatives leaves the others in the ghost exchange that
    follows: the failing rank ends the job, saying why, instead of all waiting for ever."""
    out = run(launcher(2), False, LOCAL_FAILURE, ["derivatives", tmp_path], timeout=120)
    assert out.returncode != 0
    assert "planted in evaluate_derivatives" in out.stderr
    assert "ending the MPI job" in out.stderr


# a piston (node indices of the set-up) and mixed failures in one update (a value out of
# range on rank 0, another error on rank 1): refused by name / failed on every rank alike
REFUSED = textwrap.dedent("""
    import sys
    import numpy as np
    import spheral as sph
    from spheral import parallel
    from spheral.errors import DomainError
    from spheral.integrators.base import Integrator
    from spheral.scenes import load

    p = load("sod", n=50).build()
    if sys.argv[1] == "piston":
        nl = p.db.node_lists[0]
        left = np.argsort(nl.position.values[:, 0])[:3]
        p.integrator.packages[0].append_boundary(sph.ConstantVelocityBoundary(nl, left))
    else:
        real, calls = Integrator._check_domain, [0]

        def check(self, state):
            calls[0] += 1
            if calls[0] == 2:
                raise (DomainError("planted on rank 0") if parallel.rank == 0
                       else ValueError("planted on rank 1"))
            return real(self, state)

        Integrator._check_domain = check
    parallel.distribute(p.db)
    try:
        p.integrator.step(p.goal_time)
        p.integrator.step(p.goal_time)
        result = "stepped"
    except sph.StepFailedError as exc:
        result = type(exc.__cause__).__name__ + ": " + str(exc.__cause__)
    lines = parallel.comm.gather(f"RESULT {parallel.rank} {result}", root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_a_boundary_that_keeps_node_indices_is_refused_on_a_divided_problem():
    lines = [ln for ln in stdout(launcher(2), False, REFUSED, ["piston"]).splitlines()
             if ln.startswith("RESULT")]
    assert len(lines) == 2
    assert all("ConstantVelocityBoundary does not allow" in ln for ln in lines)


def test_failures_of_different_kinds_in_one_update_fail_the_step_on_every_rank():
    lines = [ln for ln in stdout(launcher(2), False, REFUSED, ["mixed"]).splitlines()
             if ln.startswith("RESULT")]
    assert len(lines) == 2
    assert lines[0].startswith("RESULT 0 PhysicsError: the update failed on MPI rank 1")
    assert lines[1] == "RESULT 1 ValueError: planted on rank 1"


# two fluid node lists of different resolution side by side in a box of four walls: pairs
# between the lists and with the walls' ghosts (ghosts of ghosts at the corners) cross the
# ranks, and the compatible energy's split of each such pair must be the whole problem's
TWO_LISTS = textwrap.dedent("""
    import sys
    import numpy as np
    import spheral as sph
    from spheral import parallel
    from spheral.controller import conserved_totals
    from spheral.eos import GammaLawGas
    from spheral.physics.hydro import SPH
    from spheral.scenes._hydro_common import make_integrator, make_kernel, reflecting, start_up

    kernel = make_kernel("CubicSpline", 2)
    rng = np.random.default_rng(1)
    lists = []
    for name, (lo, hi), nx, rho0, P0 in (("a", (0.0, 0.5), 10, 1.0, 1.0),
                                         ("b", (0.5, 1.0), 6, 0.25, 0.1)):
        dx = (hi - lo) / nx
        g = np.meshgrid(lo + (np.arange(nx) + 0.5) * dx,
                        (np.arange(int(round(1.0 / dx))) + 0.5) * dx, indexing="ij")
        x = np.stack([a.ravel() for a in g], axis=1)
        x += 0.05 * dx * (rng.random(x.shape) - 0.5)
        nl = sph.FluidNodeList(name, n=x.shape[0], dim=2, eos=GammaLawGas(1.4),
                               n_per_h=1.51, kernel_extent=kernel.kernel_extent)
        nl.position.values[...] = x
        nl.mass.values[...] = rho0 * dx ** 2
        nl.mass_density.values[...] = rho0
        nl.specific_thermal_energy.values[...] = P0 / (0.4 * rho0)
        nl.velocity.values[...] = 0.1 * (rng.random(x.shape) - 0.5)
        nl.H.values[...] = np.eye(2)[None] / (1.51 * dx)
        lists.append(nl)
    db = sph.DataBase(lists)
    hydro = SPH(db, kernel, cfl=0.3)
    walls = [reflecting((0.0, 0.0), (1.0, 0.0)), reflecting((1.0, 0.0), (-1.0, 0.0)),
             reflecting((0.0, 0.0), (0.0, 1.0)), reflecting((0.0, 1.0), (0.0, -1.0))]
    walls = walls if sys.argv[2] == "box" else walls[2:]
    for w in walls:
        hydro.append_boundary(w)
    start_up(db, hydro, walls)
    integ = make_integrator("CheapSynchronousRK2", db, [hydro], dt_min=1e-10, dt_max=0.01)
    if parallel.size > 1:
        parallel.distribute(db)
    for _ in range(15):
        integ.step(1.0)
    energy = conserved_totals(db)["total_energy"]
    with parallel.gathered(db):
        out = {nl.name + ":" + k: np.array(getattr(nl, k).values) for nl in db.node_lists
               for k in ("position", "velocity", "mass_density", "specific_thermal_energy")}
    if parallel.rank == 0:
        np.savez(sys.argv[1], energy=energy, **out)
""")


@pytest.mark.parametrize("walls,ranks", [("box", 2), ("box", 3), ("y", 2)])
def test_two_node_lists_in_a_walled_box_give_the_serial_result(tmp_path, walls, ranks):
    """Also with walls across the division only (y = 0 and 1), where each rank's band of
    wall ghosts must be the whole problem's."""
    stdout(launcher(None), True, TWO_LISTS, [tmp_path / "serial.npz", walls])
    stdout(launcher(ranks), False, TWO_LISTS, [tmp_path / "divided.npz", walls])
    a, b = np.load(tmp_path / "serial.npz"), np.load(tmp_path / "divided.npz")
    assert float(b["energy"]) == pytest.approx(float(a["energy"]), rel=1e-12, abs=0.0)
    for k in a.files:
        assert np.abs(a[k] - b[k]).sum() <= 1e-10 * np.abs(a[k]).sum(), k


# distribute() between two steps by uneven weights, on 3 ranks: CheapSynchronousRK2's
# stored derivatives belong to the old division, so every rank evaluates afresh (a rank
# whose node count happened to stay the same used to recall, and the others waited)
BETWEEN_STEPS = textwrap.dedent("""
    import numpy as np
    from spheral import parallel
    from spheral.scenes import load

    p = load("noh", geometry="cylindrical", n=12).build()
    parallel.distribute(p.db)
    for _ in range(3):
        p.integrator.step(p.goal_time)
    n = int(parallel.allreduce_sum(p.db.n_internal))
    w = np.ones(n)
    w[: n // 6] = 2.0
    w[n // 6: n // 3] = 0.0
    parallel.distribute(p.db, weights={"gas": w})
    evaluations = p.integrator.stats["derivative_evaluations"]
    p.integrator.step(p.goal_time)
    fresh = p.integrator.stats["derivative_evaluations"] - evaluations
    lines = parallel.comm.gather(f"RESULT {p.integrator.current_cycle} {fresh}", root=0)
    if parallel.rank == 0:
        print("\\n".join(lines), flush=True)
""")


def test_a_division_between_steps_makes_every_rank_evaluate_afresh():
    lines = [ln for ln in stdout(launcher(3), False, BETWEEN_STEPS, timeout=120).splitlines()
             if ln.startswith("RESULT")]
    assert lines == ["RESULT 4 2"] * 3
