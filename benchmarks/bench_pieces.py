"""What each optional piece costs: the time of a step with it, over the time without it.

Run::

    python benchmarks/bench_pieces.py [--n 60] [--dim 2] [--steps 5] [--repeat 3]

A ``dim``-D lattice of ``n**dim`` nodes between reflecting walls (a gas at rest with a
gentle energy gradient), SynchronousRK2. The reference is the lightest set-up (plain
Monaghan-Gingold viscosity, fixed H, integrated density, no grad-h, no compatible energy);
each row turns one piece on and prints the step time over the reference's, measured side
by side (reference and piece in turn, best of ``repeat``). ``tests/physics/test_pay_for_use.py``
checks that a piece turned off registers nothing and runs no pass.
"""

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import spheral as sph

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "_support"))
from lattices import lattice_gas  # noqa: E402

LIGHT = {"gradh": False, "h_update": "fixed", "density_update": "integrate",
         "compatible_energy": False}

PIECES = [
    ("grad-h", {"gradh": True}, {}),
    ("ideal H", {"h_update": "ideal"}, {}),
    ("integrated H", {"h_update": "integrate"}, {}),
    ("rigorous summed density", {"density_update": "rigorous_sum"}, {}),
    ("summed density", {"density_update": "sum"}, {}),
    ("compatible energy", {"compatible_energy": True}, {}),
    ("XSPH", {"xsph": True}, {}),
    ("viscosity limiter", {"Q": "limited"}, {}),
    ("Balsara switch", {"Q": "balsara"}, {}),
    ("artificial conductivity", {"conductivity": 1.0}, {}),
    ("ghost culling", {}, {"cull_ghost_nodes": True}),
    ("gravity (plugin)", {}, {"gravity": True}),
    ("SPH defaults", {"gradh": True, "h_update": "ideal", "density_update": "rigorous_sum",
                      "compatible_energy": True}, {}),
]


def build(n, dim, options, controls):
    options = dict(LIGHT, **options)
    q = options.pop("Q", None)
    options["Q"] = (sph.LimitedMonaghanGingoldViscosity() if q == "limited"
                    else sph.MonaghanGingoldViscosity(balsara=(q == "balsara")))
    controls = dict(controls)
    packages = []
    if controls.pop("gravity", False):
        from spheral_gravity import ConstantGravity
        packages.append(ConstantGravity(g=tuple([0.0] * (dim - 1) + [-1e-3])))
    db, hydro = lattice_gas(n, dim, eps=lambda x: 1.0 + 0.1 * x[:, 0], **options)
    return sph.integrators.SynchronousRK2(db, [hydro] + packages, dt_min=1e-12, dt_max=1e-3,
                                          allow_dt_check=False, **controls)


def step_time(n, dim, options, controls, steps):
    integ = build(n, dim, options, controls)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sph.SpheralWarning)
        integ.step(1.0)
        t0 = time.perf_counter()
        for _ in range(steps):
            integ.step(1.0)
    return (time.perf_counter() - t0) / steps


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=60)
    ap.add_argument("--dim", type=int, default=2)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    print(f"{args.dim}D lattice of {args.n ** args.dim} nodes, SynchronousRK2, "
          f"best of {args.repeat} x {args.steps} steps")
    print(f"{'piece':26s} {'ms/step':>9s} {'reference':>10s} {'ratio':>7s}")
    for label, options, controls in PIECES:
        if controls.get("gravity"):
            try:
                import spheral_gravity  # noqa: F401
            except ImportError:
                print(f"{label:26s} (spheral-gravity is not installed)")
                continue
        ref, mine = np.inf, np.inf
        for _ in range(args.repeat):
            ref = min(ref, step_time(args.n, args.dim, {}, {}, args.steps))
            mine = min(mine, step_time(args.n, args.dim, options, controls, args.steps))
        print(f"{label:26s} {1e3 * mine:9.2f} {1e3 * ref:10.2f} {mine / ref:7.3f}", flush=True)


if __name__ == "__main__":
    main()
