"""The fused node-level passes of the SPH package against their numpy references.

* the density pass evaluating the EOS (``density_nodes(..., eos=form, ...)``) against
  ``eos.pressure`` / ``eos.sound_speed`` of the density it writes, bit for bit;
* the accumulators zeroed by the pair passes themselves (``zero=True``) whatever they held;
* the compatible-energy pass applying the increment of a single node list, with its
  "nothing written if any result is non-finite" guarantee;
* the EOS policies' check-then-write kernels (``_eos.update_pressure`` /
  ``update_sound_speed``) against the EOS methods, and their atomicity;
* ``EquationOfState.fused_form``: None for a plugin EOS and for a subclass that redefines
  the pressure or the sound speed, whose SPH results then come from the generic path.
"""

import numpy as np
import pytest

import spheral as sph
from spheral._kernels import _eos, _sph
from spheral._kernels import _policy_ops as _ops
from spheral.eos import EquationOfState, GammaLawGas, IsothermalGas

EOSES = [
    GammaLawGas(5.0 / 3.0),
    GammaLawGas(1.4, min_pressure=0.05, max_pressure=0.6),
    IsothermalGas(0.7),
    IsothermalGas(1.3, min_pressure=0.6, max_pressure=2.0),
]
EOS_IDS = ["gamma", "gamma limited", "isothermal", "isothermal limited"]


def _bits_equal(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))


def _numpy_eos(eos, rho, eps):
    """Pressure and sound speed of the two gases written out in numpy (the reference)."""
    with np.errstate(invalid="ignore"):
        if isinstance(eos, GammaLawGas):
            g = eos.gamma
            P = np.clip((rho * eps) * (g - 1.0), eos.min_pressure, eos.max_pressure)
            c = np.sqrt(np.maximum(eps, 0.0) * (g * (g - 1.0)))
        else:
            P = np.clip(rho * (eos.cs * eos.cs), eos.min_pressure, eos.max_pressure)
            c = np.full(np.shape(rho), eos.cs)
    return P, c


def _edge_eps(n, rng):
    """Specific energies with NaN, +-inf, -0.0 and negative values among ordinary ones."""
    eps = rng.normal(loc=0.5, size=n)
    eps[::17] = np.nan
    eps[3], eps[4], eps[5], eps[6] = -0.0, np.inf, -np.inf, 0.0
    return eps


def _density_inputs(dim, n, seed):
    rng = np.random.default_rng(seed)
    H = np.eye(dim)[None] * rng.uniform(1.0, 3.0, (n, 1, 1))
    m = rng.uniform(0.5, 1.5, n)
    rho_pairs = rng.uniform(0.0, 2.0, n)
    wsum = rng.uniform(0.0, 2.0, n)
    ewsum = -rng.uniform(0.0, 2.0, n)
    return rng, H.reshape(n, dim * dim), m, rho_pairs, wsum, ewsum


@pytest.mark.parametrize("eos", EOSES, ids=EOS_IDS)
@pytest.mark.parametrize("dim", [1, 2, 3])
def test_density_pass_eos_matches_the_eos_methods_bit_for_bit(eos, dim):
    n, start, cnt, w0, lo, hi = 90, 20, 60, 0.4, 0.3, 2.5
    rng, H, m, rho_pairs, wsum, ewsum = _density_inputs(dim, n, 3 + dim)
    eps = _edge_eps(cnt, rng)
    rho0, om0 = np.empty(cnt), np.empty(cnt)
    _sph.density_nodes(start, cnt, dim, w0, m, H, rho_pairs, wsum, ewsum, lo, hi, True, True,
                       rho0, om0)
    rho, om = np.full(cnt, -7.0), np.full(cnt, -7.0)
    P, cs = np.full(cnt, -7.0), np.full(cnt, -7.0)
    form = eos.fused_form()
    assert form is not None
    _sph.density_nodes(start, cnt, dim, w0, m, H, rho_pairs, wsum, ewsum, lo, hi, True, True,
                       rho, om, form, eps, P, cs)
    # density and Omega as without the EOS; P and c as the EOS methods give them
    assert _bits_equal(rho, rho0) and _bits_equal(om, om0)
    assert np.any(rho == hi) or np.any(rho == lo)
    with np.errstate(invalid="ignore"):
        ref_P = eos.pressure(rho, eps)
        ref_c = eos.sound_speed(rho, eps)
    assert _bits_equal(P, ref_P)
    assert _bits_equal(cs, ref_c)
    np_P, np_c = _numpy_eos(eos, rho, eps)
    assert _bits_equal(P, np_P) and _bits_equal(cs, np_c)
    if eos.min_pressure > -np.inf:
        assert np.any(P == eos.min_pressure) or np.any(P == eos.max_pressure)


