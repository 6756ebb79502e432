"""Integrator overhead: steps per second and per-phase time of every registered integrator.

The scene is a harmonic oscillator, x'' = -omega^2 x, on the position and velocity of one
node list (100 nodes by default, 3-d): a package whose derivative evaluation is two array
operations, so what is measured is the integrator's own work per step (State and
StateDerivatives construction, snapshots, the policy loop, hooks, dt selection). Beside
it, in the same run, a hand-written numpy midpoint RK2 loop does the same arithmetic; the
overhead ratio is the integrator's time per derivative evaluation over the numpy loop's.

Run::

    python benchmarks/bench_integrators.py [--nodes 100] [--steps 2000] [--repeat 3]

Each timing is the best of ``--repeat`` runs (wall clock, time.perf_counter).
"""

import argparse
import math
import sys
import time

import numpy as np

import spheral as sph
from spheral import plugins
from spheral.errors import IntegratorError
from spheral.state import IncrementState

OMEGA = 2.0


class Oscillator(sph.Physics):
    """x'' = -omega^2 x on every node; fixed dt vote."""

    def __init__(self, nl, dt):
        super().__init__()
        self.nl = nl
        self.vote = dt
        d = nl.dim
        self.dx = sph.Field("delta position", nl, (d,))
        self.dv = sph.Field("delta velocity", nl, (d,))
        self.kx, self.kv = "position|" + nl.name, "velocity|" + nl.name
        self.kdx, self.kdv = "delta position|" + nl.name, "delta velocity|" + nl.name

    def register_state(self, db, state):
        state.enroll(self.nl.position, IncrementState())
        state.enroll(self.nl.velocity, IncrementState())

    def register_derivatives(self, db, derivs):
        derivs.enroll(self.dx)
        derivs.enroll(self.dv)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        np.copyto(derivs[self.kdx].values, state[self.kv].values)
        np.multiply(state[self.kx].values, -OMEGA * OMEGA, out=derivs[self.kdv].values)

    def dt(self, db, state, derivs, t):
        return (self.vote, "fixed")


def initial(n, dim=3, seed=7):
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n, dim)), rng.standard_normal((n, dim))


def time_integrator(cls, n, steps, dt):
    nl = sph.NodeList("osc", n=n, dim=3)
    x0, v0 = initial(n)
    nl.position.values[:] = x0
    nl.velocity.values[:] = v0
    db = sph.DataBase([nl])
    integ = cls(db, [Oscillator(nl, dt)])
    integ.step(math.inf)  # warm-up (first-step extras, lazy imports)
    integ.stats.reset()
    t0 = time.perf_counter()
    for _ in range(steps):
        integ.step(math.inf)
    return time.perf_counter() - t0, integ.stats


def time_numpy_rk2(n, steps, dt):
    x, v = initial(n)
    x, v = x.copy(), v.copy()
    w2 = OMEGA * OMEGA
    t0 = time.perf_counter()
    for _ in range(steps):
        # midpoint RK2, the same arithmetic as SynchronousRK2 on this package
        dx, dv = v.copy(), -w2 * x
        xm, vm = x + 0.5 * dt * dx, v + 0.5 * dt * dv
        dx, dv = vm.copy(), -w2 * xm
        x += dt * dx
        v += dt * dv
    return time.perf_counter() - t0


def best(fn, repeat):
    results = [fn() for _ in range(repeat)]
    return min(results, key=lambda r: r[0] if isinstance(r, tuple) else r)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--dt", type=float, default=1e-3)
    args = ap.parse_args(argv)
    n, steps, dt = args.nodes, args.steps, args.dt

    ref = best(lambda: time_numpy_rk2(n, steps, dt), args.repeat)
    ref_per_eval = ref / steps / 2
    print(f"oscillator, {n} nodes (3-d), {steps} steps of dt={dt:g}, best of {args.repeat}")
    print(f"numpy midpoint RK2 loop: {steps / ref:12.0f} steps/s  "
          f"{1e6 * ref / steps:8.2f} us/step\n")
    phases = ("setup", "snapshot", "dt", "derivatives", "update", "boundaries", "hooks",
              "solver")
    head = (f"{'integrator':22s} {'steps/s':>9s} {'us/step':>9s} {'evals':>6s} "
            f"{'x numpy':>8s} {'x/eval':>7s}  " + " ".join(f"{p[:7]:>7s}" for p in phases))
    print(head)
    print("-" * len(head))
    for name in plugins.names("spheral.integrators"):
        cls = plugins.load("spheral.integrators", name)
        try:
            elapsed, stats = best(lambda: time_integrator(cls, n, steps, dt), args.repeat)
        except IntegratorError as exc:       # an optional dependency is not installed
            print(f"{name:22s} not run: {exc}")
            continue
        evals = stats["derivative_evaluations"] / steps
        per_step = elapsed / steps
        ratio = per_step / (ref / steps)
        ratio_eval = per_step / evals / ref_per_eval
        ps = stats["phase_seconds"]
        cols = " ".join(f"{1e6 * ps[p] / steps:7.2f}" for p in phases)
        print(f"{name:22s} {steps / elapsed:9.0f} {1e6 * per_step:9.2f} {evals:6.2f} "
              f"{ratio:8.1f} {ratio_eval:7.1f}  {cols}")
    print("\nphase columns: microseconds per step; 'x numpy': time per step over the numpy "
          "RK2 loop's;\n'x/eval': the same per derivative evaluation.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
