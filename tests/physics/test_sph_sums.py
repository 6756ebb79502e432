"""Pair sums outside the compiled loop: the ideal-H zeroth moment, Spheral's rigorous sum
density, the viscosity's start-up velocity gradient and the image-pair energy split,
each against a plain O(N^2) numpy reference or an exact property."""

import numpy as np
import pytest

import spheral as sph
from spheral.kernels import CubicSpline, NBSpline, WendlandC4
from spheral.physics.smoothing_scale import (_MomentTable, ideal_h, iterate_ideal_h,
                                             moment_from_n_per_h, pair_etas, zeroth_moment)
from spheral.physics.viscosity import LimitedMonaghanGingoldViscosity

from _sph_helpers import HAVE_BOUNDARIES


def _lattice_nodes(n, dim, n_per_h, kernel, seed=None, jitter=0.0):
    dx = 1.0 / n
    axes = [(np.arange(n) + 0.5) * dx] * dim
    x = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    if jitter:
        x = x + np.random.default_rng(seed).uniform(-jitter, jitter, x.shape) * dx
    nodes = sph.FluidNodeList("gas", n=x.shape[0], dim=dim, eos=sph.GammaLawGas(5.0 / 3.0),
                              n_per_h=n_per_h, kernel_extent=kernel.kernel_extent)
    nodes.position.values[...] = x
    nodes.mass[:] = dx ** dim
    nodes.mass_density[:] = 1.0
    nodes.H.values[...] = np.eye(dim)[None] / (n_per_h * dx)
    return nodes, sph.DataBase([nodes])


def _brute(x, H, ext):
    """All pairs (i < j) within reach of either node, and their eta_i, eta_j."""
    r = x[:, None, :] - x[None, :, :]
    ei = np.linalg.norm(np.einsum("iab,ijb->ija", H, r), axis=2)
    ej = np.linalg.norm(np.einsum("jab,ijb->ija", H, r), axis=2)
    i, j = np.nonzero(np.triu((ei <= ext) | (ej <= ext), 1))
    return i, j, ei[i, j], ej[i, j]


def test_moment_of_a_uniform_1d_lattice():
    """In 1D the round-shell relation is the lattice sum itself."""
    W = NBSpline(5, 1)
    for n_per_h in (1.35, 1.51, 2.0):
        k = np.arange(1, 20)
        direct = 2.0 * np.sum(np.abs(W.grad_w(k / n_per_h)))
        assert moment_from_n_per_h(W, n_per_h) == pytest.approx(direct, rel=1e-14)


@pytest.mark.parametrize("dim,kernel", [(1, NBSpline(5, 1)), (2, CubicSpline(2)), (3, WendlandC4(3))])
def test_zeroth_moment_against_brute_force(dim, kernel):
    nodes, db = _lattice_nodes({1: 30, 2: 8, 3: 5}[dim], dim, 1.4, kernel, seed=3, jitter=0.2)
    H = nodes.H.values
    H[:] = H * np.random.default_rng(4).uniform(0.8, 1.25, H.shape[0])[:, None, None]
    db.update_connectivity_map()
    lay, psi = zeroth_moment(db, kernel)
    i, j, ei, ej = _brute(nodes.position.values, H, kernel.kernel_extent)
    ref = (np.bincount(i, weights=np.abs(kernel.grad_w(ei)), minlength=nodes.n_internal)
           + np.bincount(j, weights=np.abs(kernel.grad_w(ej)), minlength=nodes.n_internal))
    np.testing.assert_allclose(psi[:nodes.n_internal], ref, rtol=1e-12, atol=1e-14)


def test_pair_etas_fast_path_matches_tensor_path():
    rng = np.random.default_rng(7)
    x = rng.uniform(size=(40, 3))
    h = rng.uniform(0.1, 0.3, 40)
    H = np.eye(3)[None] / h[:, None, None]
    pi, pj = np.triu_indices(40, 1)
    fast = pair_etas(x, H, pi, pj)
    r = x[pi] - x[pj]
    assert np.allclose(fast[0], np.linalg.norm(r, axis=1) / h[pi], rtol=1e-14)
    H2 = H.copy()
    H2[:, 0, 1] = H2[:, 1, 0] = 0.3 / h   # anisotropic: the tensor path
    slow = pair_etas(x, H2, pi, pj)
    ref = np.linalg.norm(np.einsum("kab,kb->ka", H2[pj], r), axis=1)
    np.testing.assert_allclose(slow[1], ref, rtol=1e-14)


