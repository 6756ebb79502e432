"""The long versions of the stress suite (tests/stress): more steps and more nodes.

Run::

    python benchmarks/stress_long.py [--steps 100000]

Prints, for the periodic acoustic wave (CheapSynchronousRK2, 64 nodes, amplitude 1e-3),
the energy drift and the spacing disorder every tenth of the run; then the extreme shock
tube (density ratio 1e3, pressure ratio 1e5) at 100/200/400 nodes a side with each density
update, and the one-node Sedov blast at increasing n, with their errors.
"""

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "stress"))

import spheral as sph  # noqa: E402
from spheral import scenes  # noqa: E402
from spheral.analytic.riemann import ExactRiemann  # noqa: E402

from _problems import check_physical, total_energy, tube, walled_hydro  # noqa: E402
from test_long_runs import _disorder  # noqa: E402


def acoustic(steps):
    p = scenes.load("acoustic", n=64, integrator="CheapSynchronousRK2", goal_time=1e12,
                    amplitude=1e-3).build()
    nl = p.db.node_lists[0]
    e0, t0 = total_energy(p.db), time.perf_counter()
    ctrl = sph.Controller(p.integrator, progress=False, print_stats=False)
    print(f"acoustic wave, {steps} steps: step, t, dE/E, disorder (start {_disorder(nl):.3e}), s")
    for _ in range(10):
        ctrl.step(steps // 10)
        print(f"  {p.integrator.current_cycle:8d} {p.integrator.current_time:10.3f} "
              f"{total_energy(p.db) / e0 - 1.0:+.3e} {_disorder(nl):.3e} "
              f"{time.perf_counter() - t0:7.1f}")


def shock_tube(n, density_update):
    x = np.concatenate([(np.arange(n) + 0.5) * 0.5 / n, 0.5 + (np.arange(n) + 0.5) * 0.5 / n])
    left = x < 0.5
    nodes, kernel = tube(np.where(left, 1.0, 1e-3), np.where(left, 1.0, 1e-5), x, gamma=1.4)
    db, hydro = walled_hydro([nodes], kernel, 0.0, 1.0, cfl=0.25, compatible_energy=True,
                             density_update=density_update)
    integ = sph.integrators.SynchronousRK2(db, [hydro], dt_min=1e-10, dt_max=0.01)
    e0, t0 = total_energy(db), time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sph.SpheralWarning)
        sph.Controller(integ, progress=False, print_stats=False).advance(0.1)
    check_physical(db)
    ex = ExactRiemann(1.0, 0.0, 1.0, 1e-3, 0.0, 1e-5, 1.4, 0.5).sample(
        nodes.position.values[:, 0], 0.1)
    l1 = float(np.mean(np.abs(nodes.mass_density.values - ex["rho"])))
    print(f"  n={n:4d} {density_update:13s} steps={integ.stats['steps']:6d} "
          f"L1 rho={l1:.3e} max u={nodes.velocity.values[:, 0].max():.3f} (exact 2.859) "
          f"dE/E={total_energy(db) / e0 - 1:+.1e} {time.perf_counter() - t0:6.1f} s")


def sedov(geometry, n):
    p = scenes.load("sedov", geometry=geometry, n=n, spike_scale=0.0).build()
    t0 = time.perf_counter()
    sph.Controller(p.integrator, progress=False, print_stats=False).advance(p.goal_time)
    check_physical(p.db)
    e = p.errors(p.db, p.goal_time)["mass density"]["L1"]
    print(f"  sedov {geometry:11s} n={n:4d} L1 rho={e:.3e} {time.perf_counter() - t0:6.1f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--quick", action="store_true",
                    help="1000 acoustic steps, the smallest tube and blast only (a check that "
                         "the script runs)")
    args = ap.parse_args(argv)
    acoustic(1000 if args.quick else args.steps)
    print("shock tube rho 1, P 1 | rho 1e-3, P 1e-5 at t = 0.1:")
    for n in ((100,) if args.quick else (100, 200, 400)):
        for du in ("rigorous_sum", "sum", "integrate"):
            shock_tube(n, du)
    print("Sedov with the energy in one node:")
    blasts = ((("planar", (50,)),) if args.quick
              else (("planar", (50, 100, 200)), ("cylindrical", (30, 60))))
    for geometry, ns in blasts:
        for n in ns:
            sedov(geometry, n)


if __name__ == "__main__":
    main()