def test_density_pass_eos_arguments_are_checked():
    dim, n = 1, 10
    rng, H, m, rho_pairs, wsum, ewsum = _density_inputs(dim, n, 1)
    out = [np.empty(n) for _ in range(4)]
    form = GammaLawGas(1.4).fused_form()
    with pytest.raises(ValueError, match="unknown equation-of-state form"):
        _sph.density_nodes(0, n, dim, 0.4, m, H, rho_pairs, wsum, ewsum, 0.0, 9.0, True, True,
                           out[0], out[1], (7,) + form[1:], np.ones(n), out[2], out[3])
    with pytest.raises(ValueError, match="needs do_rho"):
        _sph.density_nodes(0, n, dim, 0.4, m, H, rho_pairs, wsum, ewsum, 0.0, 9.0, False, True,
                           out[0], out[1], form, np.ones(n), out[2], out[3])
    with pytest.raises(ValueError, match="needs eps"):
        _sph.density_nodes(0, n, dim, 0.4, m, H, rho_pairs, wsum, ewsum, 0.0, 9.0, True, True,
                           out[0], out[1], form, None, out[2], out[3])
    with pytest.raises(ValueError, match="cs_out"):
        _sph.density_nodes(0, n, dim, 0.4, m, H, rho_pairs, wsum, ewsum, 0.0, 9.0, True, True,
                           out[0], out[1], form, np.ones(n), out[2], out[3][:-1])


def _pairs(n, rng, frac=0.3):
    pi, pj = np.triu_indices(n, 1)
    keep = rng.uniform(size=pi.size) < frac
    return np.ascontiguousarray(pi[keep], np.int64), np.ascontiguousarray(pj[keep], np.int64)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_pair_passes_zero_their_accumulators_themselves(dim):
    from spheral.kernels import WendlandC4

    kernel = WendlandC4(dim)
    n = 50
    rng = np.random.default_rng(70 + dim)
    x = rng.uniform(0.0, 1.0, (n, dim))
    H = (np.eye(dim)[None] * rng.uniform(2.0, 4.0, (n, 1, 1))).reshape(n, dim * dim)
    m, rho = rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 1.5, n)
    lid = (np.arange(n) >= 30).astype(np.int64)
    pi, pj = _pairs(n, rng)
    # any pair order: the passes clear each node just before its first sum
    perm = rng.permutation(pi.size)
    pi, pj = np.ascontiguousarray(pi[perm]), np.ascontiguousarray(pj[perm])
    args = (pi, pj, dim, kernel.kind, kernel.norm, x, H, m, lid)
    ref = [np.zeros(n) for _ in range(3)]
    _sph.density_sum(*args, *ref, scatter=True)
    got = [np.full(n, v) for v in (np.nan, 3.0, -np.inf)]
    _sph.density_sum(*args, *got, scatter=True, zero=True)
    assert all(_bits_equal(a, b) for a, b in zip(got, ref))
    ref_m = np.zeros(n)
    _sph.zeroth_moment_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, rho, lid, ref_m)
    got_m = np.full(n, np.nan)
    _sph.zeroth_moment_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, rho, lid, got_m,
                           zero=True)
    assert _bits_equal(got_m, ref_m) and ref_m.max() > 0.0
    # no pairs: zeroed all the same
    none = np.zeros(0, np.int64)
    got_m[:] = np.nan
    _sph.zeroth_moment_sum(none, none, dim, kernel.kind, kernel.norm, x, H, m, rho, lid, got_m,
                           zero=True)
    assert np.all(got_m == 0.0)
    for a in got:
        a[:] = np.nan
    _sph.density_sum(none, none, dim, kernel.kind, kernel.norm, x, H, m, lid, *got, zero=True)
    assert all(np.all(a == 0.0) for a in got)


