"""ReflectingBoundary: mirror ghosts, field mapping by value shape, violation handling."""

import numpy as np
import pytest

import spheral as sph
from spheral.boundaries import ReflectingBoundary, support_radius

from packages import NoOpPackage


def _plane(dim, rng):
    n = rng.normal(size=dim)
    return rng.random(dim) * 0.2, n / np.linalg.norm(n)


def _nodes(dim, rng, n=400, h=0.05):
    nl = sph.FluidNodeList("gas", n=n, dim=dim)
    nl.position[:] = rng.random((n, dim))
    nl.H.values[:] = np.eye(dim) / h
    nl.velocity[:] = rng.normal(size=(n, dim))
    nl.mass[:] = rng.random(n)
    return nl


def test_ghosts_are_mirror_images(dim, rng):
    p, n = _plane(dim, rng)
    nl = _nodes(dim, rng)
    # an anisotropic H on every node, so that R H R^T is a real test
    A = rng.normal(size=(nl.n_internal, dim, dim))
    nl.H.values[:] = np.einsum("nij,nkj->nik", A, A) + 20.0 * np.eye(dim)
    db = sph.DataBase([nl])
    b = ReflectingBoundary(point=p, normal=n)
    b.set_ghost_nodes(db)
    c, g = b.control_nodes(nl), b.ghost_nodes(nl)
    assert c.size == g.size > 0 and nl.n_ghost == g.size
    assert np.array_equal(g, nl.n_internal + np.arange(g.size))
    x = nl.position.all_values
    d = (x[c] - p) @ n
    assert np.allclose(x[g], x[c] - 2.0 * d[:, None] * n, rtol=0, atol=1e-15)
    assert np.allclose((x[g] - p) @ n, -d, rtol=0, atol=1e-15)          # mirrored distance
    assert np.allclose(x[g] + x[c], 2.0 * (x[c] - d[:, None] * n), atol=1e-15)
    R = np.eye(dim) - 2.0 * np.outer(n, n)
    H = nl.H.all_values
    assert np.allclose(H[g], np.einsum("ij,njk,lk->nil", R, H[c], R), rtol=1e-15, atol=1e-13)


def test_controls_cover_every_node_within_reach(dim, rng):
    p, n = _plane(dim, rng)
    nl = _nodes(dim, rng)
    h = rng.uniform(0.02, 0.1, nl.n_internal)
    nl.H.values[:] = np.eye(dim)[None] / h[:, None, None]
    db = sph.DataBase([nl])
    b = ReflectingBoundary(p, n)
    b.set_ghost_nodes(db)
    x = nl.position.values
    d = (x - p) @ n
    R = support_radius(nl.H.values, nl.kernel_extent)
    touching = np.abs(d) < R
    want = np.flatnonzero((d >= 0) & (d <= R[touching].max()))
    assert np.array_equal(np.sort(b.control_nodes(nl)), want)
    # in particular every node whose own support crosses the plane
    assert set(np.flatnonzero((d >= 0) & (d < R)).tolist()) <= set(want.tolist())


def test_apply_ghost_boundary_by_value_shape(dim, rng):
    p, n = _plane(dim, rng)
    nl = _nodes(dim, rng)
    db = sph.DataBase([nl])
    b = ReflectingBoundary(p, n)
    b.set_ghost_nodes(db)
    c, g = b.control_nodes(nl), b.ghost_nodes(nl)
    R = np.eye(dim) - 2.0 * np.outer(n, n)
    s = sph.Field("pressure", nl)
    v = sph.Field("something vector", nl, (dim,))
    t = sph.Field("something tensor", nl, (dim, dim))
    q = sph.Field("third rank", nl, (dim, dim, dim))
    for f in (s, v, t, q):
        f.values[...] = rng.normal(size=f.values.shape)
        b.apply_ghost_boundary(f)
    assert np.array_equal(s.all_values[g], s.all_values[c])
    assert np.allclose(v.all_values[g], v.all_values[c] @ R.T, atol=1e-14)
    assert np.allclose(t.all_values[g], np.einsum("ij,njk,lk->nil", R, t.all_values[c], R), atol=1e-13)
    assert np.allclose(q.all_values[g],
                       np.einsum("ia,jb,kc,nabc->nijk", R, R, R, q.all_values[c]), atol=1e-13)
    # velocity reflected: the normal component flips, the tangential part is kept
    b.apply_ghost_boundary(nl.velocity)
    vc, vg = nl.velocity.all_values[c], nl.velocity.all_values[g]
    assert np.allclose(vg @ n, -(vc @ n), atol=1e-14)
    assert np.allclose(vg - (vg @ n)[:, None] * n, vc - (vc @ n)[:, None] * n, atol=1e-14)
    # positions through the affine map, also for a copy of the position field
    pos = nl.position.clone()
    pos.ghost_values[...] = 0.0
    b.apply_ghost_boundary(pos)
    assert np.array_equal(pos.all_values, nl.position.all_values)
    # a FieldList maps each field
    s2 = s.clone()
    s2.ghost_values[...] = -1.0
    b.apply_ghost_boundary(sph.FieldList([s2]))
    assert np.array_equal(s2.all_values, s.all_values)


