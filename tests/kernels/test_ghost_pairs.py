"""The compiled image-pair matching of the compatible energy's ghost pairs
(spheral._kernels._ghost_pairs) against a numpy reference (sorting and searchsorted)."""

import numpy as np
import pytest

import spheral as sph
from spheral._kernels import _ghost_pairs
from spheral.kernels import NBSpline
from spheral.physics.hydro._image_pairs import ghost_sets

try:
    from spheral.boundaries import PeriodicBoundary, ReflectingBoundary
    HAVE_BOUNDARIES = True
except ImportError:  # pragma: no cover - the package ships its boundaries
    HAVE_BOUNDARIES = False


def ref_image_pairs(pi, pj, internal, root, walls):
    """(flags, (k, i, g, c, g2)) by sorting: the first ghost in flat order per (set, root)."""
    n = internal.shape[0]
    internal = internal.astype(bool)
    gk = np.flatnonzero(~internal[pj])
    flags = np.zeros(pi.shape[0], dtype=np.int8)
    flags[gk] = 1
    empty = tuple(np.zeros(0, dtype=np.int64) for _ in range(5))
    gi, gj = pi[gk], pj[gk]
    walled = walls[gj] != 0
    k = gk[walled]
    if k.size == 0:
        return flags, empty
    i, g = gi[walled], gj[walled]
    gh = np.flatnonzero(walls != 0)
    sets, set_id = np.unique(walls[gh], return_inverse=True)
    c = root[g]
    through = np.searchsorted(sets, walls[g])
    gkey = set_id.astype(np.int64) * n + root[gh]
    order = np.argsort(gkey, kind="stable")
    gkey, gh = gkey[order], gh[order]
    want = through * n + i
    at = np.clip(np.searchsorted(gkey, want), 0, gkey.size - 1)
    g2 = gh[at]
    ok = (gkey[at] == want) & internal[c]
    k, i, g, c, g2 = k[ok], i[ok], g[ok], c[ok], g2[ok]
    pkey = np.sort(gi * n + gj)
    q = c * n + g2
    ok = pkey[np.clip(np.searchsorted(pkey, q), 0, pkey.size - 1)] == q
    return flags, (k[ok], i[ok], g[ok], c[ok], g2[ok])


def ref_flags(base, cand, x):
    k, i, g, c, g2 = cand
    d1 = np.einsum("ka,ka->k", x[i] - x[g], x[i] - x[g])
    d2 = np.einsum("ka,ka->k", x[c] - x[g2], x[c] - x[g2])
    ok = np.abs(d1 - d2) <= 1e-10 * np.maximum(d1, 1e-300)
    out = base.copy()
    out[k[ok]] = 0
    return out


def _compiled(pi, pj, internal, root, walls):
    flags = np.empty(pi.shape[0], dtype=np.int8)
    cand = _ghost_pairs.image_pairs(pi, pj, internal, root, walls, flags)
    return flags, cand


def _check(pi, pj, internal, root, walls, x):
    flags, cand = _compiled(pi, pj, internal, root, walls)
    rflags, rcand = ref_image_pairs(pi, pj, internal, root, walls)
    np.testing.assert_array_equal(flags, rflags)
    for a, b in zip(cand, rcand):
        np.testing.assert_array_equal(a, b)
    out = np.empty_like(flags)
    _ghost_pairs.ghost_pair_flags(flags, *cand, x, out)
    np.testing.assert_array_equal(out, ref_flags(rflags, rcand, x))
    return flags, cand, out


