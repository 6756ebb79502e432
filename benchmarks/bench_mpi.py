"""Domain decomposition: 1 against 2 MPI ranks, one thread each, in one run.

    python benchmarks/bench_mpi.py [--steps 10] [--cases noh2d,sedov3d] [--ranks 2]

For each case the scene is built, divided with :func:`spheral.parallel.distribute` (more
than one rank), stepped twice to warm up, then ``--steps`` steps are timed between
barriers (the slowest rank's time). Printed: seconds per step on 1 and on K ranks, the
speed-up and the parallel efficiency (speed-up / K), the same cores as K threads of one
rank instead (the other split of the machine), and each rank's owned nodes, halo
(the ghosts the DistributedBoundary receives) and the rows it sends: the figures a
weak-scaling estimate needs. ``SPHERAL_NUM_THREADS=1`` in every rank, so that ranks times
threads never exceed the cores.

Cases (about 3e4 and 1e5 nodes):

* ``noh2d``: ``noh --set geometry=cylindrical --set n=200`` (31,416 nodes);
* ``sedov3d``: ``sedov --set geometry=spherical --set n=58`` (102,000 nodes);
* ``conduction2d`` (not in the default set): ``conduction --set dim=2 --set n=100``
  (10,000 nodes, BackwardEuler).
"""

import argparse
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MPIEXEC = Path(sys.executable).parent / "mpiexec"

CASES = {
    "noh2d": ("noh", {"geometry": "cylindrical", "n": 200}),
    "sedov3d": ("sedov", {"geometry": "spherical", "n": 58}),
    # BackwardEuler's Newton-Krylov solve over the ranks' unknowns (the whole problem's
    # preconditioner, factored on every rank)
    "conduction2d": ("conduction", {"dim": 2, "n": 100}),
    "tiny": ("noh", {"geometry": "cylindrical", "n": 12}),   # the test suite's check
}

INNER = textwrap.dedent("""
    import json, sys, time
    from spheral import parallel
    from spheral.scenes import load

    scene, opts, steps = sys.argv[1], json.loads(sys.argv[2]), int(sys.argv[3])
    p = load(scene, **opts).build()
    domain = parallel.distribute(p.db) if parallel.size > 1 else None
    integ = p.integrator
    for _ in range(2):
        integ.step(p.goal_time)
    parallel.barrier()
    t0 = time.perf_counter()
    for _ in range(steps):
        integ.step(p.goal_time)
    parallel.barrier()
    wall = parallel.allreduce_max(time.perf_counter() - t0)
    nl = p.db.node_lists[0]
    mine = {"owned": p.db.n_internal,
            "halo": 0 if domain is None else domain.num_ghost_nodes,
            "sent": 0 if domain is None else sum(
                int(r.size) for nl in p.db.node_lists for r in domain.send_nodes(nl).values()),
            "peers": 0 if domain is None else len(domain.send_nodes(nl))}
    ranks = parallel.comm.gather(mine, root=0) if parallel.size > 1 else [mine]
    if parallel.rank == 0:
        print("RESULT " + json.dumps({"wall_per_step": wall / steps, "ranks": ranks}),
              flush=True)
""")


def run(case, ranks, steps, threads=1):
    scene, opts = CASES[case]
    env = dict(os.environ, SPHERAL_NUM_THREADS=str(threads))
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    cmd = ([] if ranks == 1 else [str(MPIEXEC), "-n", str(ranks)]) + [
        sys.executable, "-c", INNER, scene, json.dumps(opts), str(steps)]
    if ranks == 1:
        env["SPHERAL_NO_MPI"] = "1"
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise SystemExit(f"{case} on {ranks} rank(s) failed:\n{out.stderr}")
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--cases", default="noh2d,sedov3d")
    ap.add_argument("--ranks", type=int, default=2)
    args = ap.parse_args(argv)
    if not MPIEXEC.exists():
        raise SystemExit("mpiexec not found beside this Python (pip install mpich mpi4py)")
    for case in args.cases.split(","):
        one = run(case, 1, args.steps)
        many = run(case, args.ranks, args.steps)
        threaded = run(case, 1, args.steps, threads=args.ranks)
        speedup = one["wall_per_step"] / many["wall_per_step"]
        print(f"{case}: {one['ranks'][0]['owned']} nodes, {args.steps} steps; s/step "
              f"1 rank {one['wall_per_step']:.4f}, {args.ranks} ranks "
              f"{many['wall_per_step']:.4f}; speed-up {speedup:.2f}, efficiency "
              f"{speedup / args.ranks:.0%}; 1 rank x {args.ranks} threads "
              f"{threaded['wall_per_step']:.4f} (speed-up "
              f"{one['wall_per_step'] / threaded['wall_per_step']:.2f})")
        for r, info in enumerate(many["ranks"]):
            print(f"    rank {r}: owns {info['owned']}, halo {info['halo']} ghosts "
                  f"({info['halo'] / max(info['owned'], 1):.1%}), sends {info['sent']} rows "
                  f"to {info['peers']} peer(s)")


if __name__ == "__main__":
    main()