def _energy_problem(dim, n, seed):
    rng = np.random.default_rng(seed)
    pi, pj = _pairs(n, rng)
    m, r0 = rng.uniform(0.5, 1.5, n), rng.normal(size=n)
    v, a_tot = rng.normal(size=(n, dim)), rng.normal(size=(n, dim))
    pacc = rng.normal(size=(pi.size, dim))
    local = (rng.uniform(size=pi.size) < 0.2).astype(np.int8)
    return rng, (pi, pj, dim, m, v, a_tot, r0, pacc, local, 0.013)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_compatible_energy_applies_the_increment_of_one_list(dim):
    n, n_int, mult = 60, 45, 0.026
    rng, args = _energy_problem(dim, n, 90 + dim)
    rate = np.zeros(n)
    assert _sph.compatible_energy(*args, rate) == -1
    eps0 = rng.uniform(1.0, 2.0, n_int)
    ref = eps0.copy()
    assert _ops.increment(ref, rate[:n_int], mult) == -1     # the policy's increment
    eps = eps0.copy()
    got_rate = np.full(n, np.nan)
    assert _sph.compatible_energy(*args, got_rate, zero=True, eps=eps, multiplier=mult) == -1
    assert _bits_equal(got_rate, rate)
    assert _bits_equal(eps, ref) and not np.array_equal(eps, eps0)
    assert _bits_equal(eps, eps0 + mult * rate[:n_int])          # the numpy increment
    # a non-finite result anywhere: nothing written, the first bad node named
    pi = args[0]
    bad_pair = int(np.flatnonzero(pi == 7)[0])
    args[7][bad_pair] = np.inf
    eps = eps0.copy()
    bad = _sph.compatible_energy(*args, got_rate, zero=True, eps=eps, multiplier=mult)
    first = int(np.flatnonzero(~np.isfinite(eps0 + mult * got_rate[:n_int]))[0])
    assert bad == first <= 7
    assert _bits_equal(eps, eps0)
    with pytest.raises(ValueError, match="eps has"):
        _sph.compatible_energy(*args, got_rate, eps=np.ones(n + 1))


@pytest.mark.parametrize("dim", [1, 3])
def test_compatible_energy_zeroes_its_rates_in_any_pair_order(dim):
    n = 70
    rng, args = _energy_problem(dim, n, 95 + dim)
    perm = rng.permutation(args[0].size)
    pi, pj = (np.ascontiguousarray(a[perm]) for a in args[:2])
    args = (pi, pj) + args[2:7] + (np.ascontiguousarray(args[7][perm]),
                                   np.ascontiguousarray(args[8][perm]), args[9])
    ref = np.zeros(n)
    _sph.compatible_energy(*args, ref)
    got = np.full(n, np.nan)
    _sph.compatible_energy(*args, got, zero=True)
    assert _bits_equal(got, ref) and np.count_nonzero(ref) > n // 2
    none = np.zeros(0, np.int64)
    got[:] = np.nan
    _sph.compatible_energy(none, none, dim, *args[3:7], np.zeros((0, dim)), np.zeros(0, np.int8),
                           args[9], got, zero=True)
    assert np.all(got == 0.0)


