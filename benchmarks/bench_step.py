"""The cost of a step around the kernels: Python calls, time per step, a whole run, memory.

Run::

    python benchmarks/bench_step.py [--quick] [--record FILE]

Figures, each printed beside those recorded for commit 45867f0 in
``benchmarks/results/step_45867f0.json`` (the tree before the compiled step) and their ratio:

* ``noh1d calls/step``: function calls per step of the README's planar Noh (100 nodes,
  CheapSynchronousRK2), counted by cProfile over 100 steps after 10 warm-up steps, C
  builtins included (``pstats.Stats.total_calls``);
* ``noh1d us/step``: microseconds per step of the same run without the profiler, best of
  3 runs of 200 steps;
* ``noh1d us/step, batch``: the same steps, from the quickest batch of 25 of 5 runs, which
  the machine's intermittent load moves less (not recorded for 45867f0: compare it with
  ``--baseline``);
* ``sod run s`` and ``sod L1 rho``: the built-in ``sod`` scene (450 nodes) with the
  defaults it had on 45867f0 (kernel WendlandC4, cfl 0.25), from build to goal time, best
  of 3, and its density error, which must not change;
* ``3d 1e5 peak MiB``: the peak resident memory of a process that builds a 3D octant of
  about 1e5 nodes (the Noh scene at n = 58) and takes 2 steps (skipped with ``--quick``).

The share of a step outside the neighbour search and the pair passes at 1e5 nodes is
``benchmarks/bench_sph.py --sizes 1e5 --h-update ideal``'s last column; its figures for
45867f0 are in the same results file under ``outside_fraction``.

``--record FILE`` writes this run's figures as JSON (how the 45867f0 file was made, with
this script run against a build of that commit). These machines are shared and their speed
drifts: ``--baseline DIR`` (a checkout of another commit with its kernels built in place,
e.g. ``git worktree add /tmp/base 45867f0 && cd /tmp/base && python setup.py build_ext
--inplace``) measures that build in the same run instead, baseline and current in turn,
twice each, and compares the best of each.
"""

import argparse
import cProfile
import json
import pstats
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results" / "step_45867f0.json"


def _readme_noh():
    import spheral as sph

    kernel = sph.kernels.NBSpline(5, dim=1)
    nodes = sph.FluidNodeList("gas", n=100, dim=1, eos=sph.GammaLawGas(gamma=5 / 3, mu=1.0),
                              n_per_h=1.35, kernel_extent=kernel.kernel_extent)
    dx = 1.0 / 100
    nodes.position[:, 0] = (np.arange(100) + 0.5) * dx
    nodes.mass[:] = dx
    nodes.mass_density[:] = 1.0
    nodes.velocity[:, 0] = -1.0
    nodes.H[:] = np.eye(1) / (1.35 * dx)
    db = sph.DataBase([nodes])
    hydro = sph.SPH(db, kernel=kernel, cfl=0.5, compatible_energy=True)
    hydro.append_boundary(sph.ReflectingBoundary(point=(0.0,), normal=(1.0,)))
    integ = sph.CheapSynchronousRK2(db, [hydro], dt_min=1e-8, dt_max=0.1)
    controller = sph.Controller(integ, progress=False, print_stats=False)
    return controller, integ


def noh_calls_per_step(steps=100, warmup=10):
    controller, integ = _readme_noh()
    controller.step(warmup)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(steps):
        integ.step(10.0)
    prof.disable()
    return pstats.Stats(prof).total_calls / steps


def noh_us_per_step(steps=200, repeat=3):
    best = np.inf
    for _ in range(repeat):
        controller, integ = _readme_noh()
        controller.step(10)
        t0 = time.perf_counter()
        for _ in range(steps):
            integ.step(10.0)
        best = min(best, (time.perf_counter() - t0) / steps)
    return 1e6 * best