def test_non_tensor_shapes_are_copied_and_unknown_node_list(rng):
    nl = _nodes(3, rng)
    db = sph.DataBase([nl])
    b = ReflectingBoundary((0.0, 0.0, 0.0), (1.0, 0.0, 0.0))
    b.set_ghost_nodes(db)
    odd = sph.Field("coefficients", nl, (2,))
    odd.values[:] = rng.normal(size=(nl.n_internal, 2))
    b.apply_ghost_boundary(odd)
    assert np.array_equal(odd.all_values[b.ghost_nodes(nl)], odd.all_values[b.control_nodes(nl)])
    other = _nodes(3, rng)
    with pytest.raises(sph.BoundaryError, match="no entry"):
        b.apply_ghost_boundary(sph.Field("x", sph.NodeList("other", n=3, dim=3)))
    with pytest.raises(sph.BoundaryError, match="Field"):
        b.apply_ghost_boundary(np.zeros(3))
    assert other.n_ghost == 0


def test_stale_ghosts_are_reported(rng):
    nl = _nodes(2, rng)
    db = sph.DataBase([nl])
    b = ReflectingBoundary((0.0, 0.0), (1.0, 0.0))
    b.set_ghost_nodes(db)
    nl.set_ghost_count(0)
    with pytest.raises(sph.BoundaryError, match="stale"):
        b.apply_ghost_boundary(nl.mass)


def test_corner_ghosts_chain_through_two_planes(rng):
    nl = _nodes(2, rng, n=900)
    db = sph.DataBase([nl])
    bx = ReflectingBoundary((0.0, 0.0), (1.0, 0.0))
    by = ReflectingBoundary((0.0, 0.0), (0.0, 1.0))
    for b in (bx, by):
        b.set_ghost_nodes(db)
    x = nl.position.all_values
    cy = by.control_nodes(nl)
    chained = cy[cy >= nl.n_internal]                 # x-ghosts imaged again through y
    assert chained.size > 0
    corner = by.ghost_nodes(nl)[cy >= nl.n_internal]
    assert np.all(x[corner] < 0.0)                    # in the (-, -) quadrant
    # their velocities are reflected twice: v -> -v in 2D for two perpendicular planes
    for b in (bx, by):
        b.apply_ghost_boundary(nl.velocity)
    src = bx.control_nodes(nl)[chained - bx.ghost_nodes(nl)[0]]
    assert np.allclose(nl.velocity.all_values[corner], -nl.velocity.all_values[src], atol=1e-15)
    assert np.allclose(x[corner], -x[src], atol=1e-15)


def test_violators_are_mirrored_back_with_reflected_velocity(dim, rng):
    p, n = _plane(dim, rng)
    nl = _nodes(dim, rng)
    db = sph.DataBase([nl])
    b = ReflectingBoundary(p, n)
    x0 = nl.position.values.copy()
    v0 = nl.velocity.values.copy()
    bad = np.flatnonzero((x0 - p) @ n < 0.0)
    assert bad.size > 0
    b.set_violation_nodes(db)
    assert np.array_equal(b.violation_nodes(nl), bad)
    R = np.eye(dim) - 2.0 * np.outer(n, n)
    x = nl.position.values
    assert np.all((x - p) @ n >= 0.0)
    assert np.allclose(x[bad], x0[bad] - 2.0 * ((x0[bad] - p) @ n)[:, None] * n, atol=1e-15)
    assert np.allclose(nl.velocity.values[bad], v0[bad] @ R.T, atol=1e-15)
    good = np.setdiff1d(np.arange(nl.n_internal), bad)
    assert np.array_equal(x[good], x0[good]) and np.array_equal(nl.velocity.values[good], v0[good])
    # enforcing again changes nothing
    b.enforce_boundary()
    assert np.array_equal(nl.position.values, x)


def test_enforce_boundary_uses_fields_from_the_state(rng):
    nl = _nodes(2, rng)
    b = ReflectingBoundary((0.5, 0.0), (1.0, 0.0))
    b.set_ghost_nodes(sph.DataBase([nl]))
    pos, vel = nl.position.clone(), nl.velocity.clone()
    state = {"position|gas": pos, "velocity|gas": vel}
    x0 = nl.position.values.copy()
    b.enforce_boundary(state)
    bad = x0[:, 0] < 0.5
    assert np.all(pos.values[:, 0] >= 0.5)
    assert np.allclose(pos.values[bad, 0], 1.0 - x0[bad, 0])
    assert np.allclose(vel.values[bad, 0], -nl.velocity.values[bad, 0])
    assert np.array_equal(nl.position.values, x0)       # the node list's own fields untouched


