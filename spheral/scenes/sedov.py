"""The Sedov-Taylor point blast (Sedov 1959) in planar, cylindrical or spherical geometry.

Cold (p = 0), uniform gas of density 1 at rest; the blast energy ``E`` (of the whole,
unmirrored flow) is deposited in a few nodes around the origin. Reflecting walls on the
coordinate planes through the origin leave the half line (1D), quarter plane (2D) or
octant (3D), which hold E/2, E/4 and E/8. The run stops when the similarity solution's
shock reaches ``goal_radius``: :math:`R(t) = (E t^2/(\\alpha\\rho_0))^{1/(j+2)}`
(:class:`spheral.analytic.Sedov`).

The setups follow Spheral's tests/functional/Hydro/Sedov/Sedov-planar-1d.py and
Sedov-cylindrical-2d.py: 50 nodes per unit length on a lattice, the energy spread as
:math:`\\varepsilon_i \\propto W(|H_i x_i|/0.5)` ("smoothSpike"), compatible energy,
grad-h, ideal H, CheapSynchronousRK2 from dt = 1e-8, shock at 0.8. Planar: quintic
B-spline, 1.51 nodes per h, Courant 0.5, the SPH factory's limited viscosity (Cl 3,
Cq 4.5). Cylindrical: cubic B-spline, 1 node per h, Courant 0.25, limited viscosity with
Cl = Cq = 2. Spherical (an addition) uses the cylindrical choices.

On the lattice the multi-D blast's entropy lands on the few nodes of the energy spike and
on the nodes of the lattice lines through them (the diagonal, in the quarter plane): they
stay hot and underdense, and their pressure drives a jet of nodes along those lines ahead
of the shock, with density clumps on its flanks, worse as the resolution grows. Turning
the lattice by 20 degrees turns the jets with it; a node on the origin instead of four
around it gives jets along the axes and the diagonals; a 10% random jitter of the lattice
removes them. A summed density with the SPH package's artificial conductivity
(``density_update="sum", conductivity=1``; Price 2008, which Spheral's SPH does not have)
removes both: the summed density the clumps (an integrated density does not see nodes that
crowd together), the conductivity the jets (it spreads the spike's entropy to the
neighbours of each hot node, so no lattice line keeps it). The price is a shock that leads
by about one h at low resolution. Measured with CubicSpline, one node per h, to the goal
time, with the monotone split of the compatible energy (``energy_weighting="monotone"``): nodes beyond
1.1 R moving faster than a tenth of the post-shock speed / largest density over the exact
peak / binned half-maximum radius over R --

=======================================  ===============  ===============  ===============
cylindrical                              n = 25           n = 40           n = 80
=======================================  ===============  ===============  ===============
integrate, conductivity 0 (the default)  18, 0.76, 1.021  43, 1.05, 1.016  108, 1.70, 1.029
the same, ``energy_weighting="dudt"``    --, --, 1.016    43, 3.38, 1.016  160, 9.62, --
rigorous_sum, conductivity 0             31, 0.86, 1.067  35, 1.13, 1.056  40, 1.42, 1.053
rigorous_sum, conductivity 1             14, 0.62, 1.068  0, 0.72, 1.050   0, 0.94, 1.022
sum, conductivity 1                      6, 0.60, 1.051   0, 0.68, 1.036   0, 0.90, 1.015
=======================================  ===============  ===============  ===============

Spheral's rate ("dudt") split gives a cold node half the work of a cooling pair whatever
the energies, which with the integrated density piles the diagonal's nodes into clumps
up to ten times the peak; the monotone split removes most of that, not the jets. With
``sum`` and conductivity 1 the density L1 behind the shock is 0.194, 0.220, 0.167 at
n = 25, 40, 80 (0.43 with the default at n = 40), nothing runs ahead from n = 40 on (4
nodes at n = 30, by the walls), and in 3D (n = 20, 30) the clumps go (0.44, 0.54 of the
peak) but 81 and 93 nodes by the walls still run ahead. The defaults stay Spheral's
choices for now: the scene's shock-position tests hold the integrated density's radius
to 3% at n = 25 and 50, which the summed density misses at n = 25. The options give the
jet-free blast (examples/sedov2d.py uses them).

Planar: the density is integrated with the continuity equation
(``density_update="integrate"``, one of Spheral's choices) where Spheral's scripts sum
it: with ``density_update="rigorous_sum"`` (each neighbour's mass spread with the
neighbour's h) the planar blast runs ahead while the two-node energy spike breaks up, and
the shock stays 8.8% ahead of the similarity solution at n = 50 (7.2% at n = 100),
against 0.4% (0.2%) with the integrated density. The summed density is not the one the
grad-h terms are derived for (each node's own h); summing with the node's own h instead
gives 1.9% (1.5%).

With ``integrator="SynchronousRK2"`` the planar shock runs ahead as the resolution grows
(+2.2% at n = 50, +3.9% at n = 200, against +0.4% and -0.2% with CheapSynchronousRK2):
the ideal H of the centre node alternates between two values (see
:mod:`spheral.physics.smoothing_scale`), and SynchronousRK2's two replacements per step
show its midpoint evaluations the larger one every time.
"""