def test_isolated_node_grows_h():
    """No neighbour: Spheral's n = n_target/2, so s = 2 and h grows by 1 - a + 2a = 1.45."""
    W = NBSpline(5, 1)
    H = np.full((1, 1, 1), 10.0)
    H1 = ideal_h(H, np.zeros(1), 1.35, 1e-6, 1e6, _MomentTable(W))
    assert 1.0 / H1[0, 0, 0] == pytest.approx(1.45 / 10.0, rel=1e-14)


@pytest.mark.skipif(not HAVE_BOUNDARIES, reason="needs spheral.boundaries.PeriodicBoundary")
def test_ideal_h_recovers_n_per_h_on_a_periodic_lattice():
    from spheral.boundaries import PeriodicBoundary

    W = NBSpline(5, 1)
    nodes, db = _lattice_nodes(40, 1, 1.35, W)
    nodes.H.values[...] *= 1.7           # start far from the answer
    box = PeriodicBoundary((0.0,), (1.0,), (1.0,), (-1.0,))
    iterate_ideal_h(db, W, [box], tol=1e-12, max_iterations=200)
    np.testing.assert_allclose(1.0 / nodes.H.values[:, 0, 0], 1.35 / 40, rtol=1e-6)


def test_rigorous_sum_density_against_brute_force():
    """rho_i = m_i W(0, h_i) + sum_j m_j W(|H_j x_ij|) det H_j: the neighbour's h, own list only."""
    from spheral.physics.hydro import SPH

    W = CubicSpline(2)
    rng = np.random.default_rng(5)
    lists = []
    for name, shift in (("a", 0.0), ("b", 0.5)):
        nl = sph.FluidNodeList(name, n=25, dim=2, eos=sph.GammaLawGas(5.0 / 3.0), n_per_h=1.5,
                               kernel_extent=W.kernel_extent)
        nl.position.values[...] = rng.uniform(0.0, 0.5, (25, 2)) + [shift, 0.0]
        nl.mass[:] = rng.uniform(0.5, 1.5, 25) / 100
        nl.mass_density[:] = 1.0
        nl.H.values[...] = np.eye(2)[None] / rng.uniform(0.06, 0.14, 25)[:, None, None]
        lists.append(nl)
    db = sph.DataBase(lists)
    db.update_connectivity_map()
    SPH(db, W).update_density_and_omega(db)
    x = np.concatenate([nl.position.values for nl in lists])
    H = np.concatenate([nl.H.values for nl in lists])
    m = np.concatenate([nl.mass[:] for nl in lists])
    lid = np.repeat([0, 1], 25)
    det = np.linalg.det(H)
    eta_j = np.linalg.norm(np.einsum("jab,ijb->ija", H, x[:, None, :] - x[None, :, :]), axis=2)
    Wj = W.w(eta_j) * det[None, :] * (lid[:, None] == lid[None, :])
    ref = (Wj * m[None, :]).sum(axis=1)   # the j = i term is the self term m_i W(0) det H_i
    got = np.concatenate([nl.mass_density[:] for nl in lists])
    np.testing.assert_allclose(got, ref, rtol=1e-12)


@pytest.mark.parametrize("dim", [1, 2])
def test_viscosity_startup_gradient_is_exact_for_linear_flow(dim):
    """The corrected SPH gradient reproduces v = G x exactly (interior nodes)."""
    W = CubicSpline(dim)
    nodes, db = _lattice_nodes({1: 30, 2: 12}[dim], dim, 1.5, W, seed=8, jitter=0.1)
    G = np.array([[-1.3]]) if dim == 1 else np.array([[-1.0, 0.4], [0.2, 0.7]])
    nodes.velocity.values[...] = nodes.position.values @ G.T
    db.update_connectivity_map()
    Q = LimitedMonaghanGingoldViscosity(kernel=W)
    Q.initialize_gradient(db, W)
    grad = Q._gradient_field(nodes).values
    x = nodes.position.values
    interior = np.all((x > 0.3) & (x < 0.7), axis=1)
    np.testing.assert_allclose(grad[interior], np.broadcast_to(G, grad[interior].shape),
                               rtol=0, atol=1e-10)


