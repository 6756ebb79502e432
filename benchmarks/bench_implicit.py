"""Run time against error on a stiff problem: explicit, BackwardEuler and CVODEIntegrator.

The problem is the heat equation on [0, 1] with fixed ends, discretised on ``--nodes``
interior nodes (second-order central differences, a package of its own). The explicit
stability limit is dt <= dx^2 / (2 D); the slowest mode decays over ~1 / (pi^2 D). The
reference is the exact solution of the semi-discrete system for the initial state
sin(pi x) + 0.5 sin(7 pi x): each sine is an eigenvector, with rate
(4 D / dx^2) sin^2(k pi dx / 2), so the error is the time-integration error alone.

Every method advances to ``--time`` with the package's dt vote being the explicit limit;
the implicit methods may exceed it through their dt multiplier (up to
``max_allowed_dt_multiplier``, doubling per accepted step under the default ``dt_law``),
bounded by the package's implicit vote ``--implicit-dt``; within each step CVODE controls
its own internal steps to ``rtol``, starting afresh each step (order 1, its own first
step). The table prints wall time, steps, derivative evaluations and the max error, all
from one run.

The second table runs the ``conduction`` scene (the SPH HeatConduction package, a
Gaussian pulse, ``--scene-n`` nodes) at its defaults with SynchronousRK2, BackwardEuler and
CVODEIntegrator side by side: wall time, steps, derivative evaluations, BackwardEuler's
Newton and Krylov iterations, CVODE's internal steps, the L1 error of the energy against
the spreading Gaussian, and each one's ratios to SynchronousRK2's.

Run::

    python benchmarks/bench_implicit.py [--nodes 100] [--time 0.05] [--repeat 3]
                                        [--scene-n 400]
"""

import argparse
import sys
import time

import numpy as np

import spheral as sph
from spheral.errors import IntegratorError
from spheral.integrators import BackwardEuler, CVODEIntegrator, ForwardEuler, SynchronousRK2
from spheral.state import IncrementState

D = 1.0
MODES = ((1, 1.0), (7, 0.5))


class Heat(sph.Physics):
    """dy/dt = D (y[i-1] - 2 y[i] + y[i+1]) / dx^2 with y = 0 beyond both ends."""

    def __init__(self, nl, dx, implicit_dt):
        super().__init__()
        self.nl, self.dx, self.implicit_dt = nl, dx, implicit_dt
        self.y = sph.Field("temperature", nl)
        self.dy = sph.Field("delta temperature", nl)
        self.key, self.dkey = "temperature|" + nl.name, "delta temperature|" + nl.name

    def label(self):
        return "Heat"

    def register_state(self, db, state):
        state.enroll(self.y, IncrementState())

    def register_derivatives(self, db, derivs):
        derivs.enroll(self.dy)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        y = state[self.key].values
        out = derivs[self.dkey].values
        out[:] = -2.0 * y
        out[1:] += y[:-1]
        out[:-1] += y[1:]
        out *= D / (self.dx * self.dx)

    def dt(self, db, state, derivs, t):
        return 0.5 * self.dx * self.dx / D, "explicit diffusion limit dx^2 / (2 D)"

    def dt_implicit(self, db, state, derivs, t):
        return self.implicit_dt, "implicit accuracy vote"


def exact(x, dx, t):
    out = np.zeros_like(x)
    for k, a in MODES:
        rate = 4.0 * D / dx ** 2 * np.sin(k * np.pi * dx / 2.0) ** 2
        out += a * np.sin(k * np.pi * x) * np.exp(-rate * t)
    return out


