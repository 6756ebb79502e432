"""
Plugin physics: constant gravity
================================

Plugin physics: projectiles under constant gravity, with a package found by its name.

The ``ConstantGravity`` package is not part of spheral: it comes from the separate
``spheral-gravity`` distribution (``pip install plugins/spheral-gravity``), which declares
it in the ``spheral.physics`` entry-point group. This script never imports that
distribution; it asks spheral's plugin registry for the package by name, exactly as
``spheral run`` and TOML scene files do.

Ten projectiles are launched from the origin at different angles with speed 1 under
g = (0, -1). Used alone, ConstantGravity also advances positions and velocities, so the
paths are parabolas:  x(t) = v0 t,  y(t) = v0y t - t^2 / 2.

What to expect: with the second-order SynchronousRK2 the positions match the parabolas to
round-off (the exact solution is quadratic in t), and the kinetic plus potential energy is
constant.

Run: ``python examples/gravity.py``
"""

import numpy as np

import spheral.plugins as plugins
from spheral import DataBase, NodeList
from spheral.controller import Controller
from spheral.integrators import SynchronousRK2

# -- the plugin package, by entry-point name ----------------------------------------
print("physics packages available:", ", ".join(plugins.names("spheral.physics")))
ConstantGravity = plugins.load("spheral.physics", "ConstantGravity")

# -- projectiles ---------------------------------------------------------------------
g = np.array([0.0, -1.0])
angles = np.linspace(15.0, 75.0, 10) * np.pi / 180.0
v0 = np.stack([np.cos(angles), np.sin(angles)], axis=1)
stones = NodeList("stones", n=len(angles), dim=2)
stones.mass[:] = 1.0
stones.velocity.values[...] = v0
stones.H.values[...] = np.eye(2) / 0.01         # h = 0.01 sets the gravity dt vote
db = DataBase([stones])

gravity = ConstantGravity(g=g)
integrator = SynchronousRK2(db, [gravity], dt_max=0.05)
controller = Controller(integrator)
controller.advance(goal_time=1.0)

# -- compare with the parabolas ------------------------------------------------------
t = controller.time
exact = v0 * t + 0.5 * g * t * t
error = np.abs(stones.position.values - exact).max()
height = stones.position.values[:, 1]
energy = 0.5 * np.sum(stones.velocity.values ** 2) - np.sum(g[1] * height)
energy0 = 0.5 * np.sum(v0 ** 2)
print(f"t = {t:.3f} after {controller.cycle} steps: largest position error {error:.2e}, "
      f"relative energy change {(energy - energy0) / energy0:.2e}")
