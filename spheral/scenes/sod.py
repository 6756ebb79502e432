"""Sod's shock tube (Sod 1978) with equal-mass SPH nodes between reflecting walls.

Gamma-law gas (gamma 1.4) on [0, 1], diaphragm at 0.5: rho 1, P 1 on the left and
rho 0.125, P 0.1 on the right, at rest. Equal node masses: ``n`` nodes on the left half,
``n/8`` on the right. At t = 0.2 the waves have not reached the walls; the exact solution
is :class:`spheral.analytic.ExactRiemann` (p* = 0.30313, u* = 0.92745).

The defaults (quintic B-spline, 1.51 nodes per h, Courant 0.5) were chosen on the work-
precision plot (``spheral bench``): against the Wendland C4 kernel at 4.01 nodes per h and
Courant 0.25 they reach a given density error in less wall time at every resolution
measured (n = 400: L1 3.19e-3 against 4.59e-3 in the same 0.44 s). On PySPH's Sod set-up
(640 + 80 nodes, t = 0.15, L1 the mean over nodes of |rho - exact|), where PySPH's default
scheme reaches 0.0028, they give 0.0020 (Wendland C4: 0.0030).
"""

import numpy as np

from ..analytic.riemann import ExactRiemann
from .base import Option, Problem, Scene, norms
from ._hydro_common import as_bool, INTEGRATORS, KERNELS, make_integrator, make_kernel, reflecting, start_up

__all__ = ["Sod"]


class Sod(Scene):
    """Sod shock tube; options ``n`` (nodes left of the diaphragm), kernel, integrator, ..."""

    name = "sod"
    description = "Sod shock tube, gamma 1.4, equal-mass nodes, reflecting walls, t = 0.2"
    options = (
        Option("n", 400, int, "nodes on the left half [0, 0.5] (n/8 on the right)", low=16),
        Option("gamma", 1.4, float, "ratio of specific heats", low=1.0, strict_low=True),
        Option("kernel", "NBSpline5", str, "interpolation kernel (NBSpline5 with Courant 0.5 "
               "reaches a given error in less time than WendlandC4 with 0.25: spheral bench)",
               KERNELS),
        Option("n_per_h", None, float, "nodes per smoothing length (default: 4.01 Wendland, 1.51 B-spline)",
               low=0.0, strict_low=True),
        Option("integrator", "SynchronousRK2", str, "time integrator (the implicit ones "
               "too: they work, and do not pay on a shock tube)", INTEGRATORS),
        Option("cfl", 0.5, float, "Courant factor", low=0.0, strict_low=True),
        Option("goal_time", 0.2, float, "end time", low=0.0, strict_low=True),
        Option("compatible_energy", True, as_bool, "compatible energy update"),
        Option("energy_weighting", "predicted", str, "split of each pair's work in the "
               "compatible energy", ("monotone", "predicted", "dudt")),
        Option("density_update", "rigorous_sum", str, "mass density update",
               ("rigorous_sum", "sum", "integrate")),
    )

    #: boundary factory (point, normal) -> Boundary; spheral.boundaries.ReflectingBoundary
    reflecting = staticmethod(reflecting)

    def build(self):
        import spheral as sph
        from ..eos import GammaLawGas
        from ..physics.hydro import SPH

        p = self.params
        n = int(p["n"])
        gamma = p["gamma"]
        kernel = make_kernel(p["kernel"], 1)
        n_per_h = p["n_per_h"] or (4.01 if kernel.kernel_extent == 1.0 else 1.51)
        dxl = 0.5 / n
        nr = max(1, n // 8)
        dxr = 0.5 / nr
        x = np.concatenate([(np.arange(n) + 0.5) * dxl, 0.5 + (np.arange(nr) + 0.5) * dxr])
        left = x < 0.5
        rho = np.where(left, 1.0, 0.125)
        P = np.where(left, 1.0, 0.1)
        nodes = sph.FluidNodeList("gas", n=x.size, dim=1, eos=GammaLawGas(gamma),
                                  n_per_h=n_per_h, kernel_extent=kernel.kernel_extent)
        nodes.position[:, 0] = x
        nodes.mass[:] = dxl
        nodes.mass_density[:] = rho
        nodes.specific_thermal_energy[:] = P / ((gamma - 1.0) * rho)
        nodes.H.values[:, 0, 0] = 1.0 / (n_per_h * np.where(left, dxl, dxr))
        db = sph.DataBase([nodes])
        hydro = SPH(db, kernel, cfl=p["cfl"], compatible_energy=p["compatible_energy"],
                    density_update=p["density_update"], energy_weighting=p["energy_weighting"])
        walls = [self.reflecting((0.0,), (1.0,)), self.reflecting((1.0,), (-1.0,))]
        for w in walls:
            hydro.append_boundary(w)
        start_up(db, hydro, walls)
        # dt_min: a vote below it is a blow-up (Integrator.clamp_dt_min), not a step
        integ = make_integrator(p["integrator"], db, [hydro], dt_min=1e-8, dt_max=0.01)
        exact = ExactRiemann(1.0, 0.0, 1.0, 0.125, 0.0, 0.1, gamma, 0.5)

        def profiles(db, t):
            xs = nodes.position[:, 0]
            ex = exact.sample(xs, t)
            P_now = hydro.pressure(nodes).values
            return {"x": xs, "mass density": (nodes.mass_density[:], ex["rho"]),
                    "velocity": (nodes.velocity[:, 0], ex["u"]), "pressure": (P_now, ex["p"]),
                    "specific thermal energy": (nodes.specific_thermal_energy[:], ex["eps"])}

        def errors(db, t):
            prof = profiles(db, t)
            return {k: norms(*v) for k, v in prof.items() if k != "x"}

        return Problem(db=db, integrator=integ, goal_time=p["goal_time"], errors=errors,
                       profiles=profiles,
                       info={"n_left": n, "n_total": int(x.size), "dim": 1, "kernel": p["kernel"],
                             "p_star": exact.p_star, "u_star": exact.u_star})
