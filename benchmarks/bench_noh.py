"""Noh implosion in 2D or 3D: post-shock density error against run time, per resolution.

Run::

    python benchmarks/bench_noh.py [--geometry spherical] [--n 12 16 24 32 48]
                                   [--time 0.6] [--tolerance 0.10] [--out FILE.json]

For each ``n`` (nodes per unit length) it runs the Noh scene with its defaults (quintic
B-spline, 1.35 nodes per h, limited Monaghan-Gingold viscosity, CheapSynchronousRK2,
compatible energy; reflecting walls on the coordinate planes, so a quarter disc or an
octant of the ball) to ``--time`` and reports:

* nodes (internal, and ghosts at the end), steps, wall time of the build (start-up
  included) and of the run, and the run's microseconds per node per step;
* the mean mass density, specific thermal energy and radial velocity over
  0.4 r_s < r < 0.8 r_s (``spheral.scenes.noh.noh_post_shock``; exact 16 or 64, 1/2, 0) and
  the density's relative error;
* the total-energy drift;
* where the shock is: the radius at which the binned mean radial velocity crosses -1/2,
  and its lead over the exact radius r_s = t/3 in initial lattice spacings.

The last line names the smallest ``n`` whose density error is within ``--tolerance``.
The test suite checks the same quantity at n = 24 (3D) and n = 40 (2D),
tests/physics/test_noh.py; the larger resolutions run here.
"""

import argparse
import json
import os
import time

import numpy as np

from spheral.scenes.noh import Noh, noh_post_shock

EXACT = {"cylindrical": 16.0, "spherical": 64.0}


def energy(nodes):
    v = nodes.velocity.values
    return float(np.sum(nodes.mass[:] * (0.5 * np.sum(v * v, axis=1)
                                          + nodes.specific_thermal_energy[:])))


def shock_radius(nodes, dx):
    """Radius where the mean radial velocity over bins of dx/2 crosses -1/2 (outermost)."""
    x = nodes.position.values
    r = np.linalg.norm(x, axis=1)
    vr = np.einsum("ka,ka->k", nodes.velocity.values, x) / r
    edges = np.arange(0.0, r.max() + dx, 0.5 * dx)
    idx = np.digitize(r, edges) - 1
    count = np.bincount(idx, minlength=edges.size)
    mean = np.bincount(idx, weights=vr, minlength=edges.size) / np.maximum(count, 1)
    mid = edges + 0.25 * dx
    slow = np.flatnonzero((count > 0) & (mean > -0.5))
    k = slow.max() if slow.size else 0
    nxt = k + 1 + np.flatnonzero(count[k + 1:] > 0)[:1]
    if not nxt.size:
        return float(mid[k])
    j = int(nxt[0])
    f = (mean[k] + 0.5) / (mean[k] - mean[j])
    return float(mid[k] + f * (mid[j] - mid[k]))


def run_one(geometry, n, t):
    t0 = time.perf_counter()
    problem = Noh(geometry=geometry, n=n, goal_time=t).build()
    t_build = time.perf_counter() - t0
    nodes = problem.db.node_lists[0]
    integ = problem.integrator
    e0 = energy(nodes)
    t0 = time.perf_counter()
    while integ.current_time < t * (1.0 - 1e-12):
        integ.step(t)
    t_run = time.perf_counter() - t0
    post = noh_post_shock(nodes, t)
    rs = shock_radius(nodes, 1.0 / n)
    steps = integ.current_cycle
    return {"n": n, "nodes": nodes.n_internal, "ghosts": nodes.n_ghost, "steps": steps,
            "build_s": t_build, "run_s": t_run,
            "us_per_node_step": 1e6 * t_run / (steps * nodes.n_internal),
            "rho": post["rho"], "rho_error": post["rho"] / EXACT[geometry] - 1.0,
            "eps": post["eps"], "vr": post["vr"], "energy_drift": energy(nodes) / e0 - 1.0,
            "shock_radius": rs, "shock_lead_dx": (rs - t / 3.0) * n}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--geometry", default="spherical", choices=sorted(EXACT))
    ap.add_argument("--n", type=int, nargs="+", default=[12, 16, 24, 32, 48])
    ap.add_argument("--time", type=float, default=0.6)
    ap.add_argument("--tolerance", type=float, default=0.10)
    ap.add_argument("--out", help="also write the rows as JSON to this file")
    args = ap.parse_args(argv)

    print(f"Noh {args.geometry}, t = {args.time}, exact post-shock density "
          f"{EXACT[args.geometry]:g}; means over 0.4-0.8 r_s")
    print(f"{'n':>4} {'nodes':>8} {'ghosts':>7} {'steps':>6} {'build s':>8} {'run s':>8} "
          f"{'us/node/step':>12} {'rho':>7} {'error':>7} {'eps':>6} {'vr':>7} "
          f"{'dE/E':>9} {'shock':>6} {'lead/dx':>7}")
    rows = []
    for n in args.n:
        row = run_one(args.geometry, n, args.time)
        rows.append(row)
        print(f"{n:4d} {row['nodes']:8d} {row['ghosts']:7d} {row['steps']:6d} "
              f"{row['build_s']:8.1f} {row['run_s']:8.1f} {row['us_per_node_step']:12.2f} "
              f"{row['rho']:7.2f} {100 * row['rho_error']:+6.1f}% {row['eps']:6.3f} "
              f"{row['vr']:+7.3f} {row['energy_drift']:9.1e} {row['shock_radius']:6.3f} "
              f"{row['shock_lead_dx']:7.2f}", flush=True)
    ok = [r["n"] for r in rows if abs(r["rho_error"]) <= args.tolerance]
    print(f"smallest n within {100 * args.tolerance:g}%: {min(ok) if ok else 'none of these'}")
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            json.dump({"geometry": args.geometry, "time": args.time, "rows": rows}, f, indent=1)
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
