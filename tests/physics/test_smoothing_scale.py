"""The compiled smoothing-scale node pass (spheral._kernels._smoothing) against the numpy
reference of spheral.physics.smoothing_scale (ideal_h, the moment table, -H div v / dim),
and the moment table's inversion against the closed-form moment."""

import numpy as np
import pytest

import spheral as sph
from spheral._kernels import _smoothing
from spheral.errors import PhysicsError
from spheral.field import Field
from spheral.field_names import HydroFieldNames as HFN
from spheral.kernels import CubicSpline, NBSpline, WendlandC2, WendlandC4, WendlandC6
from spheral.physics.smoothing_scale import (SmoothingScale, _MomentTable, _node_pass, ideal_h,
                                             moment_from_n_per_h, zeroth_moment)

KERNELS = [(1, NBSpline(5, 1)), (1, WendlandC4(1)), (2, CubicSpline(2)), (2, WendlandC6(2)),
           (3, NBSpline(4, 3)), (3, WendlandC2(3))]
NONE2 = np.zeros((0, 1))


def _tensors(rng, n, dim, isotropic):
    h = rng.uniform(0.05, 0.2, n)
    H = np.eye(dim)[None] / h[:, None, None]
    if not isotropic and dim > 1:
        A = rng.normal(scale=0.3, size=(n, dim, dim))
        H = H + np.einsum("kab,kcb->kac", A, A) / h[:, None, None]   # still SPD
    return np.ascontiguousarray(H)


def _moments(rng, n, table, n_per_h):
    """Moments over the whole table and beyond: isolated nodes (0), below the target,
    around it, far above it and past the table's end, in random order."""
    tn, ts = table.ensure(4.0 * n_per_h)
    psi = moment_from_n_per_h(table.kernel, rng.uniform(tn[0] * 1.01, tn[-1] * 0.99, n))
    psi[::11] = 0.0
    psi[1::13] = ts[-1] * 1.5
    psi[2::17] = ts[-1]
    psi[3::19] = ts[5]
    return psi


def _run(H, psi, grad, table, n_per_h, h_min, h_max, start=0, relaxation=1.0):
    n, dim = H.shape[0], H.shape[1]
    tab = table.compiled(4.0 * n_per_h)
    dH = np.empty((n, dim * dim))
    Hn = np.empty((n, dim * dim))
    mo = np.empty(n)
    moment = np.concatenate([np.full(start, np.nan), psi])   # only rows start.. are read
    bad, change = _smoothing.smoothing_nodes(start, n, dim, H.reshape(n, -1), grad.reshape(n, -1),
                                             moment, *tab, n_per_h, h_min, h_max, dH, Hn, mo,
                                             relaxation=relaxation)
    return bad, change, dH.reshape(H.shape), Hn.reshape(H.shape), mo


@pytest.mark.parametrize("relaxation", [0.7, 0.3])
@pytest.mark.parametrize("dim,kernel", KERNELS)
def test_relaxed_node_pass_matches_numpy_reference(dim, kernel, relaxation):
    rng = np.random.default_rng(21 + dim)
    n, n_per_h = 300, {1: 1.51, 2: 1.3, 3: 1.1}[dim]
    H = _tensors(rng, n, dim, False)
    table = _MomentTable(kernel)
    psi = _moments(rng, n, table, n_per_h)
    bad, _, _, Hn, _ = _run(H, psi, np.zeros((n, dim, dim)), table, n_per_h, 1e-9, 1e9,
                            relaxation=relaxation)
    assert bad == -1
    np.testing.assert_allclose(Hn, ideal_h(H, psi, n_per_h, 1e-9, 1e9, table, relaxation),
                               rtol=1e-12, atol=0.0)
    # the relaxed change of h is the fraction r of the full rule's
    full = ideal_h(H, psi, n_per_h, 1e-9, 1e9, table)
    h0, h1, hr = (dim / np.trace(a, axis1=1, axis2=2) for a in (H, full, Hn))
    np.testing.assert_allclose(hr - h0, relaxation * (h1 - h0), rtol=1e-10, atol=1e-14)
    with pytest.raises(ValueError, match="relaxation"):
        _run(H, psi, np.zeros((n, dim, dim)), table, n_per_h, 1e-9, 1e9, relaxation=0.0)