def noh_us_per_batch(runs=5, batches=8, steps=25):
    """Microseconds per step of the quickest batch of ``steps`` steps, over ``runs`` runs
    of ``batches`` batches (the steps ``noh_us_per_step`` times, 200 per run), in one
    process: a figure that a shared machine's intermittent load moves less than whole runs
    (which ``noh_us_per_step`` times, as recorded for 45867f0)."""
    best = np.inf
    for _ in range(runs):
        controller, integ = _readme_noh()
        controller.step(10)
        for _ in range(batches):
            t0 = time.perf_counter()
            for _ in range(steps):
                integ.step(10.0)
            best = min(best, (time.perf_counter() - t0) / steps)
    return 1e6 * best


def sod_run(repeat=3):
    from spheral import scenes
    from spheral.controller import Controller

    best, l1 = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        # the sod scene's defaults on 45867f0 (WendlandC4, Courant 0.25; today's are
        # NBSpline5 and 0.5), so that the figures compare the same run
        problem = scenes.load("sod", kernel="WendlandC4", cfl=0.25).build()
        controller = Controller(problem.integrator, progress=False, print_stats=False)
        controller.advance(problem.goal_time)
        best = min(best, time.perf_counter() - t0)
        l1 = problem.errors(problem.db, problem.goal_time)["mass density"]["L1"]
    return best, l1


_PEAK = """
import resource
from spheral import scenes
problem = scenes.load("noh", geometry="spherical", n=58).build()
problem.integrator.step(1.0)
problem.integrator.step(1.0)
print(problem.db.n_internal, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def peak_memory_3d():
    out = subprocess.run([sys.executable, "-c", _PEAK], capture_output=True, text=True,
                         check=True)
    nodes, kib = out.stdout.split()[-2:]
    return int(nodes), int(kib) / 1024.0


def figures(quick):
    now = {"noh1d calls/step": noh_calls_per_step(), "noh1d us/step": noh_us_per_step(),
           "noh1d us/step, batch": noh_us_per_batch()}
    now["sod run s"], now["sod L1 rho"] = sod_run()
    if not quick:
        nodes, mib = peak_memory_3d()
        now["3d 1e5 peak MiB"] = mib
        now["3d nodes"] = nodes          # recorded, not compared
    return now


def _figures_of(build, quick):
    """The figures of the build in directory ``build``, measured in a fresh interpreter."""
    import os

    env = dict(os.environ, PYTHONPATH=str(build))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--json"] + (["--quick"] if quick else [])
    out = subprocess.run(cmd, env=env, cwd=build, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _best(a, b):
    return {k: (min(a[k], b[k]) if k.endswith(("/step", " s", ", batch")) else a[k])
            for k in a}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip the 3D memory run")
    ap.add_argument("--record", type=Path, help="write this run's figures to FILE (JSON)")
    ap.add_argument("--baseline", type=Path, help="measure this built checkout side by side")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.json:
        print(json.dumps(figures(args.quick)))
        return 0
    if args.baseline:
        b1 = _figures_of(args.baseline, args.quick)
        n1 = figures(args.quick)
        b2 = _figures_of(args.baseline, args.quick)
        n2 = figures(args.quick)
        base, now, label = _best(b1, b2), _best(n1, n2), "baseline"
    else:
        now = figures(args.quick)
        base = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
        label = "45867f0"
    print(f"{'figure':20s} {label:>12s} {'now':>12s} {'now/' + label:>16s}")
    for k, v in now.items():
        b = base.get(k)
        if k == "3d nodes":
            continue
        ratio = f"{v / b:12.3f}" if isinstance(b, (int, float)) and b else f"{'':>12s}"
        bs = f"{b:12.6g}" if isinstance(b, (int, float)) else f"{'-':>12s}"
        print(f"{k:20s} {bs} {v:12.6g} {ratio:>16s}")
    if "outside_fraction" in base:
        print("\n45867f0, bench_sph --sizes 1e5 --h-update ideal, share of a step outside the "
              "neighbour search and pair passes:", base["outside_fraction"])
    if args.record:
        args.record.write_text(json.dumps(now, indent=1) + "\n")
        print(f"wrote {args.record}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
