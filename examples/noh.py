"""
Noh's implosion
===============

Noh's implosion: cold gas streaming into a wall, with the built-in ``noh`` scene.

Gamma-law gas (gamma = 5/3, rho = 1, no pressure) moves at unit speed towards the origin.
A shock stands off the origin and moves out at (gamma - 1)/2 = 1/3; behind it the gas is at
rest with density 4, 16 or 64 in planar, cylindrical or spherical geometry, ahead of it the
density grows as (1 + t/r)^(d-1) (Noh 1987, J. Comput. Phys. 72, 78).

The scene builds nodes, SPH, walls and integrator; this script changes the options, runs it
and compares with the exact density. What to expect (planar, n = 100, t = 0.6): the shock
near r = 0.2, the post-shock density close to 4 with SPH's wall heating dip near r = 0, and
an L1 density error (0.05 < r < 0.35) near 0.051 (Spheral's own SPH: 0.0538), dominated by
the smeared shock.

Run: ``python examples/noh.py [planar|cylindrical|spherical] [n]``
Writes noh-<geometry>.png.
"""

import sys

import numpy as np

from spheral import scenes
from spheral.analytic import Noh
from spheral.controller import Controller
from spheral.plotting import plot_profiles

geometry = sys.argv[1] if len(sys.argv) > 1 else "planar"
n = int(sys.argv[2]) if len(sys.argv) > 2 else (100 if geometry == "planar" else 40)

scene = scenes.load("noh", geometry=geometry, n=n)
problem = scene.build()
controller = Controller(problem.integrator)
controller.advance(problem.goal_time)

t = controller.time
profiles = problem.profiles(problem.db, t)
r = profiles["x"]
rho, _ = profiles["mass density"]
exact = Noh(geometry).sample(r, t)["rho"]
window = (r > 0.05) & (r < 0.35)
print(f"{geometry} Noh, {problem.db.n_internal} nodes, t = {t:.3g}: L1 density error "
      f"(0.05 < r < 0.35) {np.mean(np.abs(rho - exact)[window]):.3e}")
for field, norm in problem.errors(problem.db, t).items():
    print(f"  scene norms of {field}: L1 {norm['L1']:.3e}, Linf {norm['Linf']:.3e}")
plot_profiles(profiles, f"noh-{geometry}.png", title=f"Noh ({geometry}), t={t:.3g}",
              xlabel="r")
print(f"wrote noh-{geometry}.png")