@pytest.mark.parametrize("eos", EOSES, ids=EOS_IDS)
def test_eos_policy_kernels_match_the_eos_and_keep_the_field_on_failure(eos):
    rng = np.random.default_rng(5)
    n = 203                         # not a multiple of the check's eight chains
    rho = rng.uniform(0.1, 2.0, n)
    eps = rng.normal(loc=0.5, size=n)
    eps[7] = -0.0
    form = eos.fused_form()
    P, c = np.full(n, -1.0), np.full(n, -1.0)
    assert _eos.update_pressure(form, rho, eps, P) == -1
    assert _eos.update_sound_speed(form, eps, c) == -1
    assert _bits_equal(P, eos.pressure(rho, eps))
    assert _bits_equal(c, eos.sound_speed(rho, eps))
    np_P, np_c = _numpy_eos(eos, rho, eps)
    assert _bits_equal(P, np_P) and _bits_equal(c, np_c)
    if eos.min_pressure > -np.inf:
        assert np.any(P == eos.min_pressure) and np.any(P == eos.max_pressure)
    keep_P, keep_c = P.copy(), c.copy()
    eps[150] = np.nan
    rho[180] = np.inf
    with np.errstate(invalid="ignore"):
        ref_P = eos.pressure(rho, eps)
        ref_c = eos.sound_speed(rho, eps)
    bad_P = np.flatnonzero(~np.isfinite(ref_P))
    bad_c = np.flatnonzero(~np.isfinite(ref_c))
    got = _eos.update_pressure(form, rho, eps, P)
    assert got == (bad_P[0] if bad_P.size else -1)
    assert _bits_equal(P, keep_P if bad_P.size else ref_P)
    got = _eos.update_sound_speed(form, eps, c)
    assert got == (bad_c[0] if bad_c.size else -1)
    assert _bits_equal(c, keep_c if bad_c.size else ref_c)
    if isinstance(eos, GammaLawGas):
        assert bad_c.size and bad_c[0] == 150
        if eos.max_pressure == np.inf:
            assert bad_P.size and bad_P[0] == 150
    with pytest.raises(ValueError, match="size mismatch"):
        _eos.update_pressure(form, rho[:-1], eps, P)
    with pytest.raises(ValueError, match="unknown equation-of-state form"):
        _eos.update_sound_speed((0,) + form[1:], eps, c)


class _Stiffened(GammaLawGas):
    """A plugin EOS reusing the gamma-law code with its own pressure."""

    def pressure(self, rho, eps, out=None):
        out = super().pressure(rho, eps, out=out)
        out -= 0.1
        return out


class _PlainGas(EquationOfState):
    """A plugin EOS written from scratch, the gamma law in numpy."""

    def __init__(self, gamma):
        super().__init__()
        self.gamma = gamma

    def pressure(self, rho, eps, out=None):
        return np.multiply(np.multiply(rho, eps), self.gamma - 1.0, out=out)

    def sound_speed(self, rho, eps, out=None):
        r = np.multiply(np.maximum(eps, 0.0), self.gamma * (self.gamma - 1.0), out=out)
        return np.sqrt(r, out=r)

    def specific_thermal_energy(self, rho, pressure, out=None):
        return np.divide(pressure, np.multiply(rho, self.gamma - 1.0), out=out)

    def temperature(self, rho, eps, out=None):
        return np.multiply(eps, 1.0, out=out)

    def gamma_of(self, rho, eps, out=None):
        return np.full(np.shape(rho), self.gamma)

    def dp_deps(self, rho, eps, out=None):
        return np.multiply(rho, self.gamma - 1.0, out=out)

    def dp_drho(self, rho, eps, out=None):
        return np.multiply(eps, self.gamma - 1.0, out=out)


def test_fused_form_only_for_the_compiled_forms():
    assert GammaLawGas(1.4).fused_form()[0] == _eos.GAMMA_LAW
    assert IsothermalGas(2.0).fused_form() == (_eos.ISOTHERMAL, 4.0, 2.0, -np.inf, np.inf)
    assert _Stiffened(1.4).fused_form() is None
    assert _PlainGas(1.4).fused_form() is None


