"""Noh's implosion (Noh 1987) in planar, cylindrical or spherical geometry.

Cold gamma-law gas (gamma 5/3), rho 1, streaming at unit speed towards the origin,
reflecting walls on the coordinate planes through the origin (1D: x = 0; 2D/3D: a quarter
or octant of the sphere). A shock moves out at speed (gamma - 1)/2; behind it the gas is
at rest with density ((gamma+1)/(gamma-1))^d (4, 16, 64), ahead of it
rho = (1 + t/r)^(d-1).

The defaults are the setup of Spheral's tests/functional/Hydro/Noh/Noh-planar-1d.py:
100 nodes on [0, 1], quintic B-spline with 1.35 nodes per h (h_min 1e-4, h_max 0.1),
the SPH factory's limited Monaghan-Gingold viscosity (Cl 3, Cq 4.5), Courant factor 0.5,
CheapSynchronousRK2 from dt = 1e-4, compatible energy, grad-h, rigorous sum density and
the ideal H. Errors are measured as there: grid-weighted norms over 0.05 <= r <= 0.35
(Spheral's Pnorm.gridpnorm), which exclude the wall-heating layer.

Cylindrical and spherical runs use a lattice of spacing 1/n in the quarter (octant) of the
unit disc (ball), node mass rho0 dx^d, velocity -r/|r|, with the same defaults;
``walls=False`` fills the whole slab, disc or ball instead (the mirror images of the
nodes, without boundaries), against which the walls can be checked.
Spheral's tests/functional/Hydro/Noh/Noh-spherical-3d.py uses the quintic B-spline with
2.01 nodes per h, h_max 0.5 and 50 nodes per unit length, and asserts only energy
conservation (1e-10); its Noh-cylindrical-2d.py uses Wendland C4 with 4.01 nodes per h.
SPH converges at first order here: the shock runs ahead of the exact radius by about 0.9
initial lattice spacings (a lead taken while it forms at the walls), so in 2D and 3D it
meets upstream gas less compressed than the exact solution's, and the mean shocked density
over 0.4-0.8 of the shock radius at t = 0.6 is low by about 350/n percent in 2D (-8.7% at
n = 40) and 700/n percent in 3D (-29% at n = 24, -8.8% at n = 80); behind the shock the gas is at
rest with nearly the exact specific thermal energy, and 2.01 nodes per h is further off
at a given n (-41% at n = 24). ``benchmarks/bench_noh.py`` measures the error against run
time per resolution.
"""

import numpy as np

from .base import Option, Problem, Scene, norms
from ._hydro_common import (INTEGRATORS, KERNELS, VISCOSITIES, as_bool, grid_norms,
                            lattice_sectors, make_integrator, make_kernel, make_viscosity,
                            radial_bins, reflecting, start_up)

__all__ = ["Noh", "noh_density", "noh_post_shock", "noh_shape"]

_DIMS = {"planar": 1, "cylindrical": 2, "spherical": 3}
# nodes per unit length when the option is not given: the 3D octant at 100 would hold 524k
# nodes and run for over an hour (24: 7.2k nodes, 36 s)
_DEFAULT_N = {1: 100, 2: 100, 3: 24}


def noh_density(r, t, dim, gamma=5.0 / 3.0, rho0=1.0):
    """Exact Noh density at radius ``r`` and time ``t`` (Noh 1987)."""
    r = np.asarray(r, dtype=float)
    rs = 0.5 * (gamma - 1.0) * t
    inside = rho0 * ((gamma + 1.0) / (gamma - 1.0)) ** dim
    outside = rho0 * (1.0 + t / np.maximum(r, 1e-300)) ** (dim - 1)
    return np.where(r < rs, inside, outside)