import numpy as np

from ..analytic.sedov import Sedov as SedovSolution
from .base import Option, Problem, Scene, norms
from ._hydro_common import (INTEGRATORS, KERNELS, VISCOSITIES, as_bool, grid_norms,
                            lattice_sectors, make_integrator, make_kernel, make_viscosity,
                            radial_bins, reflecting, start_up)

__all__ = ["Sedov", "shock_radius", "blast_shape"]

_DIMS = {"planar": 1, "cylindrical": 2, "spherical": 3}
# nodes per unit length when the option is not given (the 3D octant at 50: 65k nodes and
# minutes; at 40 it takes 130 s)
_DEFAULT_N = {1: 50, 2: 50, 3: 30}
# per-geometry defaults of the options given as None (Spheral's Sedov scripts)
_DEFAULTS = {
    1: {"kernel": "NBSpline5", "n_per_h": 1.51, "cfl": 0.5, "Cl": None, "Cq": None},
    2: {"kernel": "CubicSpline", "n_per_h": 1.0, "cfl": 0.25, "Cl": 2.0, "Cq": 2.0},
    3: {"kernel": "CubicSpline", "n_per_h": 1.0, "cfl": 0.25, "Cl": 2.0, "Cq": 2.0},
}


def default_n_per_h(kernel_name, dim):
    """Nodes per h for ``kernel_name`` when the option is not given: the geometry's own
    choice for its default kernel, otherwise 1.51 for the B-splines and 4.01 for the
    Wendland kernels (whose support is one h), as the sod scene."""
    d = _DEFAULTS[dim]
    if kernel_name == d["kernel"]:
        return d["n_per_h"]
    return 4.01 if kernel_name.startswith("Wendland") else 1.51


def shock_radius(r, rho, rho0=1.0, bin_width=None):
    r"""Measured shock radius: the outer half-maximum of the density peak.

    The density profile (node values, or means over radial bins of ``bin_width``) is
    searched outward from its maximum :math:`\rho_{max}` for the first point below
    :math:`\rho_0 + (\rho_{max} - \rho_0)/2`; the radius is interpolated linearly between
    that point and the one before. For a jump smeared symmetrically by the kernel this is
    where the discontinuity sits.

    Parameters
    ----------
    r, rho : array_like, shape (n,)
        Node radii and densities.
    rho0 : float, optional
        Undisturbed density ahead of the shock.
    bin_width : float, optional
        Average the profile over radial bins of this width first (2D/3D, where nodes at
        one radius scatter).

    Returns
    -------
    float
        ``nan`` if the profile never falls to the half maximum outside its peak.
    """
    r = np.asarray(r, dtype=float)
    rho = np.asarray(rho, dtype=float)
    o = np.argsort(r)
    r, rho = r[o], rho[o]
    if bin_width is not None:
        r, rho = radial_bins(r, rho, bin_width)
    i = int(np.argmax(rho))
    half = rho0 + 0.5 * (rho[i] - rho0)
    below = np.flatnonzero(rho[i:] < half)
    if below.size == 0:
        return float("nan")
    k = i + int(below[0])
    r1, r2, d1, d2 = r[k - 1], r[k], rho[k - 1], rho[k]
    return float(r1 + (d1 - half) / (d1 - d2) * (r2 - r1))