def _run(eos_factory, steps=3):
    from spheral.integrators.synchronous_rk2 import SynchronousRK2
    from spheral.kernels import WendlandC4
    from spheral.physics.hydro import SPH

    W = WendlandC4(1)
    rng = np.random.default_rng(12)
    n = 80
    dx = 1.0 / n
    nl = sph.FluidNodeList("gas", n=n, dim=1, eos=eos_factory(), n_per_h=4.01,
                           kernel_extent=W.kernel_extent)
    nl.position.values[:, 0] = (np.arange(n) + 0.5 + rng.uniform(-0.1, 0.1, n)) * dx
    nl.velocity.values[:, 0] = rng.normal(scale=0.1, size=n)
    nl.mass[:] = dx
    nl.mass_density[:] = 1.0
    nl.specific_thermal_energy[:] = rng.uniform(1.0, 2.0, n)
    nl.H.values[...] = 1.0 / (4.01 * dx)
    db = sph.DataBase([nl])
    hydro = SPH(db, W)
    for p in hydro.pre_subpackages() + [hydro] + hydro.post_subpackages():
        p.initialize_problem_startup(db)
    integ = SynchronousRK2(db, [hydro], dt_max=1e-3)
    for _ in range(steps):
        integ.step(1.0)
    return {"rho": nl.mass_density.values.copy(), "eps": nl.specific_thermal_energy.values.copy(),
            "v": nl.velocity.values.copy(), "P": hydro.pressure(nl).values.copy(),
            "cs": hydro.sound_speed(nl).values.copy()}


def test_sph_with_a_plugin_eos_takes_the_generic_path_to_the_same_bits():
    """A plugin gas with the gamma law's formulas (no fused form) evolves exactly as the
    built-in GammaLawGas (fused into the density pass and the policies)."""
    fused = _run(lambda: GammaLawGas(1.4))
    generic = _run(lambda: _PlainGas(1.4))
    for key in fused:
        assert np.all(np.isfinite(fused[key])), key
        assert _bits_equal(fused[key], generic[key]), key


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_smoothing_pass_without_the_change_measure_writes_the_same(dim):
    """The derivative evaluation does not ask for max |h change|: the outputs are the same
    bits, the change is reported as 0."""
    from spheral._kernels import _smoothing
    from spheral.kernels import WendlandC4
    from spheral.physics.smoothing_scale import _MomentTable

    rng = np.random.default_rng(30 + dim)
    n, n_per_h = 300, 1.4
    H = (np.eye(dim)[None] * rng.uniform(2.0, 6.0, (n, 1, 1))).reshape(n, dim * dim)
    grad = rng.normal(size=(n, dim * dim))
    table = _MomentTable(WendlandC4(dim))
    tab = table.compiled(4.0 * n_per_h)
    psi = rng.uniform(0.2, 1.5, n) * float(np.interp(n_per_h, table.n, table.s))
    outs = []
    for measure in (True, False):
        dH, Hn, mo = np.empty((n, dim * dim)), np.empty((n, dim * dim)), np.empty(n)
        bad, change = _smoothing.smoothing_nodes(0, n, dim, H, grad, psi, *tab, n_per_h, 0.01,
                                                 10.0, dH, Hn, mo, measure_change=measure)
        assert bad == -1
        outs.append((change, dH, Hn, mo))
    (c1, *a), (c0, *b) = outs
    tr0, tr1 = H[:, ::dim + 1].sum(axis=1), a[1][:, ::dim + 1].sum(axis=1)
    assert c1 == pytest.approx(np.max(np.abs(tr1 / tr0 - 1.0)), rel=1e-12) and c1 > 0.0
    assert c0 == 0.0
    assert all(_bits_equal(x, y) for x, y in zip(a, b))


def test_layouts_share_one_read_only_list_id_per_set_of_sizes():
    from spheral.physics.hydro._layout import Layout

    lists = [sph.FluidNodeList(f"g{k}", n=3 + k, dim=1, eos=GammaLawGas(1.4)) for k in range(2)]
    db = sph.DataBase(lists)
    a, b = Layout(db, None), Layout(db, None)
    np.testing.assert_array_equal(a.list_id, [0, 0, 0, 1, 1, 1, 1])
    assert a.list_id is b.list_id and not a.list_id.flags.writeable
    lists[1].set_ghost_count(2)                       # other sizes: other ids
    c = Layout(db, None)
    np.testing.assert_array_equal(c.list_id, [0, 0, 0] + [1] * 6)