def noh_post_shock(nodes, t, gamma=5.0 / 3.0, inner=0.4, outer=0.8):
    """Means over the nodes between ``inner`` and ``outer`` times the exact shock radius.

    Returns ``{"rho", "eps", "vr", "count"}``: mass density, specific thermal energy and
    radial velocity averaged over the nodes with ``inner r_s < r < outer r_s``, r_s =
    (gamma - 1) t / 2, away from both the wall-heated core and the shock front. Behind the
    shock the exact values are rho ((gamma + 1)/(gamma - 1))^d, eps 1/2 and vr 0.
    """
    x = nodes.position.values
    r = np.linalg.norm(x, axis=1)
    rs = 0.5 * (gamma - 1.0) * t
    sel = (r > inner * rs) & (r < outer * rs)
    vr = np.einsum("ka,ka->k", nodes.velocity.values[sel], x[sel]) / r[sel]
    return {"rho": float(np.mean(nodes.mass_density[:][sel])),
            "eps": float(np.mean(nodes.specific_thermal_energy[:][sel])),
            "vr": float(np.mean(vr)), "count": int(np.count_nonzero(sel))}


def _crossing_radius(r, vr, bin_width, level=-0.5):
    """Innermost radius where the binned radial velocity falls below ``level`` (linear
    interpolation between bins); nan if it never does."""
    rb, vb = radial_bins(r, vr, bin_width)
    below = np.flatnonzero(vb < level)
    if below.size == 0 or below[0] == 0:
        return float("nan")
    i = int(below[0])
    return float(rb[i - 1] + (vb[i - 1] - level) / (vb[i - 1] - vb[i]) * (rb[i] - rb[i - 1]))


def noh_shape(x, v, rho, t, bin_width, gamma=5.0 / 3.0):
    r"""Shape measures of a multi-D Noh implosion at time ``t`` (origin at the centre).

    Returns ``{"upstream_disturbed", "max_density_ratio", "sector_radii",
    "sector_spread"}``: the nodes beyond 1.2 r_s whose velocity differs from the exact
    inflow :math:`-\hat r` by more than 0.1; the largest density over the exact shocked
    density :math:`((\gamma+1)/(\gamma-1))^d`; the shock radius (where the radial
    velocity, binned by ``bin_width``, crosses -1/2) of the nodes near a coordinate axis and
    near the diagonals (:func:`~spheral.scenes._hydro_common.lattice_sectors`), over r_s;
    and their difference over r_s.
    """
    x = np.asarray(x, dtype=float)
    v = np.asarray(v, dtype=float)
    d = x.shape[1]
    r = np.linalg.norm(x, axis=1)
    rhat = x / np.maximum(r, 1e-300)[:, None]
    rs = 0.5 * (gamma - 1.0) * t
    vr = np.einsum("ka,ka->k", v, rhat)
    disturbed = (r > 1.2 * rs) & (np.linalg.norm(v + rhat, axis=1) > 0.1)
    radii = {name: _crossing_radius(r[sel], vr[sel], bin_width) / rs
             for name, sel in lattice_sectors(x).items()}
    return {"upstream_disturbed": int(np.count_nonzero(disturbed)),
            "max_density_ratio": float(np.max(rho) / ((gamma + 1.0) / (gamma - 1.0)) ** d),
            "sector_radii": radii, "sector_spread": abs(radii["axis"] - radii["diagonal"])}


