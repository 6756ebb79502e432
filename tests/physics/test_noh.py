"""Noh implosion: planar 1D accuracy against the exact solution and Spheral's own SPH
reference norms, energy conservation under every explicit integrator, 2D/3D at small N."""

import functools

import numpy as np
import pytest

from spheral.scenes.noh import Noh, noh_post_shock

from _sph_helpers import explicit_integrators, run, scene

SECOND_ORDER = explicit_integrators(min_order=2)

# Spheral's tests/functional/Hydro/Noh/Noh-planar-1d.py, LnormRef["SPH"]: (L1, L2, Linf)
# of mass density, pressure, velocity, specific thermal energy and h over 0.05 <= x <= 0.35
SPHERAL_SPH_NORMS = {
    "rho": (0.05376370586899846, 0.01472935554844709, 1.6558627223391338),
    "P": (0.018082144742236444, 0.005431965024057943, 0.6289446614721329),
    "v": (0.024463871274705278, 0.008419536302504558, 0.8561295316236415),
    "eps": (0.010557215425476638, 0.0033659949510588386, 0.355220540682649),
    "h": (0.00043625606815746957, 0.00012010712699702793, 0.008480811209733824),
}


def _energy(nodes):
    m, v, e = nodes.mass[:], nodes.velocity.values, nodes.specific_thermal_energy[:]
    return float(np.sum(m * (0.5 * np.sum(v * v, axis=1) + e)))


def gridpnorms(x, error, rmin, rmax):
    """(L1, L2, Linf) exactly as Spheral's Pnorm.gridpnorm (src/SimulationControl/Pnorm.py).

    Cell weights are the midpoint spans clipped to [rmin, rmax]; Spheral's L2 is
    ``|w e|_2 / sqrt(sum w)`` (weights squared inside the norm), Linf the largest error of
    the nodes inside the range.
    """
    o = np.argsort(x)
    xs, e = x[o], np.abs(error[o])
    mid = 0.5 * (xs[1:] + xs[:-1])
    w = (np.clip(np.concatenate([mid, [xs[-1]]]), rmin, rmax)
         - np.clip(np.concatenate([[xs[0]], mid]), rmin, rmax))
    inside = (xs >= rmin) & (xs <= rmax)
    return (np.sum(w * e) / w.sum(), np.sqrt(np.sum((w * e) ** 2)) / np.sqrt(w.sum()),
            e[inside].max())


@functools.lru_cache(maxsize=None)
def planar(integrator, energy_weighting="monotone"):
    """Run the planar Noh scene (Spheral's setup) once per integrator; keep the numbers."""
    problem = scene(Noh, geometry="planar", n=100, integrator=integrator,
                    energy_weighting=energy_weighting).build()
    nodes = problem.db.node_lists[0]
    hydro = next(p for p in problem.integrator.packages if p.label() == "SPH")
    E0 = _energy(nodes)
    run(problem)
    t = problem.goal_time
    x = nodes.position[:, 0].copy()
    rho = nodes.mass_density[:].copy()
    shocked = x < t / 3.0
    exact = {"rho": np.where(shocked, 4.0, 1.0), "v": np.where(shocked, 0.0, -1.0),
             "eps": np.where(shocked, 0.5, 0.0)}
    exact["P"] = (5.0 / 3.0 - 1.0) * exact["rho"] * exact["eps"]
    exact["h"] = nodes.n_per_h * 0.01 / exact["rho"]   # h0 rho0/rho (planar)
    values = {"rho": rho, "v": nodes.velocity[:, 0], "eps": nodes.specific_thermal_energy[:],
              "P": hydro.pressure(nodes).values, "h": 1.0 / nodes.H.values[:, 0, 0]}
    norms = {k: gridpnorms(x, values[k] - exact[k], 0.05, 0.35) for k in values}
    wall = x < 0.05
    return {"L1": problem.errors(problem.db, t)["mass density"]["L1"],
            "wall_error": float(np.sum(nodes.mass[:][wall]
                                       * np.abs(nodes.specific_thermal_energy[:][wall] - 0.5))),
            "energy_drift": _energy(nodes) / E0 - 1.0, "x": x, "rho": rho, "norms": norms,
            "thermal": float(np.sum(nodes.mass[:] * nodes.specific_thermal_energy[:]))}