def test_ghost_pair_flags_kept_per_layout_follow_the_positions():
    """The image-pair matching is kept for a layout; the separation check is redone at
    every call, and the flags equal those of a package that has seen nothing before."""
    from spheral.boundaries import ReflectingBoundary
    from spheral.kernels import NBSpline
    from spheral.physics.hydro import SPH
    from spheral.boundaries import refresh_ghosts
    from spheral.physics.hydro._layout import Layout

    W = NBSpline(5, 1)
    n = 30
    dx = 1.0 / n
    nodes = sph.FluidNodeList("gas", n=n, dim=1, eos=GammaLawGas(5.0 / 3.0), n_per_h=1.35,
                              kernel_extent=W.kernel_extent)
    nodes.position.values[:, 0] = (np.arange(n) + 0.5) * dx
    nodes.mass[:] = dx
    nodes.mass_density[:] = 1.0
    nodes.H.values[...] = 1.0 / (1.35 * dx)
    db = sph.DataBase([nodes])
    walls = [ReflectingBoundary(point=(0.0,), normal=(1.0,)),
             ReflectingBoundary(point=(1.0,), normal=(-1.0,))]

    def fresh(lay, pi, pj):
        other = SPH(db, W)
        for b in walls:
            other.append_boundary(b)
        return other._unpaired_ghost_pairs(db, lay, pi, pj)

    hydro = SPH(db, W)
    for b in walls:
        hydro.append_boundary(b)
    refresh_ghosts(db, walls)
    lay = Layout(db, db.update_connectivity_map())
    pi, pj = lay.pairs()
    first = hydro._unpaired_ghost_pairs(db, lay, pi, pj)
    assert np.any(pj >= n) and not np.any(first)
    # move one internal node near the wall (ghosts stay): its ghost pairs lose their images
    nodes.position.values[1, 0] += 0.05 * dx
    moved = hydro._unpaired_ghost_pairs(db, lay, pi, pj)
    assert np.any(moved)
    np.testing.assert_array_equal(moved, fresh(lay, pi, pj))
    nodes.position.values[1, 0] -= 0.05 * dx
    np.testing.assert_array_equal(hydro._unpaired_ghost_pairs(db, lay, pi, pj), first)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_density_pass_hands_det_h_to_the_node_pass(dim):
    """det H from the pair pass (``det_out``) in the node pass gives the density of H."""
    from spheral.kernels import WendlandC4

    kernel = WendlandC4(dim)
    n = 40
    rng = np.random.default_rng(60 + dim)
    x = rng.uniform(0.0, 1.0, (n, dim))
    A = rng.normal(scale=0.3, size=(n, dim, dim))
    H = (np.eye(dim)[None] * 3.0 + np.einsum("kab,kcb->kac", A, A)).reshape(n, dim * dim)
    m = rng.uniform(0.5, 1.5, n)
    lid = np.zeros(n, np.int64)
    for pi, pj in (_pairs(n, rng), (np.zeros(0, np.int64), np.zeros(0, np.int64))):
        sums = [np.empty(n) for _ in range(3)]
        det = np.full(n, np.nan)
        _sph.density_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, lid, *sums,
                         scatter=True, zero=True, det_out=det)
        np.testing.assert_allclose(det, np.linalg.det(H.reshape(n, dim, dim)), rtol=1e-13)
        outs = []
        for kw in ({}, {"det": det}):
            rho, om = np.empty(n - 5), np.empty(n - 5)
            _sph.density_nodes(5, n - 5, dim, 0.4, m, H if not kw else np.zeros((0, dim * dim)),
                               *sums, 0.0, 50.0, True, True, rho, om, **kw)
            outs.append((rho, om))
        assert all(_bits_equal(a, b) for a, b in zip(*outs))
    with pytest.raises(ValueError, match="det_out"):
        _sph.density_sum(pi, pj, dim, kernel.kind, kernel.norm, x, H, m, lid, *sums,
                         det_out=np.empty(n - 1))


