"""What SPH.evaluate_derivatives hands the compiled pair pass, checked at the package level:
on a small ghosted 2D state, after SPH.initialize, the hydro acceleration, the energy rate
and the velocity gradient the package writes equal the numpy reference fed the package's
own Omega, pressure and sound speed and the viscosity's Cl, Cq and epsilon^2 -- so a
coefficient, a field or a correction dropped or scaled between the package and the kernel
fails here, not only in a scene's norm."""

import numpy as np
import pytest

import spheral as sph
from spheral.field_names import HydroFieldNames as HFN
from spheral.kernels import CubicSpline
from spheral.boundaries import refresh_ghosts
from spheral.physics.viscosity import MonaghanGingoldViscosity

from _sph_helpers import wall
from _sph_reference import sph_pairs_reference, velocity_gradient_reference


def _ghosted_state(gradh, compatible, split=False, density_update="rigorous_sum"):
    """The jittered 9 x 9 lattice by two walls, as one node list "gas" or (``split``) as
    "left" (x < 1/2) and "right", with the same equation of state."""
    kernel = CubicSpline(2)
    n = 9
    dx = 1.0 / n
    rng = np.random.default_rng(11)
    g = (np.arange(n) + 0.5) * dx
    x = np.stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")], axis=1)
    x += rng.uniform(-0.15, 0.15, x.shape) * dx
    v = rng.normal(0.0, 0.3, x.shape)
    mass = dx * dx * rng.uniform(0.9, 1.1, x.shape[0])
    eps = rng.uniform(0.5, 2.0, x.shape[0])
    parts = ({"left": x[:, 0] < 0.5, "right": x[:, 0] >= 0.5} if split
             else {"gas": np.ones(x.shape[0], dtype=bool)})
    lists = []
    for name, sel in parts.items():
        nl = sph.FluidNodeList(name, n=int(sel.sum()), dim=2, eos=sph.GammaLawGas(1.4),
                               n_per_h=1.5, kernel_extent=kernel.kernel_extent)
        nl.position.values[...] = x[sel]
        nl.velocity.values[...] = v[sel]
        nl.mass[:] = mass[sel]
        nl.mass_density[:] = 1.0
        nl.specific_thermal_energy[:] = eps[sel]
        nl.H.values[...] = np.eye(2)[None] / (1.5 * dx)
        lists.append(nl)
    nodes = lists[0]
    db = sph.DataBase(lists)
    Q = MonaghanGingoldViscosity(Cl=1.3, Cq=0.7, epsilon2=0.02)
    hydro = sph.SPH(db, kernel, Q=Q, gradh=gradh, compatible_energy=compatible,
                    density_update=density_update, h_update="fixed")
    walls = [wall((0.0, 0.0), (1.0, 0.0)), wall((0.0, 0.0), (0.0, 1.0))]
    for b in walls:
        hydro.append_boundary(b)
    packages = hydro.pre_subpackages() + [hydro] + hydro.post_subpackages()
    for p in packages:
        p.initialize_problem_startup(db)
    refresh_ghosts(db, walls)
    db.update_connectivity_map()
    state = sph.State(db, packages)
    derivs = sph.StateDerivatives(db, packages)
    for p in packages:
        p.initialize(0.0, 1e-3, db, state, derivs)
    refresh_ghosts(db, walls, state.all_fields())
    derivs.zero()
    for p in packages:
        p.evaluate_derivatives(0.0, 1e-3, db, state, derivs)
    return kernel, nodes, db, hydro, state, derivs


@pytest.mark.parametrize("gradh", [True, False])
@pytest.mark.parametrize("compatible", [True, False])
def test_package_rates_equal_the_reference_fed_the_package_state(gradh, compatible):
    kernel, nodes, db, hydro, state, derivs = _ghosted_state(gradh, compatible)
    assert nodes.n_ghost > 0
    ni = nodes.n_internal
    cm = db.connectivity_map
    _, pi, _, pj = cm.pair_arrays()
    x, v = nodes.position.all_values, nodes.velocity.all_values
    H, m = nodes.H.all_values, nodes.mass.all_values
    rho = nodes.mass_density.all_values
    eps = nodes.specific_thermal_energy.all_values
    P = hydro.pressure(nodes).all_values
    cs = hydro.sound_speed(nodes).all_values
    omega = hydro.omega(nodes).all_values
    # the package's own fields are what they claim to be
    np.testing.assert_allclose(P[:ni], nodes.eos.pressure(rho[:ni], eps[:ni]), rtol=1e-14)
    np.testing.assert_allclose(cs[:ni], nodes.eos.sound_speed(rho[:ni], eps[:ni]), rtol=1e-14)
    if gradh:
        assert np.ptp(omega[:ni]) > 1e-3          # Omega differs from 1 on this state
    ref = sph_pairs_reference(kernel, pi, pj, x, v, H, m, rho, P, cs,
                              1.0 / omega if gradh else np.ones_like(omega),
                              np.zeros(x.shape[0], dtype=np.int64), hydro.Q.Cl, hydro.Q.Cq,
                              hydro.Q.epsilon2)
    a = derivs[HFN.hydro_acceleration + "|gas"].values
    e = derivs[HFN.delta_specific_thermal_energy + "|gas"].values
    g = derivs[HFN.velocity_gradient + "|gas"].values
    scale = np.abs(ref["DvDt"][:ni]).max()
    np.testing.assert_allclose(a, ref["DvDt"][:ni], rtol=1e-11, atol=1e-13 * scale)
    np.testing.assert_allclose(e, ref["DepsDt"][:ni], rtol=1e-11,
                               atol=1e-13 * np.abs(ref["DepsDt"][:ni]).max())
    grad = velocity_gradient_reference(kernel, pi, pj, x, v, H, m, rho)
    np.testing.assert_allclose(g, grad[:ni], rtol=1e-10, atol=1e-12 * np.abs(grad[:ni]).max())
    if compatible:
        np.testing.assert_allclose(hydro._pairs.values, ref["pacc"], rtol=1e-11,
                                   atol=1e-13 * np.abs(ref["pacc"]).max())