def blast_shape(x, v, rho, t, exact, bin_width):
    r"""Shape measures of a multi-D blast against the similarity solution at time ``t``.

    Parameters
    ----------
    x, v : ndarray, shape (n, dim)
        Node positions and velocities (the quarter plane or octant, origin at the blast).
    rho : ndarray, shape (n,)
        Node densities.
    t : float
    exact : spheral.analytic.Sedov
    bin_width : float
        Radial bin width of the half-maximum radii (the lattice spacing).

    Returns
    -------
    dict
        ``"ahead"``: nodes beyond 1.1 R moving faster than a tenth of the post-shock speed
        (in cold gas nothing moves ahead of the shock); ``"max_density_ratio"``: the
        largest density over the exact post-shock peak; ``"sector_radii"``: the
        half-maximum shock radius (:func:`shock_radius`) of the nodes within 15 degrees of
        a coordinate axis and of those more than 30 degrees from every axis (the
        diagonals); ``"sector_spread"``: their difference over R.
    """
    x = np.asarray(x, dtype=float)
    r = np.linalg.norm(x, axis=1)
    R = exact.shock_radius(t)
    post = exact.sample(np.array([R * (1.0 - 1e-9)]), t)
    speed = np.linalg.norm(np.asarray(v, dtype=float), axis=1)
    ahead = int(np.count_nonzero((r > 1.1 * R) & (speed > 0.1 * post["v"][0])))
    radii = {name: shock_radius(r[sel], rho[sel], bin_width=bin_width)
             for name, sel in lattice_sectors(x).items()}
    return {"ahead": ahead, "max_density_ratio": float(np.max(rho) / post["rho"][0]),
            "sector_radii": radii,
            "sector_spread": abs(radii["axis"] - radii["diagonal"]) / R}