def test_compatible_energy_policy_of_one_list_is_atomic():
    """One node list: the increment is applied by the pair pass; a non-finite result is an
    error naming the node list, and the energies are left as they were."""
    from test_pair_loop import evaluated_energy_policy

    db, state, derivs, key, policy = evaluated_energy_policy(two_lists=False)
    nl = db.node_lists[0]
    eps0 = nl.specific_thermal_energy.values.copy()
    pairs = derivs["pair-wise accelerations"]
    saved = pairs.values[3].copy()
    pairs.values[3] = np.nan
    with pytest.raises(sph.NonFiniteError, match="node list 'gas0'"):
        policy.update(key, state, derivs, 1e-3, 0.0, 1e-3)
    assert _bits_equal(nl.specific_thermal_energy.values, eps0)
    pairs.values[3] = saved
    policy.update(key, state, derivs, 1e-3, 0.0, 1e-3)
    new = nl.specific_thermal_energy.values
    assert np.all(np.isfinite(new)) and not np.array_equal(new, eps0)


class _DuckGas:
    """An EOS that only has the two methods the hydro package calls (no base class)."""

    def __init__(self, gamma):
        self._gas = _PlainGas(gamma)

    def pressure(self, rho, eps, out=None):
        return self._gas.pressure(rho, eps, out=out)

    def sound_speed(self, rho, eps, out=None):
        return self._gas.sound_speed(rho, eps, out=out)


def test_sph_with_a_duck_typed_eos_takes_the_generic_path_to_the_same_bits():
    fused = _run(lambda: GammaLawGas(1.4))
    duck = _run(lambda: _DuckGas(1.4))
    for key in fused:
        assert _bits_equal(fused[key], duck[key]), key


@pytest.mark.parametrize("make_eos", [lambda: GammaLawGas(1.4), lambda: _PlainGas(1.4),
                                      lambda: IsothermalGas(1.2, max_pressure=1.5)],
                         ids=["fused", "generic", "isothermal fused"])
@pytest.mark.parametrize("policy", ["PressurePolicy", "SoundSpeedPolicy"])
def test_eos_policies_fused_and_generic_agree_and_keep_the_field(make_eos, policy):
    from spheral.physics.hydro import policies

    nl = sph.FluidNodeList("gas", n=37, dim=1, eos=make_eos())
    rng = np.random.default_rng(4)
    nl.mass_density[:] = rng.uniform(0.5, 2.0, 37)
    nl.specific_thermal_energy[:] = rng.normal(loc=1.0, size=37)
    target = sph.Field("pressure" if policy == "PressurePolicy" else "sound speed", nl)
    state = sph.State()
    state.enroll(nl.mass_density)
    state.enroll(nl.specific_thermal_energy)
    state.enroll(target, getattr(policies, policy)())
    state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)
    rho, eps = nl.mass_density.values, nl.specific_thermal_energy.values
    # the plugin gas has the gamma law's formulas: all agree with the numpy reference
    ref = nl.eos if isinstance(nl.eos, IsothermalGas) else GammaLawGas(1.4)
    want = _numpy_eos(ref, rho, eps)[0 if policy == "PressurePolicy" else 1]
    assert _bits_equal(target.values, want)
    good = target.values.copy()
    nl.specific_thermal_energy[20] = np.nan
    nl.mass_density[20] = np.inf
    if isinstance(nl.eos, IsothermalGas) and policy == "SoundSpeedPolicy":
        state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)     # c does not depend on them
        assert _bits_equal(target.values, good)
        return
    if isinstance(nl.eos, IsothermalGas):
        nl.mass_density[20] = np.nan
    with pytest.raises(sph.NonFiniteError, match=r"node list 'gas'.*first indices \[20\]"):
        state.update(sph.StateDerivatives(), 0.1, 0.0, 0.1)
    assert _bits_equal(target.values, good)