@pytest.mark.parametrize("integrator", explicit_integrators())
def test_noh_planar_energy_conserved(integrator):
    """Total energy exact, and the share of it the forces turned into heat: at t = 0.6 the
    gas that started within 0.8 of the wall is shocked to eps = 1/2, thermal energy 0.4 of
    the 0.5 (measured 1.0105-1.0115 times that under every integrator)."""
    run_ = planar(integrator)
    assert abs(run_["energy_drift"]) < 1e-12
    assert abs(run_["thermal"] / 0.4 - 1.0) < 0.03


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_noh_planar_l1(integrator):
    """L1 of the density over 0.05 <= x <= 0.35 at most 0.06 (Spheral's SPH: 0.0538)."""
    assert planar(integrator)["L1"] <= 0.06


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_noh_planar_shocked_plateau(integrator):
    """Behind the shock the density is 4 to 2%, away from the wall-heating layer."""
    run_ = planar(integrator)
    sel = (run_["x"] > 0.05) & (run_["x"] < 0.15)
    assert np.all(np.abs(run_["rho"][sel] / 4.0 - 1.0) < 0.02)


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_noh_planar_reproduces_spheral_reference(integrator):
    """With Spheral's energy split ("dudt") the setup is Spheral's: its 15 SPH reference
    norms agree to 5% under every second-order integrator (worst measured: 3.0%
    CheapSynchronousRK2, 3.3% PredictorCorrector, 2.9% SynchronousRK2, 2.1%
    SynchronousRK4, 3.5% Verlet)."""
    norms = planar(integrator, "dudt")["norms"]
    for field, ref in SPHERAL_SPH_NORMS.items():
        for ours, theirs in zip(norms[field], ref):
            assert abs(ours / theirs - 1.0) < 0.05, (field, ours, theirs)


@pytest.mark.parametrize("weighting", ["predicted", "monotone"])
@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_noh_planar_monotone_split_against_spheral(integrator, weighting):
    """The monotone energy split (the default, weighed by the predicted energies, and by
    the beginning ones) against Spheral's norms. Density, velocity and h
    at most 5% above (measured: density L1 0.95-0.98 of Spheral's, velocity 1.02-1.04, h
    <= 1.014); the shock's heating reaches one more node ahead of the front, so the
    thermal energy and pressure norms are up to 25% above (measured L1 1.19-1.21 and
    1.15-1.17)."""
    norms = planar(integrator, energy_weighting=weighting)["norms"]
    for field, ref in SPHERAL_SPH_NORMS.items():
        bound = 1.25 if field in ("eps", "P") else 1.05
        for ours, theirs in zip(norms[field], ref):
            assert ours < bound * theirs, (field, ours, theirs)


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_noh_planar_density_error_at_most_spherals(integrator):
    """Spheral's planar set-up (100 nodes, t = 0.6): the density L1 of the default scheme is
    at most Spheral's own SPH reference, 0.0538 (measured 0.0511-0.0514)."""
    assert planar(integrator)["norms"]["rho"][0] <= SPHERAL_SPH_NORMS["rho"][0]


@pytest.mark.xfail(strict=True, reason="the density L1 of planar Noh is 0.0511 against the "
                   "0.050 asked for: neither the energy split, the Courant factor, the "
                   "integrator nor an artificial conductivity gets below 0.0507")
def test_noh_planar_density_error_below_target():
    assert planar("CheapSynchronousRK2")["norms"]["rho"][0] < 0.050


def test_noh_planar_monotone_split_halves_the_wall_heating():
    """The thermal-energy error of the wall-heating layer (x < 0.05, where eps should be
    1/2): the monotone split's is 0.52 of the rate split's (CheapSynchronousRK2)."""
    def error(weighting):
        return planar("CheapSynchronousRK2", weighting)["wall_error"]
    assert error("monotone") < 0.7 * error("dudt")


