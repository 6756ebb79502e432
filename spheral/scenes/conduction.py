"""A Gaussian pulse of specific thermal energy spreading by heat conduction: a stiff problem.

Static gas of density 1 on the unit interval (``dim=1``) or square (``dim=2``), a lattice
of ``n`` nodes per unit length, quintic B-spline at 1.51 nodes per h, no hydrodynamics:
only the :class:`~spheral.HeatConduction` package, with constant conductivity
``conductivity`` (specific heat 1, so the diffusivity is the conductivity). The energy
starts as :math:`1 + \\exp(-|x - x_c|^2 / (2\\sigma_0^2))`, :math:`\\sigma_0 = 0.05`, about
the centre, with reflecting walls on every side. The exact solution is the spreading
Gaussian (:class:`spheral.analytic.GaussianDiffusion`) summed over its images in the
walls, which make them zero-flux.

The explicit diffusion limit :math:`0.25\\,h^2/D` sets the step of an explicit method: at
the defaults (n = 400, conductivity 0.1, goal time 0.1) SynchronousRK2 takes about 2,800
steps, while the pulse changes on the time scale :math:`\\sigma^2/D`, a hundred times
longer. Implicit methods step at the package's accuracy vote instead: ``accuracy`` is
0.003 here (the package's default is 0.05), which puts the first-order time error of
BackwardEuler near the space error of the explicit run. Measured at the defaults (L1 of
the energy, steps, derivative evaluations): SynchronousRK2 6.5e-5, 2807, 5614;
BackwardEuler 4.7e-4, 143, 706; CVODEIntegrator 9.3e-5, 142, 2391 (633 internal steps).
"""

import numpy as np

from ..analytic.diffusion import GaussianDiffusion
from .base import Option, Problem, Scene, norms
from ._hydro_common import INTEGRATORS, KERNELS, make_integrator, make_kernel, reflecting

__all__ = ["Conduction"]
_WIDTH = 0.05


def _images(x, t, diffusivity, centre):
    """The 1D image sum of a unit Gaussian factor (width _WIDTH) between walls at 0 and 1."""
    g = GaussianDiffusion(1, diffusivity, amplitude=1.0, width=_WIDTH, background=0.0)
    total = np.zeros_like(x)
    for k in range(-3, 4):
        for c in (centre + 2.0 * k, -centre + 2.0 * k):
            g.centre = np.array([c])
            total += g.sample(x, t)["eps"]
    return total


class Conduction(Scene):
    """Gaussian heat pulse in static gas; ``n`` nodes per unit length, ``dim`` 1 or 2."""

    name = "conduction"
    description = "Gaussian pulse of thermal energy spreading by heat conduction (stiff)"
    options = (
        Option("n", None, int, "nodes per unit length (default: 400 in 1D, 100 in 2D)", low=8),
        Option("dim", 1, int, "dimension (1 or 2)", (1, 2)),
        Option("integrator", "BackwardEuler", str, "time integrator", INTEGRATORS),
        Option("conductivity", 0.1, float, "conductivity (= diffusivity here)", low=0.0,
               strict_low=True),
        Option("goal_time", 0.1, float, "end time", low=0.0, strict_low=True),
        Option("kernel", "NBSpline5", str, "interpolation kernel", KERNELS),
        Option("n_per_h", 1.51, float, "nodes per smoothing length", low=0.0, strict_low=True),
        Option("accuracy", 0.003, float, "HeatConduction's implicit accuracy factor (the "
               "implicit dt bound)", low=0.0, strict_low=True),
    )

    def build(self):
        import spheral as sph
        from ..eos import GammaLawGas
        from ..physics.conduction import HeatConduction

        p = self.params
        dim = int(p["dim"])
        n = int(p["n"]) if p["n"] is not None else (400 if dim == 1 else 100)
        kappa = p["conductivity"]
        kernel = make_kernel(p["kernel"], dim)
        g = (np.arange(n) + 0.5) / n
        x = (g[:, None] if dim == 1 else
             np.stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")], axis=1))
        dx = 1.0 / n
        nodes = sph.FluidNodeList("gas", n=x.shape[0], dim=dim, eos=GammaLawGas(5.0 / 3.0),
                                  n_per_h=p["n_per_h"], kernel_extent=kernel.kernel_extent)
        nodes.position.values[...] = x
        nodes.mass[:] = dx ** dim
        nodes.mass_density[:] = 1.0
        nodes.H.values[...] = np.eye(dim)[None] / (p["n_per_h"] * dx)

        def exact(t):
            prod = np.ones(x.shape[0])
            for a in range(dim):
                prod *= _images(nodes.position.values[:, a], t, kappa, 0.5)
            return 1.0 + prod

        nodes.specific_thermal_energy[:] = exact(0.0)
        db = sph.DataBase([nodes])
        cond = HeatConduction(db, kernel, conductivity=kappa, accuracy=p["accuracy"])
        for a in range(dim):
            e = tuple(np.eye(dim)[a])
            cond.append_boundary(reflecting((0.0,) * dim, e))
            cond.append_boundary(reflecting(tuple(np.eye(dim)[a]), tuple(-np.eye(dim)[a])))
        integ = make_integrator(p["integrator"], db, [cond], dt_max=p["goal_time"])

        def profiles(db, t):
            r = np.linalg.norm(nodes.position.values - 0.5, axis=1)
            return {"x": r, "specific thermal energy": (nodes.specific_thermal_energy[:].copy(),
                                                        exact(t))}

        def errors(db, t):
            prof = profiles(db, t)
            return {k: norms(*v) for k, v in prof.items() if k != "x"}

        return Problem(db=db, integrator=integ, goal_time=p["goal_time"], errors=errors,
                       profiles=profiles,
                       info={"n": n, "dim": dim, "n_nodes": int(x.shape[0]),
                             "xlabel": "distance from the centre",
                             "conductivity": kappa,
                             "explicit_dt": 0.25 * (p["n_per_h"] * dx) ** 2 / kappa})