def test_synthetic_sets_duplicates_and_missing_images():
    """Random ghosts over several boundary sets, with duplicate (set, root) keys (the first
    ghost in flat order wins), ghosts of ghosts, ghosts without a set and pairs whose image
    is absent or at another separation."""
    rng = np.random.default_rng(11)
    ni, ng = 300, 900
    n = ni + ng
    internal = np.zeros(n, dtype=np.uint8)
    internal[:ni] = 1
    root = np.arange(n, dtype=np.int64)
    walls = np.zeros(n, dtype=np.int64)
    root[ni:] = rng.integers(0, ni, ng)
    walls[ni:] = rng.choice([1, 2, 3, 4, 6, 7, 1 << 40], ng)
    walls[ni + rng.integers(0, ng, 50)] = 0           # ghosts of no known boundary
    root[ni + rng.integers(0, ng, 20)] = ni + 3         # a root that is not internal
    # every internal node paired with ghosts, including the image of many pairs
    pi = rng.integers(0, ni, 20000)
    pj = rng.integers(0, n, 20000)
    keep = pi != pj
    pi, pj = pi[keep], pj[keep]
    key = np.unique(pi * n + pj)
    pi, pj = (key // n).astype(np.int64), (key % n).astype(np.int64)
    rng.shuffle(order := np.arange(pi.size))
    pi, pj = np.ascontiguousarray(pi[order]), np.ascontiguousarray(pj[order])
    x = rng.uniform(0.0, 1.0, (n, 3))
    # make some image pairs exact in separation
    flags, cand, _ = _check(pi, pj, internal, root, walls, x)
    assert cand[0].size > 100
    k, i, g, c, g2 = cand
    x[g2[::2]] = x[c[::2]] + (x[i[::2]] - x[g[::2]])
    _, _, out = _check(pi, pj, internal, root, walls, x)
    assert 0 < np.count_nonzero(out == 0) - np.count_nonzero(flags == 0) < k.size


def test_no_ghosts_and_no_pairs():
    internal = np.ones(5, dtype=np.uint8)
    root = np.arange(5, dtype=np.int64)
    walls = np.zeros(5, dtype=np.int64)
    pi = np.array([0, 1, 2], dtype=np.int64)
    pj = np.array([1, 2, 3], dtype=np.int64)
    flags, cand, out = _check(pi, pj, internal, root, walls, np.zeros((5, 2)))
    assert not flags.any() and cand[0].size == 0
    e = np.zeros(0, dtype=np.int64)
    flags, cand, out = _check(e, e, internal, root, walls, np.zeros((5, 2)))
    assert flags.size == 0 and cand[0].size == 0


def test_shape_errors():
    e = np.zeros(3, dtype=np.int64)
    with pytest.raises(ValueError):
        _ghost_pairs.image_pairs(e, e[:2], np.ones(3, np.uint8), e, e, np.empty(3, np.int8))
    with pytest.raises(ValueError):
        _ghost_pairs.image_pairs(e, e, np.ones(4, np.uint8), e, e, np.empty(3, np.int8))


@pytest.mark.skipif(not HAVE_BOUNDARIES, reason="needs spheral.boundaries")
@pytest.mark.parametrize("case", ["octant", "periodic-wall-2d"])
def test_hydro_flags_match_reference(case):
    """The hydro package's flags on real ghost sets (walls, edges, corners; a periodic seam
    with a wall; two node lists), on a jittered lattice with varying h, where some image
    pairs are missing, and again after the nodes move."""
    from spheral.physics.hydro import SPH
    from spheral.boundaries import refresh_ghosts
    from spheral.physics.hydro._layout import Layout

    rng = np.random.default_rng(3)
    dim = 3 if case == "octant" else 2
    n = 9 if dim == 3 else 14
    W = NBSpline(5, dim)
    dx = 1.0 / n
    axes = [(np.arange(n) + 0.5) * dx] * dim
    x = np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)
    x = x + rng.uniform(-0.1, 0.1, x.shape) * dx
    halves = [x] if dim == 3 else [x[x[:, 0] < 0.5], x[x[:, 0] >= 0.5]]
    lists = []
    for k, xs in enumerate(halves):
        nl = sph.FluidNodeList(f"gas{k}", n=xs.shape[0], dim=dim, eos=sph.GammaLawGas(5.0 / 3.0),
                               n_per_h=1.35, kernel_extent=W.kernel_extent)
        nl.position.values[...] = xs
        nl.mass[:] = dx ** dim
        nl.mass_density[:] = 1.0
        h = 1.35 * dx * rng.uniform(0.8, 1.25, xs.shape[0])
        nl.H.values[...] = np.eye(dim)[None] / h[:, None, None]
        lists.append(nl)
    db = sph.DataBase(lists)
    if case == "octant":
        walls = [ReflectingBoundary(point=(0.0,) * 3, normal=tuple(np.eye(3)[a])) for a in range(3)]
    else:
        walls = [PeriodicBoundary((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (-1.0, 0.0)),
                 ReflectingBoundary(point=(0.0, 0.0), normal=(0.0, 1.0))]
    hydro = SPH(db, W)
    for b in walls:
        hydro.append_boundary(b)
    refresh_ghosts(db, walls)
    lay = Layout(db, db.update_connectivity_map())
    pi, pj = lay.pairs()

    internal, root, wmask = ghost_sets(lay, hydro.boundaries)
    assert len(set(wmask[wmask != 0].tolist())) >= (7 if dim == 3 else 3)
    rflags, rcand = ref_image_pairs(pi, pj, internal, root, wmask)
    assert rcand[0].size > 0

    got = hydro._unpaired_ghost_pairs(db, lay, pi, pj)
    want = ref_flags(rflags, rcand, lay.gather("position"))
    np.testing.assert_array_equal(got, want)
    # move a third of the nodes a little (the ghosts stay): the cached candidates, fresh
    # separations, some image pairs no longer matching
    for nl in lists:
        moved = rng.uniform(size=nl.n_internal) < 1.0 / 3.0
        nl.position.values[moved] += rng.uniform(-0.01, 0.01, (moved.sum(), dim)) * dx
    got = hydro._unpaired_ghost_pairs(db, lay, pi, pj)
    np.testing.assert_array_equal(got, ref_flags(rflags, rcand, lay.gather("position")))
    assert np.count_nonzero(want) < np.count_nonzero(got) < np.count_nonzero(rflags)