def _gradient_case(dim, kernel, anisotropic, seed):
    """Two node lists side by side with random velocities, masses, densities and H."""
    rng = np.random.default_rng(seed)
    n = {1: 40, 2: 9, 3: 5}[dim]
    lists = []
    for k, name in enumerate(("gas", "other")):
        template, _ = _lattice_nodes(n, dim, 1.4, kernel, seed=seed + k, jitter=0.2)
        nl = sph.FluidNodeList(name, n=template.n_internal, dim=dim,
                               eos=sph.GammaLawGas(5.0 / 3.0), n_per_h=1.4,
                               kernel_extent=kernel.kernel_extent)
        nl.position.values[...] = template.position.values
        nl.position.values[:, 0] += 0.5 * k
        nl.velocity.values[...] = rng.normal(size=nl.velocity.values.shape)
        nl.mass[:] = template.mass[:] * rng.uniform(0.5, 1.5, nl.n_internal)
        nl.mass_density[:] = rng.uniform(0.8, 1.2, nl.n_internal)
        H = template.H.values * rng.uniform(0.8, 1.25, nl.n_internal)[:, None, None]
        if anisotropic and dim > 1:
            A = rng.normal(scale=0.15, size=H.shape)
            H = H + 0.5 * (A + np.swapaxes(A, 1, 2)) * H[:, :1, :1]
        nl.H.values[...] = H
        lists.append(nl)
    # two nodes at the same place: a pair at zero distance contributes nothing
    lists[0].position.values[1] = lists[0].position.values[0]
    return sph.DataBase(lists), lists


@pytest.mark.parametrize("anisotropic", [False, True])
@pytest.mark.parametrize("dim,kernel", [(1, NBSpline(5, 1)), (2, CubicSpline(2)), (3, WendlandC4(3))])
def test_startup_gradient_matches_numpy_reference(dim, kernel, anisotropic):
    """The compiled start-up gradient against the numpy reference, ghosts of a wall included."""
    from spheral.physics.hydro._layout import Layout

    from _sph_reference import velocity_gradient_reference

    db, lists = _gradient_case(dim, kernel, anisotropic, seed=11 + dim)
    if HAVE_BOUNDARIES:
        from spheral.boundaries import ReflectingBoundary
        from spheral.boundaries import refresh_ghosts

        refresh_ghosts(db, [ReflectingBoundary(point=(0.0,) * dim,
                                               normal=tuple(np.eye(dim)[0]))])
        assert lists[0].n_ghost > 0
    cm = db.update_connectivity_map()
    Q = LimitedMonaghanGingoldViscosity(kernel=kernel)
    Q.initialize_gradient(db, kernel)
    lay = Layout(db, cm)
    pi, pj = lay.pairs()
    ref = velocity_gradient_reference(kernel, pi, pj, lay.gather("position"),
                                      lay.gather("velocity"), lay.gather("H"),
                                      lay.gather("mass"), lay.gather("mass density"))
    for k, nl, s, ni in lay.segments():
        got = Q._gradient_field(nl).values
        np.testing.assert_allclose(got, ref[s:s + ni], rtol=1e-11,
                                   atol=1e-11 * np.abs(ref).max())


def test_startup_gradient_falls_back_to_the_plain_sum_on_few_neighbours():
    """Nodes with at most 2^d neighbours take DvDx / rho; a node without any gets zero."""
    from _sph_reference import velocity_gradient_reference
    from spheral._kernels import _sph

    kernel = CubicSpline(2)
    x = np.array([[0.0, 0.0], [0.05, 0.0], [0.0, 0.05], [0.05, 0.05], [0.5, 0.5]])
    v = np.random.default_rng(2).normal(size=x.shape)
    H = np.repeat((np.eye(2) / 0.05)[None], 5, axis=0)
    m, rho = np.full(5, 0.01), np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    pi = np.array([0, 0, 0, 1, 1, 2], dtype=np.int64)     # three neighbours each
    pj = np.array([1, 2, 3, 2, 3, 3], dtype=np.int64)
    out = np.empty((5, 4))
    _sph.velocity_gradient(pi, pj, 2, kernel.kind, kernel.norm, x, v, H.reshape(5, 4), m,
                           rho, 4.0, 1e-10, out)
    out = out.reshape(5, 2, 2)
    np.testing.assert_allclose(out, velocity_gradient_reference(kernel, pi, pj, x, v, H, m, rho),
                               rtol=1e-12, atol=1e-14)
    assert np.all(out[4] == 0.0) and not np.allclose(out[:4], 0.0)
    # the plain sum: rho scales it out
    plain = velocity_gradient_reference(kernel, pi, pj, x, v, H, m, np.ones(5))
    np.testing.assert_allclose(out[:4] * rho[:4, None, None], plain[:4], rtol=1e-12)
    # with the neighbour floor lowered to 2, the corrected gradient instead
    _sph.velocity_gradient(pi, pj, 2, kernel.kind, kernel.norm, x, v, H.reshape(5, 4), m,
                           rho, 2.0, 1e-10, out.reshape(5, 4))
    np.testing.assert_allclose(
        out, velocity_gradient_reference(kernel, pi, pj, x, v, H, m, rho, min_neighbors=2),
        rtol=1e-10, atol=1e-12)
    assert not np.allclose(out[:4] * rho[:4, None, None], plain[:4])