class Noh(Scene):
    """Noh implosion; ``geometry`` planar/cylindrical/spherical, ``n`` nodes per unit length."""

    name = "noh"
    description = "Noh implosion (planar, cylindrical or spherical), gamma 5/3"
    options = (
        Option("geometry", "planar", str, "planar (1D), cylindrical (2D) or spherical (3D)",
               tuple(_DIMS)),
        Option("n", None, int, "nodes per unit length along each axis (default: 100 planar "
               "and cylindrical, 24 spherical, a run of about 40 s on one core)", low=2),
        Option("gamma", 5.0 / 3.0, float, "ratio of specific heats", low=1.0, strict_low=True),
        Option("kernel", "NBSpline5", str, "interpolation kernel", KERNELS),
        Option("n_per_h", 1.35, float, "nodes per smoothing length", low=0.0, strict_low=True),
        Option("integrator", "CheapSynchronousRK2", str, "time integrator", INTEGRATORS),
        Option("cfl", 0.5, float, "Courant factor", low=0.0, strict_low=True),
        Option("viscosity", "LimitedMonaghanGingold", str, "artificial viscosity", VISCOSITIES),
        Option("Cl", None, float, "linear viscosity coefficient (default: kernel extent, 3 for NBSpline5)",
               low=0.0),
        Option("Cq", None, float, "quadratic viscosity coefficient (default: extent^2/2, 4.5 for NBSpline5)",
               low=0.0),
        Option("goal_time", 0.6, float, "end time", low=0.0, strict_low=True),
        Option("compatible_energy", True, as_bool, "compatible energy update"),
        Option("energy_weighting", "predicted", str, "split of each pair's work in the "
               "compatible energy", ("monotone", "predicted", "dudt")),
        Option("r_min", 0.05, float, "inner radius of the error norms", low=0.0),
        Option("r_max", 0.35, float, "outer radius of the error norms", low=0.0),
        Option("walls", True, as_bool, "reflecting walls on the coordinate planes (the half "
               "line, quarter disc or octant); false: the whole slab, disc or ball"),
    )

    reflecting = staticmethod(reflecting)

    def build(self):
        import spheral as sph
        from ..eos import GammaLawGas
        from ..physics.hydro import SPH

        p = self.params
        dim = _DIMS[p["geometry"]]
        n = int(_DEFAULT_N[dim] if p["n"] is None else p["n"])
        gamma = p["gamma"]
        kernel = make_kernel(p["kernel"], dim)
        dx = 1.0 / n
        axis = (np.arange(n) + 0.5) * dx
        if not p["walls"]:
            axis = np.concatenate([-axis[::-1], axis])
        axes = [axis] * dim
        x = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
        if dim > 1:
            x = x[np.linalg.norm(x, axis=1) <= 1.0]
        r = np.linalg.norm(x, axis=1)   # > 0: no node on a coordinate plane
        nodes = sph.FluidNodeList("gas", n=x.shape[0], dim=dim, eos=GammaLawGas(gamma),
                                  n_per_h=p["n_per_h"], kernel_extent=kernel.kernel_extent,
                                  h_min=1e-4, h_max=0.1)
        nodes.position.values[...] = x
        nodes.mass[:] = dx ** dim
        nodes.mass_density[:] = 1.0
        nodes.velocity.values[...] = -x / r[:, None]
        nodes.specific_thermal_energy[:] = 0.0
        nodes.H.values[...] = np.eye(dim)[None] / (p["n_per_h"] * dx)
        db = sph.DataBase([nodes])
        Q = make_viscosity(p["viscosity"], kernel, p["Cl"], p["Cq"])
        hydro = SPH(db, kernel, Q=Q, cfl=p["cfl"], compatible_energy=p["compatible_energy"],
                    energy_weighting=p["energy_weighting"])
        walls = [self.reflecting(tuple(0.0 for _ in range(dim)), tuple(np.eye(dim)[k]))
                 for k in range(dim)] if p["walls"] else []
        for w in walls:
            hydro.append_boundary(w)
        start_up(db, hydro, walls)
        integ = make_integrator(p["integrator"], db, [hydro], dt_min=1e-6, dt_max=0.1,
                                last_dt=1e-4)

        def profiles(db, t):
            rr = np.linalg.norm(nodes.position.values, axis=1)
            vr = np.einsum("ka,ka->k", nodes.velocity.values, nodes.position.values) / np.maximum(rr, 1e-300)
            return {"x": rr, "mass density": (nodes.mass_density[:], noh_density(rr, t, dim, gamma)),
                    "radial velocity": (vr, np.where(rr < 0.5 * (gamma - 1) * t, 0.0, -1.0))}

        def errors(db, t):
            prof = profiles(db, t)
            rr = prof["x"]
            return {k: grid_norms(rr, *v, rmin=p["r_min"], rmax=p["r_max"]) if dim == 1
                    else norms(*(np.asarray(a)[(rr >= p["r_min"]) & (rr <= p["r_max"])] for a in v))
                    for k, v in prof.items() if k != "x"}

        return Problem(db=db, integrator=integ, goal_time=p["goal_time"], errors=errors,
                       profiles=profiles, info={"dim": dim, "n_nodes": int(x.shape[0]),
                                                "geometry": p["geometry"], "n": n})
