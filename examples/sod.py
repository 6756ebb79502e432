"""
Sod's shock tube
================

Sod's shock tube with SPH, compared with the exact Riemann solution.

A gamma-law gas (gamma = 1.4) fills [0, 1] between reflecting walls. At t = 0 a diaphragm
at x = 0.5 separates rho = 1, P = 1 (left) from rho = 0.125, P = 0.1 (right), both at rest.
All nodes carry the same mass, so the right half has 1/8 of the nodes. By t = 0.2 a
rarefaction, a contact and a shock have formed (p* = 0.30313, u* = 0.92745) and none has
reached a wall.

What to expect: the profiles follow the exact solution, with the shock and contact spread
over a few smoothing lengths; the L1 density error is a few times 1e-3 at n = 400 and
falls roughly as 1/n. The total energy is conserved to round-off (compatible energy).

Run: ``python examples/sod.py [n]`` (n nodes on the left half; default 400)
Writes sod.png beside the working directory.
"""

import sys

import numpy as np

from spheral import DataBase, FluidNodeList
from spheral.analytic import ExactRiemann
from spheral.boundaries import ReflectingBoundary
from spheral.controller import Controller
from spheral.eos import GammaLawGas
from spheral.integrators import SynchronousRK2
from spheral.kernels import WendlandC4
from spheral.physics.hydro import SPH
from spheral.plotting import plot_profiles

# -- parameters -----------------------------------------------------------------------
n_left = int(sys.argv[1]) if len(sys.argv) > 1 else 400
n_right = n_left // 8
gamma = 1.4
goal_time = 0.2
kernel = WendlandC4(dim=1)
n_per_h = 4.01                      # Wendland kernels have unit support in units of h

# -- nodes: equal masses, so the spacing follows the density ------------------------
dx_left, dx_right = 0.5 / n_left, 0.5 / n_right
x = np.concatenate([(np.arange(n_left) + 0.5) * dx_left,
                    0.5 + (np.arange(n_right) + 0.5) * dx_right])
left = x < 0.5
rho = np.where(left, 1.0, 0.125)
pressure = np.where(left, 1.0, 0.1)

gas = FluidNodeList("gas", n=x.size, dim=1, eos=GammaLawGas(gamma), n_per_h=n_per_h,
                    kernel_extent=kernel.kernel_extent)
gas.position[:, 0] = x
gas.mass[:] = dx_left
gas.mass_density[:] = rho
gas.specific_thermal_energy[:] = pressure / ((gamma - 1.0) * rho)
gas.H.values[:, 0, 0] = 1.0 / (n_per_h * np.where(left, dx_left, dx_right))
db = DataBase([gas])

# -- physics, boundaries, integrator -------------------------------------------------
hydro = SPH(db, kernel=kernel, cfl=0.25, compatible_energy=True)
hydro.append_boundary(ReflectingBoundary(point=(0.0,), normal=(1.0,)))
hydro.append_boundary(ReflectingBoundary(point=(1.0,), normal=(-1.0,)))
integrator = SynchronousRK2(db, [hydro], dt_max=0.01)

# -- run ---------------------------------------------------------------------------------
controller = Controller(integrator)
controller.advance(goal_time)

# -- compare with the exact solution -------------------------------------------------
t = controller.time
xs = gas.position[:, 0]
exact = ExactRiemann(1.0, 0.0, 1.0, 0.125, 0.0, 0.1, gamma, x0=0.5).sample(xs, t)
profiles = {"x": xs,
            "mass density": (gas.mass_density[:], exact["rho"]),
            "velocity": (gas.velocity[:, 0], exact["u"]),
            "pressure": (hydro.pressure(gas).values, exact["p"]),
            "specific thermal energy": (gas.specific_thermal_energy[:], exact["eps"])}
for name in ("mass density", "velocity", "pressure", "specific thermal energy"):
    numerical, analytic = profiles[name]
    print(f"L1 error of {name:<24} {np.mean(np.abs(numerical - analytic)):.4e}")
drift = controller.conservation()["total_energy"]["relative_drift"]
print(f"relative total-energy drift {drift:.2e}, {controller.cycle} steps")
plot_profiles(profiles, "sod.png", title=f"Sod, n={x.size}, t={t:.3g}")
print("wrote sod.png")