@pytest.mark.parametrize("integrator", explicit_integrators())
@pytest.mark.parametrize("geometry,n", [("cylindrical", 20), ("spherical", 8)])
def test_noh_multid_energy(geometry, n, integrator):
    """Quarter plane / octant with two / three walls (ghosts of ghosts at the corners):
    energy exact, and the heat the forces made within a band around its value at these
    tiny sizes (the exact heat is that of the gas inside 4t/3, at eps = 1/2; measured 1.329-
    1.360 times it in 2D, 2.26-2.56 in 3D, where a few nodes across the shocked core and the
    wall heating dominate; Spheral's rate split of the energy gives 1.347-1.368 and
    2.12-2.41)."""
    problem = scene(Noh, geometry=geometry, n=n, goal_time=0.2, integrator=integrator).build()
    nodes = problem.db.node_lists[0]
    E0 = _energy(nodes)
    run(problem)
    assert abs(_energy(nodes) / E0 - 1.0) < 1e-10
    thermal = float(np.sum(nodes.mass[:] * nodes.specific_thermal_energy[:]))
    r0 = 4.0 * 0.2 / 3.0
    exact = 0.5 * (np.pi / 4 * r0 ** 2 if geometry == "cylindrical" else np.pi / 6 * r0 ** 3)
    lo, hi = (1.30, 1.42) if geometry == "cylindrical" else (2.15, 2.7)
    assert lo < thermal / exact < hi


def test_noh_spherical_walls_keep_lattice_density():
    """The octant's three walls (and the ghosts of ghosts at the edges and the corner) give
    the summed density of the full lattice: nodes whose kernel reaches one, two or three
    walls sum to the density of the bulk, 1 to 1e-3 (moving the third wall away drops
    them to 0.74)."""
    n = 16
    problem = scene(Noh, geometry="spherical", n=n).build()
    nodes = problem.db.node_lists[0]
    hydro = next(p for p in problem.integrator.packages if p.label() == "SPH")
    nodes.mass_density[:] = 0.0
    hydro.update_density_and_omega(problem.db)
    x = nodes.position.values
    h = 1.0 / nodes.H.values[:, 0, 0]
    support = hydro.kernel.kernel_extent * h
    away_from_surface = np.linalg.norm(x, axis=1) < 1.0 - support.max()
    walls_reached = np.sum(x < support[:, None], axis=1)
    rho = nodes.mass_density[:]
    for k in range(4):
        sel = away_from_surface & (walls_reached == k)
        assert sel.sum() > 0, k
        assert np.all(np.abs(rho[sel] - 1.0) < 1e-3), (k, rho[sel].min(), rho[sel].max())


def _one_step(walls, compatible_energy, n=8):
    """Octant (walls) or whole ball after one step: the octant's nodes, sorted, with their
    specific thermal energy and density (the ball's nodes in the positive octant)."""
    problem = scene(Noh, geometry="spherical", n=n, walls=walls,
                    compatible_energy=compatible_energy).build()
    nodes = problem.db.node_lists[0]
    problem.integrator.step(1.0)
    x = nodes.position.values
    sel = np.all(x > 0.0, axis=1)
    order = np.lexsort(x[sel].T)
    return (x[sel][order], nodes.specific_thermal_energy[sel][order],
            nodes.mass_density[sel][order])


@pytest.mark.parametrize("compatible_energy", [False, True])
def test_noh_octant_matches_whole_ball(compatible_energy):
    """Three reflecting walls are exact mirrors: after one step the octant's nodes have
    the positions, densities and specific thermal energies of the same nodes of the whole
    ball (n = 8, every node within a kernel support of some wall)."""
    xo, eo, ro = _one_step(True, compatible_energy)
    xb, eb, rb = _one_step(False, compatible_energy)
    assert xo.shape == xb.shape
    assert np.max(np.abs(xo - xb)) < 1e-12
    assert np.max(np.abs(ro / rb - 1.0)) < 1e-12
    assert eb.max() > 0.0
    assert np.max(np.abs(eo - eb)) < 1e-12 * eb.max()


@functools.lru_cache(maxsize=None)
def _post_shock(geometry, n, t=0.6):
    """Run the scene to ``t``; energy drift and means over 0.4 r_s < r < 0.8 r_s."""
    problem = scene(Noh, geometry=geometry, n=n, goal_time=t).build()
    nodes = problem.db.node_lists[0]
    E0 = _energy(nodes)
    run(problem)
    out = noh_post_shock(nodes, t)
    return {"drift": _energy(nodes) / E0 - 1.0, **out}