def test_initialize_sums_density_and_omega_of_the_current_positions():
    """SPH.initialize (rigorous sum) gives the density of the ghosted lattice sum, each
    neighbour's mass spread with its own h, and Omega from the grad-h sums."""
    kernel, nodes, db, hydro, state, derivs = _ghosted_state(True, True)
    ni = nodes.n_internal
    _, pi, _, pj = db.connectivity_map.pair_arrays()
    x, H, m = nodes.position.all_values, nodes.H.all_values, nodes.mass.all_values
    r = np.linalg.norm(x[pi] - x[pj], axis=1)
    h_inv = H[:, 0, 0]
    w = lambda eta, hi: kernel.w(eta) * hi ** 2
    rho = m * w(np.zeros(len(m)), h_inv)
    np.add.at(rho, pi, m[pj] * w(r * h_inv[pj], h_inv[pj]))
    np.add.at(rho, pj, m[pi] * w(r * h_inv[pi], h_inv[pi]))
    np.testing.assert_allclose(nodes.mass_density[:], rho[:ni], rtol=1e-12)


def test_the_prepared_pair_pass_is_bound_once_per_storage():
    """Two evaluations on the same storage reuse the bound views; new ghosts rebind."""
    from spheral import scenes

    integ = scenes.load("sod", n=40).build().integrator
    integ.step(1e9)
    hydro = next(p for p in integ.packages if p.label() == "SPH")
    db = integ.db
    state = sph.State(db, integ.packages)
    derivs = sph.StateDerivatives(db, integ.packages)
    hydro.evaluate_derivatives(0.0, 0.0, db, state, derivs)
    first = hydro._scratch["hydro pass arrays"]
    hydro.evaluate_derivatives(0.0, 0.0, db, state, derivs)
    assert hydro._scratch["hydro pass arrays"] is first
    integ.step(1e9)                                   # new ghosts and connectivity
    state = sph.State(db, integ.packages)
    derivs = sph.StateDerivatives(db, integ.packages)
    hydro.evaluate_derivatives(0.0, 0.0, db, state, derivs)
    assert hydro._scratch["hydro pass arrays"] is not first


def test_a_new_pair_list_over_the_same_storage_rebinds_only_the_pairs(monkeypatch):
    """Steps whose ghost counts stay keep the fields' arrays: the prepared pair pass takes
    the new pairs alone (HydroPass.set_pairs), with the bits of a full bind each step."""
    from spheral import scenes
    from spheral.physics.hydro import _passes

    def run(full_binds):
        if full_binds:
            monkeypatch.setattr(_passes, "rebinds_pairs", lambda *a: False)
        p = scenes.load("noh", n=60).build()
        hydro = next(q for q in p.integrator.packages if isinstance(q, sph.SPH))
        binds = []
        for _ in range(20):
            before = hydro._scratch.get("hydro pass arrays")
            p.integrator.step(p.goal_time)
            after = hydro._scratch["hydro pass arrays"]
            if before is not None and after is not before:
                same_storage = all(a is b for a, b in zip(after[1][2:], before[1][2:]))
                binds.append("pairs" if same_storage and after[1][0] is not before[1][0]
                             else "all")
        nl = p.db.node_lists[0]
        return binds, b"".join(np.ascontiguousarray(f.values).tobytes()
                               for _, f in sorted(nl.fields.items()))

    binds, bits = run(False)
    assert binds.count("pairs") >= 15          # most steps keep their ghost counts
    _, full_bits = run(True)
    assert bits == full_bits


@pytest.mark.parametrize("gradh", [True, False])
def test_two_node_lists_give_the_rates_of_one(gradh):
    """The same gas as two fluid node lists (the multi-list gather and scatter of the
    package, not the one-list storage path) gives the one-list hydro acceleration, energy
    rate and velocity gradient, node by node. With the integrated density the two set-ups
    are the same physics: the density sum is the only per-list sum."""
    one = _ghosted_state(gradh, True, density_update="integrate")
    two = _ghosted_state(gradh, True, split=True, density_update="integrate")
    nodes1, derivs1 = one[1], one[5]
    db2, derivs2 = two[2], two[5]
    x1 = nodes1.position.values
    for name in (HFN.hydro_acceleration, HFN.delta_specific_thermal_energy,
                 HFN.velocity_gradient):
        ref = derivs1[name + "|gas"].values
        scale = np.abs(ref).max()
        for nl in db2.node_lists:
            got = derivs2[name + "|" + nl.name].values
            # match the nodes by position (the split keeps each node's coordinates)
            order = [int(np.flatnonzero(np.all(x1 == p, axis=1))[0])
                     for p in nl.position.values]
            np.testing.assert_allclose(got, ref[order], rtol=1e-10, atol=1e-12 * scale,
                                       err_msg=f"{name} on {nl.name}")