def run(make, n, t_end, implicit_dt):
    dx = 1.0 / (n + 1)
    x = dx * np.arange(1, n + 1)
    nl = sph.NodeList("rod", n=n, dim=1)
    pkg = Heat(nl, dx, implicit_dt)
    pkg.y.values[:] = exact(x, dx, 0.0)
    integ = make(sph.DataBase([nl]), [pkg])
    t0 = time.perf_counter()
    while integ.current_time < t_end:
        integ.step(t_end)
    wall = time.perf_counter() - t0
    err = float(np.max(np.abs(pkg.y.values - exact(x, dx, t_end))))
    return wall, integ.current_cycle, integ.stats["derivative_evaluations"], err


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--time", type=float, default=0.05)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--implicit-dt", type=float, default=2.5e-3,
                    help="the package's implicit dt vote (bounds the implicit multiplier)")
    ap.add_argument("--scene-n", type=int, default=None,
                    help="nodes of the conduction scene (default: the scene's, 400)")
    args = ap.parse_args(argv)
    n, t_end = args.nodes, args.time
    dx = 1.0 / (n + 1)
    print(f"heat equation, {n} nodes, to t = {t_end:g}; explicit limit dt = {0.5 * dx * dx:.3g}"
          f" ({t_end / (0.5 * dx * dx):.0f} explicit steps); best wall time of {args.repeat}")
    methods = [
        ("ForwardEuler", lambda db, p: ForwardEuler(db, p)),
        ("SynchronousRK2", lambda db, p: SynchronousRK2(db, p)),
    ]
    for mult in (10.0, 100.0, 1000.0):
        methods.append((f"BackwardEuler x{mult:g}",
                        lambda db, p, m=mult: BackwardEuler(db, p, max_allowed_dt_multiplier=m,
                                                            rtol=1e-8)))
    for rtol in (1e-4, 1e-6, 1e-8):
        methods.append((f"CVODE rtol={rtol:g}",
                        lambda db, p, r=rtol: CVODEIntegrator(
                            db, p, rtol=r, max_allowed_dt_multiplier=1000.0)))
    head = f"{'method':24s} {'wall s':>9s} {'steps':>7s} {'evals':>8s} {'max error':>10s}"
    print(head)
    print("-" * len(head))
    for name, make in methods:
        try:
            runs = [run(make, n, t_end, args.implicit_dt) for _ in range(args.repeat)]
        except IntegratorError as exc:       # an optional dependency is not installed
            print(f"{name:24s} not run: {exc}")
            continue
        wall = min(r[0] for r in runs)
        _, steps, evals, err = runs[0]
        print(f"{name:24s} {wall:9.3f} {steps:7d} {evals:8d} {err:10.2e}")
    print("\nerror: max over nodes against the exact semi-discrete solution (time error only)")
    scene_table(args.scene_n, args.repeat)
    return 0


def run_scene(integrator, n):
    from spheral.scenes.conduction import Conduction

    opts = {"integrator": integrator} if n is None else {"integrator": integrator, "n": n}
    problem = Conduction(**opts).build()
    integ = problem.integrator
    t0 = time.perf_counter()
    while integ.current_time < problem.goal_time:
        integ.step(problem.goal_time)
    wall = time.perf_counter() - t0
    L1 = problem.errors(problem.db, problem.goal_time)["specific thermal energy"]["L1"]
    return wall, dict(integ.stats), L1


def scene_table(n, repeat):
    print(f"\nconduction scene ({'default n' if n is None else f'n = {n}'}), best wall time of "
          f"{repeat}; ratios to SynchronousRK2")
    head = (f"{'integrator':16s} {'wall s':>7s} {'steps':>6s} {'evals':>6s} {'newton':>6s} "
            f"{'krylov':>6s} {'cvode':>6s} {'L1 eps':>9s} {'wall x':>7s} {'steps x':>8s} "
            f"{'evals x':>8s} {'L1 x':>6s}")
    print(head)
    print("-" * len(head))
    base = None
    for name in ("SynchronousRK2", "BackwardEuler", "CVODEIntegrator"):
        try:
            runs = [run_scene(name, n) for _ in range(repeat)]
        except IntegratorError as exc:
            print(f"{name:16s} not run: {exc}")
            continue
        wall = min(r[0] for r in runs)
        _, st, L1 = runs[0]
        row = (wall, st["steps"], st["derivative_evaluations"], L1)
        base = base or row
        print(f"{name:16s} {wall:7.3f} {st['steps']:6d} {st['derivative_evaluations']:6d} "
              f"{st['newton_iterations']:6d} {st['krylov_iterations']:6d} "
              f"{st['solver_steps']:6d} {L1:9.2e} {wall / base[0]:7.3f} "
              f"{st['steps'] / base[1]:8.4f} {st['derivative_evaluations'] / base[2]:8.3f} "
              f"{L1 / base[3]:6.2f}")


if __name__ == "__main__":
    sys.exit(main())