class Sedov(Scene):
    """Sedov-Taylor blast; ``geometry`` planar/cylindrical/spherical, ``n`` nodes per unit length."""

    name = "sedov"
    description = "Sedov-Taylor point blast (planar, cylindrical or spherical), gamma 1.4"
    options = (
        Option("geometry", "planar", str, "planar (1D), cylindrical (2D) or spherical (3D)",
               tuple(_DIMS)),
        Option("n", None, int, "nodes per unit length along each axis (default: 50 planar and "
               "cylindrical, 30 spherical)", low=2),
        Option("gamma", 1.4, float, "ratio of specific heats", low=1.0, strict_low=True),
        Option("E", 1.0, float, "blast energy of the whole (unmirrored) flow", low=0.0,
               strict_low=True),
        Option("goal_radius", 0.8, float, "stop when the exact shock reaches this radius",
               low=0.0, strict_low=True, high=1.0),
        Option("kernel", None, str, "interpolation kernel (default: NBSpline5 planar, "
               "CubicSpline otherwise)", KERNELS + (None,)),
        Option("n_per_h", None, float, "nodes per smoothing length (default 1.51 planar, 1 otherwise "
               "with the default kernel; 1.51 for another B-spline, 4.01 for a Wendland kernel)",
               low=0.0, strict_low=True),
        Option("integrator", "CheapSynchronousRK2", str, "time integrator", INTEGRATORS),
        Option("cfl", None, float, "Courant factor (default 0.5 planar, 0.25 otherwise)", low=0.0,
               strict_low=True),
        Option("viscosity", "LimitedMonaghanGingold", str, "artificial viscosity", VISCOSITIES),
        Option("Cl", None, float, "linear viscosity coefficient (default: kernel extent planar, 2 otherwise)",
               low=0.0),
        Option("Cq", None, float, "quadratic viscosity coefficient (default: extent^2/2 planar, 2 otherwise)",
               low=0.0),
        Option("spike_scale", 0.5, float, "width of the energy spike in units of h (0, or "
               "narrower than the nearest node: all the energy in the node nearest the origin)",
               low=0.0),
        Option("density_update", "integrate", str, "mass density update",
               ("rigorous_sum", "sum", "integrate")),
        Option("conductivity", 0.0, float, "artificial conductivity coefficient (Price 2008; "
               "1 with density_update=sum removes the multi-D lattice jets)", low=0.0),
        Option("compatible_energy", True, as_bool, "compatible energy update"),
        Option("energy_weighting", "predicted", str, "split of each pair's work in the "
               "compatible energy", ("monotone", "predicted", "dudt")),
        Option("h_relaxation", 1.0, float, "fraction of the ideal-H rule's change of h taken "
               "per replacement (0.8 stops the centre node's two-cycle under SynchronousRK2)",
               low=0.0, strict_low=True, high=1.0),
    )

    reflecting = staticmethod(reflecting)

    def build(self):
        import spheral as sph
        from ..eos import GammaLawGas
        from ..physics.hydro import SPH

        p = self.params
        dim = _DIMS[p["geometry"]]
        d = _DEFAULTS[dim]
        pick = {k: (d[k] if p[k] is None else p[k]) for k in d}
        n = int(_DEFAULT_N[dim] if p["n"] is None else p["n"])
        gamma = p["gamma"]
        kernel = make_kernel(pick["kernel"], dim)
        n_per_h = (default_n_per_h(pick["kernel"], dim) if p["n_per_h"] is None
                   else p["n_per_h"])
        dx = 1.0 / n
        axes = [(np.arange(n) + 0.5) * dx] * dim
        x = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
        if dim > 1:
            x = x[np.linalg.norm(x, axis=1) <= 1.0]
        nodes = sph.FluidNodeList("gas", n=x.shape[0], dim=dim, eos=GammaLawGas(gamma),
                                  n_per_h=n_per_h, kernel_extent=kernel.kernel_extent,
                                  h_min=1e-15, h_max=1.0, rho_min=1e-10)
        nodes.position.values[...] = x
        nodes.mass[:] = dx ** dim
        nodes.mass_density[:] = 1.0
        nodes.H.values[...] = np.eye(dim)[None] / (n_per_h * dx)
        # the part of the blast inside the simulated half line / quadrant / octant
        E_sim = p["E"] / 2.0 ** dim
        eta = np.linalg.norm(x, axis=1) / (n_per_h * dx)
        w = np.zeros_like(eta)
        if p["spike_scale"] > 0.0:
            with np.errstate(over="ignore"):
                arg = eta / p["spike_scale"]
            if np.all(np.isfinite(arg)):
                w = kernel.w(arg)
        if not w.sum() > 0.0:
            # a spike narrower than the nearest node: the energy goes into that node (its
            # images through the walls take the rest of the whole flow's blast)
            w = (eta <= eta.min()).astype(np.float64)
        nodes.specific_thermal_energy[:] = E_sim * w / (w.sum() * nodes.mass[:])
        db = sph.DataBase([nodes])
        Q = make_viscosity(p["viscosity"], kernel, pick["Cl"], pick["Cq"])
        hydro = SPH(db, kernel, Q=Q, cfl=pick["cfl"], compatible_energy=p["compatible_energy"],
                    density_update=p["density_update"], conductivity=p["conductivity"],
                    energy_weighting=p["energy_weighting"], h_relaxation=p["h_relaxation"])
        walls = [self.reflecting(tuple(0.0 for _ in range(dim)), tuple(np.eye(dim)[k]))
                 for k in range(dim)]
        for wall in walls:
            hydro.append_boundary(wall)
        start_up(db, hydro, walls)
        integ = make_integrator(p["integrator"], db, [hydro], dt_min=1e-8, dt_max=0.1,
                                last_dt=1e-8)
        exact = SedovSolution(dim, gamma=gamma, E=p["E"], rho0=1.0)
        goal_time = float(np.sqrt(exact.alpha * p["goal_radius"] ** (dim + 2) / p["E"]))

        def profiles(db, t):
            xs = nodes.position.values
            rr = np.linalg.norm(xs, axis=1)
            vr = np.einsum("ka,ka->k", nodes.velocity.values, xs) / np.maximum(rr, 1e-300)
            ex = exact.sample(rr, t)
            return {"x": rr, "mass density": (nodes.mass_density[:], ex["rho"]),
                    "radial velocity": (vr, ex["v"]),
                    "pressure": (hydro.pressure(nodes).values.copy(), ex["p"])}

        def errors(db, t):
            prof = profiles(db, t)
            rr = prof["x"]
            r_max = 0.95 * exact.shock_radius(t)
            return {k: grid_norms(rr, *v, rmin=0.0, rmax=r_max) if dim == 1
                    else norms(*(np.asarray(a)[rr <= r_max] for a in v))
                    for k, v in prof.items() if k != "x"}

        return Problem(db=db, integrator=integ, goal_time=goal_time, errors=errors,
                       profiles=profiles,
                       info={"dim": dim, "n": n, "n_nodes": int(x.shape[0]),
                             "geometry": p["geometry"],
                             "shock_radius": p["goal_radius"], "alpha": exact.alpha,
                             "kernel": pick["kernel"], "n_per_h": n_per_h,
                             "density_update": p["density_update"],
                             "conductivity": p["conductivity"]})
