"""renew_ghost_nodes: the integrators' way of making the ghosts of the built-in planar
boundaries anew in the rows they had. It must leave every field exactly as zeroing the
ghost counts and calling each boundary's set_ghost_nodes in turn does (the protocol), as
the nodes move and the ghost counts grow and shrink, with chained ghosts at corners."""

import numpy as np
import pytest

import spheral as sph
from spheral.boundaries import PeriodicBoundary, ReflectingBoundary
from spheral.boundaries.base import renew_ghost_nodes, renews_ghosts


def _walls(kind):
    if kind == "corner":          # two mirrors: the second images the first one's ghosts
        return [ReflectingBoundary((0.0, 0.0), (1.0, 0.0)),
                ReflectingBoundary((0.0, 0.0), (0.0, 1.0))]
    if kind == "periodic":        # a periodic pair in x, then a mirror in y
        return [PeriodicBoundary((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (-1.0, 0.0)),
                ReflectingBoundary((0.0, 0.0), (0.0, 1.0))]
    return [ReflectingBoundary((0.0, 0.0), (1.0, 0.0))]


def _problem(kind, seed=3, n=300):
    rng = np.random.default_rng(seed)
    gas = sph.FluidNodeList("gas", n=n, dim=2)
    dust = sph.FluidNodeList("dust", n=n // 3, dim=2)
    for nl in (gas, dust):
        nl.position[:] = 0.02 + 0.96 * rng.random((nl.n_internal, 2))
        A = rng.normal(scale=2.0, size=(nl.n_internal, 2, 2))
        nl.H.values[:] = np.einsum("nij,nkj->nik", A, A) + 12.0 * np.eye(2)
        nl.velocity[:] = rng.normal(size=(nl.n_internal, 2))
        nl.mass[:] = rng.random(nl.n_internal)
    return sph.DataBase([gas, dust]), _walls(kind)


def _protocol(db, walls):
    for nl in db.node_lists:
        nl.set_ghost_count(0)
    for b in walls:
        b.set_ghost_nodes(db)


def _rows(db):
    return {(nl.name, name): np.array(f.all_values, copy=True)
            for nl in db.node_lists for name, f in nl.fields.items()}


def _spoil_ghost_rows(db):
    # what the previous step left in the ghost rows of fields no boundary refreshes
    for nl in db.node_lists:
        nl.mass.all_values[nl.n_internal:] = 7.5
        nl.velocity.all_values[nl.n_internal:] = -3.0


@pytest.mark.parametrize("kind", ["one wall", "corner", "periodic"])
def test_renewed_ghosts_are_the_protocol_s_bit_for_bit(kind):
    db_a, walls_a = _problem(kind)
    db_b, walls_b = _problem(kind)
    rng = np.random.default_rng(11)
    counts = set()
    for step in range(12):
        # the nodes move (some out of and into the bands), and h grows and shrinks, so the
        # ghost counts change between steps
        dx = rng.normal(scale=0.01, size=(db_a.node_lists[0].n_internal, 2))
        scale = 1.0 + 0.25 * np.sin(step)
        for db in (db_a, db_b):
            gas = db.node_lists[0]
            gas.position[:] = np.clip(gas.position.values + dx, 1e-3, 1.0 - 1e-3)
            gas.H.values[:] = gas.H.values * (scale if step % 2 else 1.0 / scale)
            _spoil_ghost_rows(db)
        _protocol(db_a, walls_a)
        renew_ghost_nodes(db_b, walls_b)
        a, b = _rows(db_a), _rows(db_b)
        assert a.keys() == b.keys()
        for key in a:
            assert a[key].shape == b[key].shape, (step, key)
            assert np.array_equal(a[key], b[key]), (step, key)
        for wa, wb in zip(walls_a, walls_b):
            for nl_a, nl_b in zip(db_a.node_lists, db_b.node_lists):
                assert np.array_equal(wa.control_nodes(nl_a), wb.control_nodes(nl_b))
                assert np.array_equal(wa.ghost_nodes(nl_a), wb.ghost_nodes(nl_b))
        counts.add(db_b.node_lists[0].n_ghost)
    assert len(counts) > 3        # the ghost counts did change


def test_unchanged_ghosts_keep_the_fields_arrays():
    db, walls = _problem("corner")
    renew_ghost_nodes(db, walls)
    gas = db.node_lists[0]
    arrays = {name: f._data for name, f in gas.fields.items()}
    n_ghost = gas.n_ghost
    renew_ghost_nodes(db, walls)
    assert gas.n_ghost == n_ghost
    assert all(f._data is arrays[name] for name, f in gas.fields.items())


def test_only_the_built_in_planar_classes_are_renewed():
    class Wall(ReflectingBoundary):
        pass

    assert renews_ghosts(_walls("periodic"))
    assert not renews_ghosts([Wall((0.0,), (1.0,))])
    assert not renews_ghosts([sph.ConstantVelocityBoundary(sph.FluidNodeList("a", n=2, dim=1),
                                                            [0])])


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_plane_band_and_controls_match_numpy(dim):
    """The compiled control choice of the planar boundaries against its numpy reference:
    oblique planes, nodes on the plane, behind it, an infinite and a NaN radius."""
    from spheral._kernels import _support

    rng = np.random.default_rng(dim)
    n = 500
    x = rng.uniform(-0.3, 1.0, (n, dim))
    R = rng.uniform(0.01, 0.2, n)
    p = rng.uniform(0.0, 0.2, dim)
    normal = rng.normal(size=dim)
    normal /= np.linalg.norm(normal)
    x[0] = p                                   # on the plane
    R[1], R[2] = np.inf, np.nan
    d = np.empty(n)
    band = _support.plane_band(x, R, p, normal, d)
    d_ref = np.sum((x - p) * normal, axis=1) if dim > 1 else (x[:, 0] - p[0]) * normal[0]
    assert np.allclose(d, d_ref, rtol=0, atol=1e-15)
    touching = np.abs(d) < R
    assert band == (R[touching].max() if touching.any() else 0.0)
    for rmax in (0.05, band, np.inf):
        assert np.array_equal(_support.plane_controls(d, rmax),
                              ((d >= 0.0) & (d <= rmax)).nonzero()[0])
    far = np.full((4, dim), 5.0)
    assert _support.plane_band(far, np.full(4, 0.1), p, normal, np.empty(4)) == 0.0


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_plane_distances_violations_and_mirrors_match_numpy(dim):
    from spheral._kernels import _support

    rng = np.random.default_rng(10 + dim)
    x = rng.uniform(-0.5, 1.0, (300, dim))
    p = rng.uniform(0.0, 0.2, dim)
    normal = rng.normal(size=dim)
    normal /= np.linalg.norm(normal)
    x[0] = p
    x[1] = np.nan
    d_ref = np.sum((x - p) * normal, axis=1)
    d = _support.plane_distances(x, p, normal)
    assert np.allclose(d, d_ref, rtol=0, atol=1e-15, equal_nan=True)
    assert np.array_equal(_support.plane_behind(x, p, normal), (d < 0.0).nonzero()[0])
    assert np.allclose(_support.plane_mirror(x, p, normal), x - 2.0 * d[:, None] * normal,
                       rtol=0, atol=1e-15, equal_nan=True)
    # an axis-aligned plane: exactly numpy's arithmetic
    axis = np.zeros(dim)
    axis[-1] = -1.0
    d_ax = (x - p) @ axis
    assert np.array_equal(_support.plane_distances(x, p, axis), d_ax, equal_nan=True)
    assert np.array_equal(_support.plane_mirror(x, p, axis), x - 2.0 * d_ax[:, None] * axis,
                          equal_nan=True)


def _oblique_problem(rng, dim=2, n=400):
    nl = sph.FluidNodeList("gas", n=n, dim=dim)
    nl.position[:] = rng.uniform(-0.2, 1.0, (n, dim))
    nl.H.values[:] = np.eye(dim) / 0.06
    return sph.DataBase([nl]), nl


def test_oblique_planes_keep_numpy_s_arithmetic():
    """Planes not along an axis take numpy's product, as before the compiled passes (which
    would round some distances otherwise); planes along an axis take the compiled passes,
    which give numpy's bits, the sign of a zero distance included."""
    rng = np.random.default_rng(5)
    db, nl = _oblique_problem(rng)
    x = nl.position.all_values
    wall = ReflectingBoundary((0.1, 0.0), (1.0, 1.0))
    assert not wall.plane.aligned
    p, n = wall.plane.point, wall.plane.normal
    d = (x - p) @ n
    assert np.array_equal(wall.plane.signed_distance(x), d)
    assert np.array_equal(wall._violations(x), (d < 0.0).nonzero()[0])
    assert np.array_equal(wall._mirror(x), x - 2.0 * d[:, None] * n)
    from spheral.boundaries import support_radius
    R = support_radius(nl.H.all_values, nl.kernel_extent)
    rmax = R[np.abs(d) < R].max()
    assert np.array_equal(wall._select(nl, 1.0)[0], ((d >= 0.0) & (d <= rmax)).nonzero()[0])
    # along an axis, one node on the wall (a zero distance, its sign as numpy's)
    line = np.array([[0.0], [-0.0], [0.25], [1.5]])
    left = ReflectingBoundary((0.0,), (-1.0,))
    assert left.plane.aligned
    d1 = (line - left.plane.point) @ left.plane.normal
    assert left.plane.signed_distance(line).tobytes() == d1.tobytes()
    assert left._mirror(line).tobytes() == (line - 2.0 * d1[:, None] * left.plane.normal).tobytes()


def test_a_subclass_band_is_still_used():
    rng = np.random.default_rng(6)
    db, nl = _oblique_problem(rng)

    class WideWall(ReflectingBoundary):
        def _band(self, R, touching):
            return 2.0 * super()._band(R, touching)

    plain, wide = ReflectingBoundary((0.0, 0.0), (1.0, 0.0)), WideWall((0.0, 0.0), (1.0, 0.0))
    assert wide._select(nl, 1.0)[0].size > plain._select(nl, 1.0)[0].size


def test_a_refused_renewal_leaves_no_ghosts():
    """A periodic box narrower than a node's support: the renewal raises, naming it, and
    leaves no ghosts, so that no boundary's earlier sets pass for current ones."""
    db, walls = _problem("periodic")
    renew_ghost_nodes(db, walls)
    assert db.node_lists[0].n_ghost > 0
    for nl in db.node_lists:
        nl.H.values[:] = np.eye(2) / 0.8          # supports of 1.6 across a period of 1
    with pytest.raises(sph.BoundaryError, match="period"):
        renew_ghost_nodes(db, walls)
    assert all(nl.n_ghost == 0 for nl in db.node_lists)