def test_startup_gradient_rejects_pairs_outside_the_nodes():
    from spheral._kernels import _sph

    x = np.zeros((3, 1))
    with pytest.raises(ValueError, match="pair indices"):
        _sph.velocity_gradient(np.array([0], dtype=np.int64), np.array([3], dtype=np.int64),
                               1, CubicSpline(1).kind, CubicSpline(1).norm, x, x, np.ones((3, 1)),
                               np.ones(3), np.ones(3), 2.0, 1e-10, np.empty((3, 1)))


@pytest.mark.skipif(not HAVE_BOUNDARIES, reason="needs spheral.boundaries")
@pytest.mark.parametrize("kind", ["periodic", "reflecting"])
def test_ghost_pairs_with_exact_images_split_symmetrically(kind):
    """Periodic ghosts always have their image pair; mirrored ghosts of a uniform lattice too."""
    from spheral.boundaries import PeriodicBoundary, ReflectingBoundary
    from spheral.physics.hydro import SPH
    from spheral.boundaries import refresh_ghosts
    from spheral.physics.hydro._layout import Layout

    W = NBSpline(5, 1)
    nodes, db = _lattice_nodes(30, 1, 1.35, W)
    hydro = SPH(db, W)
    b = (PeriodicBoundary((0.0,), (1.0,), (1.0,), (-1.0,)) if kind == "periodic"
         else ReflectingBoundary(point=(0.0,), normal=(1.0,)))
    hydro.append_boundary(b)
    refresh_ghosts(db, [b])
    cm = db.update_connectivity_map()
    lay = Layout(db, cm)
    pi, pj = lay.pairs()
    flags = hydro._unpaired_ghost_pairs(db, lay, pi, pj)
    assert np.any(pj >= nodes.n_internal)
    assert not np.any(flags)
    # drop one pair (i, ghost of c) with i != c: its image (c, ghost of i) turns local
    ghosts = np.asarray(b.ghost_nodes(nodes))
    controls = np.asarray(b.control_nodes(nodes))
    control_of = dict(zip(ghosts.tolist(), controls.tolist()))
    cand = [k for k in np.flatnonzero(pj >= nodes.n_internal) if control_of[pj[k]] != pi[k]]
    assert cand
    k0 = cand[0]
    i0, c0 = pi[k0], control_of[pj[k0]]
    keep = np.arange(pi.size) != k0
    pi2, pj2 = pi[keep], pj[keep]
    flags = hydro._unpaired_ghost_pairs(db, lay, pi2, pj2)
    image = [k for k in range(pi2.size)
             if pi2[k] == c0 and pj2[k] >= nodes.n_internal and control_of[pj2[k]] == i0]
    assert image and np.all(flags[image] == 1)
    assert flags.sum() == len(image)


def test_startup_gradient_names_a_node_whose_gradient_is_not_finite():
    """A zero density where the plain sum is taken (a node without neighbours) gives a NaN
    gradient: the error names node list and node, and the viscosity's field is unchanged."""
    from spheral.errors import PhysicsError

    W = CubicSpline(1)
    nodes, db = _lattice_nodes(20, 1, 1.5, W)
    nodes.velocity.values[:, 0] = np.linspace(0.0, 1.0, 20)
    nodes.position.values[19, 0] = 5.0             # alone: no neighbours, plain sum
    nodes.mass_density[19] = 0.0                    # 0 / 0
    db.update_connectivity_map()
    Q = LimitedMonaghanGingoldViscosity(kernel=W)
    before = Q._gradient_field(nodes).values.copy()
    with pytest.raises(PhysicsError, match=r"node 19 of node list 'gas'"):
        Q.initialize_gradient(db, W)
    assert np.array_equal(Q._gradient_field(nodes).values, before, equal_nan=True)
