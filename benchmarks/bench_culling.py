"""Ghost culling on and off, side by side: run time, ghosts, and the same results.

Run::

    python benchmarks/bench_culling.py [--geometry spherical] [--n 16] [--time 0.6]
                                       [--repeat 3]

Runs the Noh scene (its defaults: walls on the coordinate planes, CheapSynchronousRK2)
to ``--time`` with the integrator's ``cull_ghost_nodes`` off and on, alternating, and
prints for each setting the ghosts at the end, the CPU time of the run (best and worst of
``--repeat``; build excluded), the time per step, and the ratio of the best times (on /
off, below 1 when culling pays). The final states of the two settings must be identical
bit for bit; the last line says whether they are. The integrator's default is off: with
this package's neighbour search and pair passes the unpaired ghosts cost little, and
culling them costs a pass over the pairs per step (see
``spheral.integrators.Integrator``, parameter ``cull_ghost_nodes``).
"""

import argparse
import time

import numpy as np

from spheral.scenes.noh import Noh


def run(geometry, n, t, cull):
    problem = Noh(geometry=geometry, n=n, goal_time=t).build()
    integ = problem.integrator
    integ.cull_ghost_nodes = cull
    c0 = time.process_time()
    while integ.current_time < t * (1.0 - 1e-12):
        integ.step(t)
    cpu = time.process_time() - c0
    nodes = problem.db.node_lists[0]
    state = np.concatenate([nodes.position.values.ravel(), nodes.velocity.values.ravel(),
                            nodes.mass_density[:], nodes.specific_thermal_energy[:],
                            nodes.H.values.ravel()])
    return cpu, integ.current_cycle, nodes.n_ghost, state


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--geometry", default="spherical",
                    choices=("planar", "cylindrical", "spherical"))
    ap.add_argument("--n", type=int, default=16)
    ap.add_argument("--time", type=float, default=0.6)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)

    times = {False: [], True: []}
    info = {}
    for _ in range(args.repeat):
        for cull in (False, True):
            cpu, steps, ghosts, state = run(args.geometry, args.n, args.time, cull)
            times[cull].append(cpu)
            info[cull] = (steps, ghosts, state)
    print(f"Noh {args.geometry}, n = {args.n}, t = {args.time}: {info[False][0]} steps")
    for cull in (False, True):
        steps, ghosts, _ = info[cull]
        best, worst = min(times[cull]), max(times[cull])
        print(f"  culling {'on ' if cull else 'off'}  ghosts {ghosts:7d}  run {best:7.2f}-"
              f"{worst:.2f} s  {1e3 * best / steps:8.3f} ms/step")
    print(f"  on / off (best runs): {min(times[True]) / min(times[False]):.3f}")
    same = np.array_equal(info[False][2], info[True][2])
    print(f"  final states identical bit for bit: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