def test_enforce_field_reflects_package_vectors(rng):
    nl = _nodes(2, rng)
    db = sph.DataBase([nl])
    b = ReflectingBoundary((0.5, 0.0), (1.0, 0.0))
    b.set_violation_nodes(db)
    acc = sph.Field("delta velocity hydro", nl, (2,))
    acc.values[:] = 1.0
    b.enforce_field(acc)
    bad = b.violation_nodes(nl)
    assert np.all(acc.values[bad] == [-1.0, 1.0])


@pytest.mark.parametrize("point, normal", [((0.0,), (0.0,)), ((0.0, 0.0), (1.0,)),
                                           ((np.nan,), (1.0,)), ((0.0,) * 4, (1.0,) * 4)])
def test_invalid_plane(point, normal):
    with pytest.raises(sph.BoundaryError):
        ReflectingBoundary(point, normal)


def test_dimension_mismatch(rng):
    b = ReflectingBoundary((0.0, 0.0), (1.0, 0.0))
    with pytest.raises(sph.BoundaryError, match="2D"):
        b.set_ghost_nodes(sph.DataBase([_nodes(3, rng)]))


def test_support_radius_matches_singular_values(dim, rng):
    """The compiled isotropic pass and the SVD of the other rows against a numpy reference
    (extent over the smallest singular value), bit for bit: isotropic rows of either sign,
    rotated and stretched tensors, a zero H (unbounded support) and a matrix that is
    diagonal but not a multiple of the identity."""
    n = 200
    h = rng.uniform(0.01, 0.2, n)
    H = np.eye(dim)[None] / h[:, None, None]
    H[::7] *= -1.0
    if dim > 1:
        A = rng.normal(size=(n // 4, dim, dim))
        H[1::4] = np.einsum("kab,kcb->kac", A, A) + 0.1 * np.eye(dim)
        H[2, 0, 0] *= 1.5
    H[3] = 0.0
    iso = np.all(H == H[:, :1, :1] * np.eye(dim)[None], axis=(1, 2))
    with np.errstate(divide="ignore"):
        ref = 2.0 / np.linalg.svd(H, compute_uv=False)[:, -1]
        ref = np.where(iso, 2.0 / np.abs(H[:, 0, 0]), ref)
    got = support_radius(H, 2.0)
    assert np.array_equal(got, ref)
    assert np.isinf(got[3])
    assert support_radius(np.zeros((0, dim, dim)), 2.0).shape == (0,)


def test_enforce_boundary_keeps_the_violation_nodes_already_put_back(rng):
    # set_violation_nodes finds and puts back the violators of the node-list fields; the
    # enforcement on a State holding those same Fields finds nothing more and must keep
    # them: the packages' enforce_boundaries hooks (enforce_field) act on them next
    nl = _nodes(2, rng)
    db = sph.DataBase([nl])
    b = ReflectingBoundary((0.5, 0.0), (1.0, 0.0))
    bad = np.flatnonzero(nl.position.values[:, 0] < 0.5)
    assert bad.size
    b.set_violation_nodes(db)
    state = {f"{name}|gas": getattr(nl, name) for name in ("position", "velocity", "H")}
    b.enforce_boundary(state)
    assert b.violation_nodes(nl).tolist() == bad.tolist()
    # a State of other Fields: its violators are found there, afresh
    other = sph.Field("position", nl, (2,))
    other.values[:] = 1.0
    other.values[3, 0] = 0.2
    b.enforce_boundary({"position|gas": other})
    assert b.violation_nodes(nl).tolist() == [3]
    # the next cycle's search starts again
    b.set_violation_nodes(db)
    assert b.violation_nodes(nl).size == 0


def test_a_package_hook_sees_the_nodes_the_step_put_back():
    kernel = sph.kernels.CubicSpline(1)
    n = 40
    nl = sph.FluidNodeList("gas", n=n, dim=1, eos=sph.GammaLawGas(gamma=5 / 3, mu=1.0),
                           n_per_h=1.5, kernel_extent=kernel.kernel_extent)
    dx = 1.0 / n
    nl.position[:, 0] = (np.arange(n) + 0.5) * dx
    nl.position.values[0, 0] = 1e-4                 # crosses the wall during the step
    nl.mass[:] = dx
    nl.mass_density[:] = 1.0
    nl.specific_thermal_energy[:] = 1.0
    nl.velocity[:, 0] = -3.0
    nl.H[:] = np.eye(1) / (1.5 * dx)
    db = sph.DataBase([nl])
    wall = ReflectingBoundary(point=(0.0,), normal=(1.0,))
    seen = []

    class Watch(NoOpPackage):
        local_physics = True

        def enforce_boundaries(self, state, derivs):
            seen.append(wall.violation_nodes(nl).tolist())

    hydro = sph.SPH(db, kernel=kernel, cfl=0.5)
    hydro.append_boundary(wall)
    watch = Watch()
    watch.append_boundary(wall)
    integ = sph.ForwardEuler(db, [hydro, watch], dt_min=1e-9, dt_max=6e-3)
    integ.step(1.0)
    assert nl.position.values[0, 0] > 0.0
    assert seen == [[0]]