def _post_shock_density(geometry, n, t=0.6):
    out = _post_shock(geometry, n, t)
    return out["drift"], out["rho"]


def test_noh_cylindrical_post_shock_density():
    """Shocked density 16 to 10% between 0.4 and 0.8 of the shock radius (n = 40)."""
    drift, rho = _post_shock_density("cylindrical", 40)
    print("cylindrical n=40 post-shock density", rho)
    assert abs(drift) < 1e-10
    assert abs(rho / 16.0 - 1.0) < 0.10


# 3D post-shock density, mean over 0.4 r_s < r < 0.8 r_s at t = 0.6 (octant, default scene:
# quintic B-spline, n_per_h 1.35, limited Monaghan-Gingold Cl 3 Cq 4.5), exact 64. With
# Spheral's rate split of the compatible energy, from
# python benchmarks/bench_noh.py --n 12 16 24 32 48 64 80:
#   n       12      16      24      32      48      64      80
#   rho     33.35   37.49   45.46   50.25   54.74   57.03   58.38
#   error   -47.9%  -41.4%  -29.0%  -21.5%  -14.5%  -10.9%  -8.8%
#   n (64 - rho)    368     424     445     440     444     446     450
#   eps     0.587   0.617   0.570   0.542   0.526   0.518   0.514   (exact 0.5; |vr| < 0.03)
# With the monotone split: rho 36.61, 41.67, 48.02 (-42.8%, -34.9%, -25.0%) and
# eps 0.600, 0.573, 0.544 at n = 12, 16, 24.
# The shock (radial velocity -1/2) leads r_s = 0.2 by 0.83-0.92 initial lattice spacings at
# every n -- a lead it takes while it forms at the walls (0.37 spacings at t = 0.05, 0.7 at
# t = 0.1, then constant; n = 16) -- so it meets upstream gas that is less compressed than
# the exact (1 + t/r)^2, and the deficit falls as 1/n: 10% is first met at n = 80. The 2D
# run has the same lead and half the deficit (-15.2%, -7.8%, -3.6% at n = 20, 40, 80;
# -18.9%, -8.7%, -4.0% with the rate split). The whole ball gives the octant's value
# (n = 12), and Spheral's 3D setting of 2.01 nodes per h is further off (-40.7% at n = 24,
# rate split).


@pytest.mark.slow
def test_noh_spherical_post_shock_density():
    """Shocked density between 0.4 and 0.8 of the shock radius at n = 24: a regression band
    around the measured 48.02 (exact 64; 45.46 with Spheral's rate split of the energy;
    SPH's 3D deficit closes at first order in the lattice spacing, -25% here, see the table
    above, so there is no accuracy target at this resolution). Energy conserved."""
    drift, rho = _post_shock_density("spherical", 24)
    print("spherical n=24 post-shock density", rho)
    assert abs(drift) < 1e-10
    assert 47.5 < rho < 48.5


@pytest.mark.slow
def test_noh_spherical_post_shock_converges():
    """The 3D post-shock state converges: the density deficit shrinks with n at least as
    n^-1/2 (measured: about n^-1 from 16 to 24), behind the shock the gas is at rest and
    carries the exact specific thermal energy 1/2 to 25% (the viscosity does not
    over-heat the plateau; wall heating stays near the origin)."""
    runs = {n: _post_shock("spherical", n) for n in (12, 16, 24)}
    deficit = {n: 64.0 - out["rho"] for n, out in runs.items()}
    print({n: (round(out["rho"], 2), round(out["eps"], 3), round(out["vr"], 3))
           for n, out in runs.items()})
    assert deficit[12] > deficit[16] > deficit[24] > 0.0
    assert deficit[24] <= deficit[12] * (12.0 / 24.0) ** 0.5
    for out in runs.values():
        assert abs(out["drift"]) < 1e-10
        assert abs(out["vr"]) < 0.05
        assert abs(out["eps"] / 0.5 - 1.0) < 0.25