@pytest.mark.parametrize("isotropic", [True, False])
@pytest.mark.parametrize("dim,kernel", KERNELS)
def test_node_pass_matches_numpy_reference(dim, kernel, isotropic):
    rng = np.random.default_rng(11 + dim)
    n, n_per_h = 500, {1: 1.51, 2: 1.3, 3: 1.1}[dim]
    H = _tensors(rng, n, dim, isotropic)
    table = _MomentTable(kernel)
    psi = _moments(rng, n, table, n_per_h)
    grad = rng.normal(size=(n, dim, dim))
    # bounds that bind for some nodes
    h_min, h_max = 0.06, 0.2
    bad, change, dH, Hn, mo = _run(H, psi, grad, table, n_per_h, h_min, h_max, start=7)
    assert bad == -1
    ref = ideal_h(H, psi, n_per_h, h_min, h_max, table)
    np.testing.assert_allclose(Hn, ref, rtol=1e-12, atol=0.0)
    ref_dH = -H * (np.trace(grad, axis1=1, axis2=2) / dim)[:, None, None]
    np.testing.assert_allclose(dH, ref_dH, rtol=1e-12, atol=1e-12 * np.abs(H).max())
    np.testing.assert_array_equal(mo, psi)
    tr0, tr1 = np.trace(H, axis1=1, axis2=2), np.trace(ref, axis1=1, axis2=2)
    assert change == pytest.approx(np.max(np.abs(tr1 / tr0 - 1.0)), rel=1e-12)
    # the bounds did bind somewhere, and h moved both ways
    h1 = dim / tr1
    assert np.any(np.isclose(h1, h_min, rtol=1e-14)) and np.any(np.isclose(h1, h_max, rtol=1e-14))


def test_result_does_not_depend_on_node_order():
    """The bracket hunt starts from the previous node's bracket; any order gives one answer."""
    rng = np.random.default_rng(3)
    kernel = NBSpline(5, 1)
    table = _MomentTable(kernel)
    H = _tensors(rng, 400, 1, True)
    psi = _moments(rng, 400, table, 1.51)
    grad = np.zeros((400, 1, 1))
    _, _, _, Hn, _ = _run(H, psi, grad, table, 1.51, 1e-9, 1e9)
    order = np.argsort(psi)
    _, _, _, Hs, _ = _run(H[order], psi[order], grad, table, 1.51, 1e-9, 1e9)
    np.testing.assert_array_equal(Hs, Hn[order])


def test_in_place_update_equals_separate_output():
    rng = np.random.default_rng(5)
    kernel = CubicSpline(2)
    table = _MomentTable(kernel)
    H = _tensors(rng, 200, 2, False)
    psi = _moments(rng, 200, table, 1.3)
    _, c1, _, Hn, _ = _run(H, psi, np.zeros((200, 2, 2)), table, 1.3, 1e-9, 1e9)
    tab = table.compiled(4 * 1.3)
    flat = H.reshape(200, 4).copy()
    none = np.zeros((0, 4))
    bad, c2 = _smoothing.smoothing_nodes(0, 200, 2, flat, none, psi, *tab, 1.3, 1e-9, 1e9,
                                         none, flat, np.zeros(0))
    assert bad == -1 and c2 == c1
    np.testing.assert_array_equal(flat.reshape(H.shape), Hn)


@pytest.mark.parametrize("dim,kernel", [(1, NBSpline(5, 1)), (1, WendlandC4(1)), (2, CubicSpline(2)),
                                        (2, WendlandC2(2)), (3, NBSpline(3, 3)), (3, WendlandC6(3))])
def test_table_inversion_error_against_closed_form(dim, kernel):
    """The table's n(psi) against the exact n: the documented bound, below 1e-5 relative
    for n >= 1.5 / kernel extent."""
    table = _MomentTable(kernel)
    tn, ts = table.ensure(4.0 * 1.51)
    n = np.random.default_rng(dim).uniform(1.5 / kernel.kernel_extent, 0.99 * tn[-1], 2000)
    got = table.n_per_h(moment_from_n_per_h(kernel, n), 4.0 * 1.51)
    err = np.max(np.abs(got / n - 1.0))
    assert err < 1e-5
    assert np.all(np.diff(ts) > 0.0)


def test_nonpositive_h_is_an_error_naming_node_list_and_node():
    kernel = NBSpline(5, 1)
    nl = sph.FluidNodeList("gas", n=4, dim=1, eos=sph.GammaLawGas(1.4), n_per_h=1.5,
                           kernel_extent=kernel.kernel_extent)
    nl.H.values[...] = 10.0
    nl.H.values[2] = -1.0
    H = nl.H.values.reshape(4, 1)
    with pytest.raises(PhysicsError, match=r"node 2 of node list 'gas'"):
        _node_pass("SmoothingScale(ideal)", nl, 0, H, NONE2, np.ones(4), _MomentTable(kernel),
                   NONE2, np.empty((4, 1)), np.zeros(0))


