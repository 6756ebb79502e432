"""A linear sound wave travelling around a periodic one-dimensional box.

Gamma-law gas (gamma 5/3) of density 1 and sound speed 1 on [0, 1] with periodic ends;
a right-moving wave of relative density amplitude ``amplitude`` (1e-6) and one
wavelength across the box: :math:`\\delta\\rho/\\rho_0 = A\\sin(2\\pi(x - t))`,
:math:`v = c_s\\,\\delta\\rho/\\rho_0`, adiabatic pressure and thermal energy. At
``goal_time`` = 1 the wave has gone once around the box; the exact solution is
:class:`spheral.analytic.AcousticWave`.

The setup follows Spheral's tests/functional/Hydro/AcousticWave/AcousticWave-1d.py:
integrated density and H, compatible energy, grad-h, Courant factor 0.35, Verlet;
equal-mass nodes sit where the cumulative mass of the perturbed density reaches
:math:`(i + 1/2)/N` of the total. Two defaults differ, so that the density error
converges at second order as N grows:

* kernel: the quintic B-spline with 2 nodes per h. At a fixed number of nodes per h the
  discrete kernel sums carry an error that does not shrink with h (Spheral's Wendland C2
  at 2.5 nodes per h: the pressure-gradient sum is off by 1.6e-3), which stops the
  convergence near N = 128; B-splines at an integer number of nodes per h sum exactly on
  a lattice, leaving the O(h^2) errors.
* viscosity: the limited Monaghan-Gingold form (the SPH factory's default, Cl 3, Cq 4.5)
  instead of the plain one with Cl = Cq = 1, whose linear term damps a smooth wave at a
  rate proportional to h (first-order errors). Some viscosity is needed: without it the
  grid-scale modes grow under the second-order integrators.
"""

import numpy as np

from ..analytic.acoustic import AcousticWave
from .base import Option, Problem, Scene, norms
from ._hydro_common import (INTEGRATORS, KERNELS, VISCOSITIES, as_bool, make_integrator,
                            make_kernel, make_viscosity, periodic, start_up)

__all__ = ["Acoustic", "wave_positions"]


def wave_positions(n, amplitude, length=1.0, rho0=1.0):
    r"""Positions of ``n`` equal-mass nodes resolving :math:`\rho_0(1 + A\sin kx)` on [0, L).

    Node i sits where the cumulative mass
    :math:`M(x) = \rho_0\,(x + (A/k)(1 - \cos kx))` equals :math:`(i + 1/2)\rho_0 L/n`
    (Newton iteration to round-off), :math:`k = 2\pi/L`.

    Parameters
    ----------
    n : int
    amplitude : float
    length, rho0 : float, optional

    Returns
    -------
    ndarray, shape (n,)
    """
    k = 2.0 * np.pi / length
    q = (np.arange(n) + 0.5) * (length / n)
    x = q.copy()
    for _ in range(50):
        f = x + amplitude / k * (1.0 - np.cos(k * x)) - q
        step = f / (1.0 + amplitude * np.sin(k * x))
        x -= step
        if np.max(np.abs(step)) <= 1e-16 * length:
            break
    return x


class Acoustic(Scene):
    """Travelling sound wave in a periodic box; ``n`` nodes, ``amplitude`` 1e-6."""

    name = "acoustic"
    description = "Linear sound wave around a periodic 1D box, amplitude 1e-6, one period"
    options = (
        Option("n", 100, int, "number of nodes", low=4),
        Option("amplitude", 1e-6, float, "relative density amplitude", low=0.0, high=0.5),
        Option("gamma", 5.0 / 3.0, float, "ratio of specific heats", low=1.0, strict_low=True),
        Option("cs", 1.0, float, "sound speed", low=0.0, strict_low=True),
        Option("kernel", "NBSpline5", str, "interpolation kernel", KERNELS),
        Option("n_per_h", 2.0, float, "nodes per smoothing length", low=0.0, strict_low=True),
        Option("integrator", "Verlet", str, "time integrator", INTEGRATORS),
        Option("cfl", 0.35, float, "Courant factor", low=0.0, strict_low=True),
        Option("goal_time", 1.0, float, "end time (one period for cs = 1)", low=0.0,
               strict_low=True),
        Option("viscosity", "LimitedMonaghanGingold", str, "artificial viscosity", VISCOSITIES),
        Option("density_update", "integrate", str, "mass density update",
               ("rigorous_sum", "sum", "integrate")),
        Option("h_update", "integrate", str, "smoothing-scale update", ("ideal", "integrate", "fixed")),
        Option("compatible_energy", True, as_bool, "compatible energy update"),
    )

    periodic = staticmethod(periodic)

    def build(self):
        import spheral as sph
        from ..eos import GammaLawGas
        from ..physics.hydro import SPH

        p = self.params
        n, A, gamma, cs = int(p["n"]), p["amplitude"], p["gamma"], p["cs"]
        kernel = make_kernel(p["kernel"], 1)
        wave = AcousticWave(rho0=1.0, cs=cs, gamma=gamma, amplitude=A, wavelength=1.0,
                            box_length=1.0, mode="right")
        x = wave_positions(n, A)
        ic = wave.sample(x, 0.0)
        m = 1.0 / n
        nodes = sph.FluidNodeList("gas", n=n, dim=1, eos=GammaLawGas(gamma), n_per_h=p["n_per_h"],
                                  kernel_extent=kernel.kernel_extent, h_max=0.25)
        nodes.position[:, 0] = x
        nodes.mass[:] = m
        nodes.mass_density[:] = ic["rho"]
        nodes.velocity[:, 0] = ic["v"]
        nodes.specific_thermal_energy[:] = ic["eps"]
        nodes.H.values[:, 0, 0] = ic["rho"] / (p["n_per_h"] * m)
        db = sph.DataBase([nodes])
        Q = make_viscosity(p["viscosity"], kernel)
        Q.epsilon2 = 1e-30  # Spheral's AcousticWave-1d.py: no softening of mu at this amplitude
        hydro = SPH(db, kernel, Q=Q, cfl=p["cfl"], compatible_energy=p["compatible_energy"],
                    density_update=p["density_update"], h_update=p["h_update"])
        box = self.periodic((0.0,), (1.0,), (1.0,), (-1.0,))
        hydro.append_boundary(box)
        start_up(db, hydro, [box])
        integ = make_integrator(p["integrator"], db, [hydro], dt_min=1e-10, dt_max=0.1,
                                last_dt=1e-10)

        def profiles(db, t):
            xs = np.mod(nodes.position[:, 0], 1.0)
            ex = wave.sample(xs, t)
            return {"x": xs, "mass density": (nodes.mass_density[:], ex["rho"]),
                    "velocity": (nodes.velocity[:, 0], ex["v"]),
                    "pressure": (hydro.pressure(nodes).values.copy(), ex["p"])}

        def errors(db, t):
            prof = profiles(db, t)
            return {k: norms(*v) for k, v in prof.items() if k != "x"}

        return Problem(db=db, integrator=integ, goal_time=p["goal_time"], errors=errors,
                       profiles=profiles,
                       info={"n": n, "dim": 1, "amplitude": A, "period": wave.period,
                             "kernel": p["kernel"]})