def test_non_finite_moment_is_an_error():
    kernel = NBSpline(5, 1)
    table = _MomentTable(kernel)
    tab = table.compiled(6.0)
    H = np.full((3, 1), 10.0)
    psi = np.array([1.0, np.nan, 1.0])
    bad, _ = _smoothing.smoothing_nodes(0, 3, 1, H, NONE2, psi, *tab, 1.5, 1e-9, 1e9, NONE2,
                                        np.empty((3, 1)), np.zeros(0))
    assert bad == 1


def test_shapes_are_checked():
    table = _MomentTable(NBSpline(5, 1))
    tn, ts, slope, index, j0, shift = table.compiled(6.0)
    with pytest.raises(ValueError, match="H_new"):
        _smoothing.smoothing_nodes(0, 3, 1, np.ones((3, 1)), NONE2, np.ones(3), tn, ts, slope, index,
                                   j0, shift, 1.5, 1e-9, 1e9, NONE2, np.empty((2, 1)), np.zeros(0))
    with pytest.raises(ValueError, match="moment"):
        _smoothing.smoothing_nodes(2, 3, 1, np.ones((3, 1)), NONE2, np.ones(3), tn, ts, slope, index,
                                   j0, shift, 1.5, 1e-9, 1e9, NONE2, np.empty((3, 1)), np.zeros(0))
    bad_index = index.copy()
    bad_index[len(index) // 2] = len(tn)
    with pytest.raises(ValueError, match="table_index"):
        _smoothing.smoothing_nodes(0, 3, 1, np.ones((3, 1)), NONE2, np.ones(3), tn, ts, slope,
                                   bad_index, j0, shift, 1.5, 1e-9, 1e9, NONE2, np.empty((3, 1)),
                                   np.zeros(0))


def _two_lists(kernel, dim, rng):
    lists = []
    for name, shift, n in (("a", 0.0, 30), ("b", 0.55, 20)):
        nl = sph.FluidNodeList(name, n=n, dim=dim, eos=sph.GammaLawGas(1.4), n_per_h=1.4,
                               kernel_extent=kernel.kernel_extent, h_min=0.01, h_max=0.3)
        x = rng.uniform(0.0, 0.5, (n, dim))
        x[:, 0] += shift
        nl.position.values[...] = x
        nl.mass[:] = rng.uniform(0.5, 1.5, n) / 100
        nl.mass_density[:] = rng.uniform(0.8, 1.2, n)
        nl.H.values[...] = np.eye(dim)[None] / rng.uniform(0.08, 0.16, n)[:, None, None]
        lists.append(nl)
    return lists, sph.DataBase(lists)


@pytest.mark.parametrize("method", ["ideal", "integrate"])
@pytest.mark.parametrize("dim,kernel", [(1, NBSpline(5, 1)), (2, CubicSpline(2))])
def test_package_fills_its_derivatives_like_the_reference(dim, kernel, method):
    """Two node lists (flat offsets, cross-list moment weights): "new H", "mass zeroth
    moment" and "delta H" from the package equal zeroth_moment + ideal_h + -H div v / dim."""
    rng = np.random.default_rng(21)
    lists, db = _two_lists(kernel, dim, rng)
    db.update_connectivity_map()
    ss = SmoothingScale(kernel, method)
    state = sph.State(db, [ss])
    derivs = sph.StateDerivatives(db, [ss])
    grads = {}
    for nl in lists:
        g = Field(HFN.velocity_gradient, nl, (dim, dim))
        g.values[...] = rng.normal(size=g.values.shape)
        derivs.enroll(g)
        grads[nl.name] = g.values.copy()
    lay, psi = zeroth_moment(db, kernel)
    table = _MomentTable(kernel)
    names = [HFN.delta_H] + ([HFN.new_H, HFN.mass_zeroth_moment] if method == "ideal" else [])
    own = [derivs[n + "|" + nl.name] for n in names for nl in lists]
    # zeroed on demand: StateDerivatives.zero leaves them to the evaluation, which must
    # write every row (NaN left in storage would show)
    assert all(f.zero_on_demand for f in own)
    for call in range(2):                       # the second call reuses the buffers
        for f in own:
            f.overwrite()[...] = np.nan
        ss.evaluate_derivatives(0.0, 0.0, db, state, derivs)
        if call == 0:
            buffer = ss._moment_buffer
    if method == "ideal":
        assert ss._moment_buffer is buffer
    for k, nl, s, ni in lay.segments():
        key = "|" + nl.name
        H = nl.H.values
        dH = -H * (np.trace(grads[nl.name], axis1=1, axis2=2) / dim)[:, None, None]
        np.testing.assert_allclose(derivs[HFN.delta_H + key].values, dH, rtol=1e-12,
                                   atol=1e-12 * np.abs(dH).max())
        if method == "ideal":
            ref = ideal_h(H, psi[s:s + ni], nl.n_per_h, nl.h_min, nl.h_max, table)
            np.testing.assert_allclose(derivs[HFN.new_H + key].values, ref, rtol=1e-12)
            np.testing.assert_allclose(derivs[HFN.mass_zeroth_moment + key].values,
                                       psi[s:s + ni], rtol=1e-14)


def test_synchronous_rk2_replaces_h_by_the_ideal_h_of_each_stage():
    """Spheral's SynchronousRK2 semantics with the ideal H (src/Integrator/SynchronousRK2.cc:
    state.update with the replacement policy in both updates): the half step takes the ideal
    H of the step's start, the full step the ideal H computed at the midpoint, from the
    midpoint positions and H."""
    from _sph_helpers import scene
    from spheral.scenes.sedov import Sedov

    problem = scene(Sedov, geometry="planar", n=30, integrator="SynchronousRK2").build()
    integ = problem.integrator
    nodes = problem.db.node_lists[0]
    ss = next(p for p in integ.packages if isinstance(p, SmoothingScale))
    calls = []
    evaluate = ss.evaluate_derivatives

    def recording(t, dt, db, state, derivs):
        x, H = nodes.position.values.copy(), nodes.H.values.copy()
        evaluate(t, dt, db, state, derivs)
        calls.append((x, H, derivs[HFN.new_H + "|" + nodes.name].values.copy(),
                      derivs[HFN.mass_zeroth_moment + "|" + nodes.name].values.copy()))

    ss.evaluate_derivatives = recording
    for _ in range(12):                       # past the first tiny steps, so nodes move
        integ.step(problem.goal_time)
    (x0, H0, new0, _), (x1, H1, new1, psi1) = calls[-2:]
    assert np.max(np.abs(x1 - x0)) > 0.0
    np.testing.assert_array_equal(H1, new0)                   # half step: beginning's ideal H
    np.testing.assert_array_equal(nodes.H.values, new1)       # full step: midpoint's ideal H
    ref = ideal_h(H1, psi1, nodes.n_per_h, nodes.h_min, nodes.h_max, _MomentTable(ss.kernel))
    np.testing.assert_allclose(new1, ref, rtol=1e-12)


@pytest.mark.parametrize("dim,kernel", KERNELS)
def test_node_pass_is_the_same_on_any_thread_count(dim, kernel):
    # 3 x 4096 nodes: runs for up to three threads; a bad node in the last run is found
    # by its index, as on one thread
    rng = np.random.default_rng(40 + dim)
    n, n_per_h = 3 * 4096 + 17, {1: 1.51, 2: 1.3, 3: 1.1}[dim]
    H = _tensors(rng, n, dim, False)
    grad = rng.normal(size=(n, dim, dim))
    table = _MomentTable(kernel)
    psi = _moments(rng, n, table, n_per_h)
    tab = table.compiled(4.0 * n_per_h)
    runs = []
    for bad_at in (None, n - 5):
        Hb = H.copy()
        if bad_at is not None:
            Hb[bad_at] = -Hb[bad_at]
        for nt in (1, 2, 3):
            dH, Hn, mo = np.empty((n, dim * dim)), np.empty((n, dim * dim)), np.empty(n)
            bad, change = _smoothing.smoothing_nodes(
                0, n, dim, Hb.reshape(n, -1), grad.reshape(n, -1), psi, *tab, n_per_h, 1e-9,
                1e9, dH, Hn, mo, True, 1.0, nt)
            runs.append((bad_at, nt, bad, change, dH, Hn, mo))
    for bad_at, nt, bad, change, dH, Hn, mo in runs:
        ref = next(r for r in runs if r[0] == bad_at and r[1] == 1)
        assert bad == (-1 if bad_at is None else bad_at) == ref[2]
        assert change == ref[3]
        if bad_at is None:
            assert change > 0.0
            for a, b in zip((dH, Hn, mo), ref[4:]):
                assert a.tobytes() == b.tobytes()
