"""The Cython pair search against numpy brute force and cKDTree ground truth."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import spheral as sph
from spheral.neighbors import morton_order, neighbor_pairs
from spheral.neighbors.search import FlatNodes, find_pairs, release_workspace

from _neighbor_reference import (as_set, brute_pairs, clustered, isotropic_H, kdtree_pairs,
                                 lattice, morton_keys, random_spd_H, single_grid_tests)

N_BY_DIM = {1: 3000, 2: 3000, 3: 2500}


def _flat(x, H, ext):
    n, dim = x.shape
    return FlatNodes(np.ascontiguousarray(x), np.ascontiguousarray(H.reshape(n, dim * dim)),
                     np.array([0, n], np.int64), np.array([n], np.int64),
                     np.array([0], np.int64), np.array([float(ext)]), ("pts",), dim)


def _points(kind, dim, rng):
    n = N_BY_DIM[dim]
    if kind == "random":
        x = rng.random((n, dim))
        h = np.full(n, 1.3 * n ** (-1.0 / dim))
    elif kind == "clustered":
        x, h = clustered(rng, n, dim, width=0.003)
    else:
        m = int(round(n ** (1.0 / dim)))
        x = lattice(m, dim)
        h = np.full(x.shape[0], 1.2345 / m)
    return x, h


@pytest.mark.parametrize("kind", ["random", "clustered", "lattice"])
def test_pairs_equal_kdtree_ground_truth(kind, dim, rng):
    x, h = _points(kind, dim, rng)
    H = isotropic_H(h, dim)
    i, j = neighbor_pairs(x, H)
    ri, rj = kdtree_pairs(x, H, np.full(x.shape[0], 2.0))
    assert i.size == ri.size > 0
    assert np.array_equal(i, ri) and np.array_equal(j, rj)


@pytest.mark.parametrize("kind, dense", [("random", True), ("lattice", True), ("clustered", False)])
def test_cell_table_follows_the_spread_of_h(kind, dense, dim, rng):
    # one level (uniform h) uses the dense Morton cell table, several levels one box or
    # hashed table per level; both give the ground truth
    x, h = _points(kind, dim, rng)
    H = isotropic_H(h, dim)
    i, j, _, info = find_pairs(_flat(x, H, 2.0))
    assert info["dense_cells"] == dense
    assert (info["levels"] == 1) == dense
    if not dense:
        assert 0 < info["box_levels"] + info["hashed_levels"] <= info["levels"]
    ri, rj = kdtree_pairs(x, H, np.full(x.shape[0], 2.0))
    assert np.array_equal(i, ri) and np.array_equal(j, rj)


def test_larger_sets_equal_kdtree_over_many_pair_blocks(dim, rng):
    # enough pairs for many owner blocks and the streaming output; the reference is
    # cKDTree's query_pairs at the (uniform) support
    n = {1: 100_000, 2: 25_000, 3: 12_000}[dim]
    x = rng.random((n, dim))
    h = 1.51 * n ** (-1.0 / dim)
    i, j, ptr, info = find_pairs(_flat(x, isotropic_H(np.full(n, h), dim), 2.0))
    ref = cKDTree(x).query_pairs(2.0 * h, output_type="ndarray")
    ref = ref[np.lexsort((ref[:, 1], ref[:, 0]))]
    assert info["pair_blocks"] > 1 and info["pairs"] >= 2**18
    assert np.array_equal(i, ref[:, 0]) and np.array_equal(j, ref[:, 1])
    assert np.array_equal(ptr, np.searchsorted(i, np.arange(n + 1)))


def test_pair_pool_grows_past_its_estimate(rng):
    # A tight cluster on a cell corner is split over eight cells, so the cell populations
    # under-estimate its pairs and the pair buckets outgrow the pool reserved for them
    # in the middle of the search.
    release_workspace()
    h = 0.05
    corner = np.full(3, 4.0 * h)             # a corner of the grid (cells of side ~2h)
    x = np.vstack([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]],          # fix the grid origin
                   corner + (rng.random((400, 3)) - 0.5) * 0.002,
                   rng.random((300, 3))])
    H = isotropic_H(np.full(x.shape[0], h), 3)
    i, j, _, info = find_pairs(_flat(x, H, 2.0))
    assert info["pool_growths"] >= 1
    ri, rj = kdtree_pairs(x, H, np.full(x.shape[0], 2.0))
    assert np.array_equal(i, ri) and np.array_equal(j, rj)


def test_pairs_equal_bruteforce_with_anisotropic_H(dim, rng):
    n = 700
    x = rng.random((n, dim))
    H = random_spd_H(rng, n, dim, 0.02, 0.12)
    H[::3] = isotropic_H(rng.uniform(0.02, 0.1, size=H[::3].shape[0]), dim)  # mixed
    i, j = neighbor_pairs(x, H, kernel_extent=2.0)
    bi, bj = brute_pairs(x, H, np.full(n, 2.0))
    assert as_set(i, j) == as_set(bi, bj)
    assert i.size == bi.size


def test_output_sorted_unique_and_oriented(dim, rng):
    x, h = _points("clustered", dim, rng)
    i, j = neighbor_pairs(x, h=h)
    assert np.all(i < j)
    order = np.lexsort((j, i))
    assert np.array_equal(order, np.arange(i.size))
    key = i * x.shape[0] + j
    assert np.unique(key).size == key.size


def test_result_independent_of_input_order(dim, rng):
    x, h = _points("clustered", dim, rng)
    i, j = neighbor_pairs(x, h=h)
    p = rng.permutation(x.shape[0])
    pi, pj = neighbor_pairs(x[p], h=h[p])
    assert as_set(p[pi], p[pj]) == as_set(i, j)


def test_strongly_varying_h_needs_no_quadratic_work(rng):
    # dense blobs of small-h nodes in a sparse background: more than 100:1 in h. A single
    # grid keyed by the largest support puts whole blobs into a few cells, so its work grows
    # with the square of the blob population; the multi-level grid's grows linearly.
    work, naive = [], []
    for n in (10000, 40000):
        x, h = clustered(rng, n, 3, width=0.002)
        assert h.max() / h.min() > 100.0
        H = isotropic_H(h, 3)
        i, j, _, info = find_pairs(_flat(x, H, 2.0))
        assert info["levels"] >= 7
        # cells of a level are at most twice a member's support (8x the volume in 3D) and
        # a uniform distribution needs ~5 tests per pair: a bounded multiple of the pairs
        assert info["tests"] < 60 * (info["pairs"] + n)
        work.append(info["tests"])
        naive.append(single_grid_tests(x, 2.0 * h))
        if n == 10000:
            ri, rj = kdtree_pairs(x, H, np.full(n, 2.0))
            assert np.array_equal(i, ri) and np.array_equal(j, rj)
    assert naive[1] / naive[0] > 10.0
    assert work[1] / work[0] < 5.0


def test_work_is_linear_in_n(rng):
    tests = []
    for n in (4000, 16000):
        x = rng.random((n, 2))
        _, _, _, info = find_pairs(_flat(x, isotropic_H(np.full(n, 1.3 / np.sqrt(n)), 2), 2.0))
        tests.append(info["tests"] / n)
    assert 0.8 < tests[1] / tests[0] < 1.25


def test_node_lists_with_different_extents(dim, rng):
    a = sph.NodeList("a", n=400, dim=dim, kernel_extent=2.0)
    b = sph.NodeList("b", n=300, dim=dim, kernel_extent=3.0)
    xa, xb = rng.random((400, dim)), rng.random((300, dim))
    a.position[:] = xa
    b.position[:] = xb
    a.H.all_values[:] = isotropic_H(np.full(400, 0.04), dim)
    b.H.all_values[:] = random_spd_H(rng, 300, dim, 0.02, 0.05)
    db = sph.DataBase([a, b])
    cm = db.update_connectivity_map()
    x = np.concatenate([xa, xb])
    H = np.concatenate([a.H.all_values, b.H.all_values])
    ext = np.r_[np.full(400, 2.0), np.full(300, 3.0)]
    bi, bj = brute_pairs(x, H, ext)
    i, j = cm.pairs()
    assert as_set(i, j) == as_set(bi, bj)


def test_pairs_at_exactly_the_support_radius_are_kept(dim, rng):
    # Integer lattice with supports 1 and 2 (h = 0.5 and 1, extent 2): squared distances
    # and squared supports are exact integers, so many pairs sit exactly on the radius
    # (kept: the test is <=) or one lattice step beyond it. Shuffled and with two
    # supports, the neighbourhoods of the search have every length modulo 4.
    m = {1: 400, 2: 24, 3: 9}[dim]
    grids = np.meshgrid(*[np.arange(m, dtype=np.float64)] * dim, indexing="ij")
    x = np.stack([g.ravel() for g in grids], axis=1)[rng.permutation(m**dim)]
    h = np.where(rng.random(x.shape[0]) < 0.3, 1.0, 0.5)
    i, j = neighbor_pairs(x, h=h, kernel_extent=2.0)
    ri, rj = np.triu_indices(x.shape[0], k=1)
    d2 = ((x[ri] - x[rj]) ** 2).sum(axis=1)
    R2 = (2.0 * np.maximum(h[ri], h[rj])) ** 2
    ok = d2 <= R2
    assert np.array_equal(i, ri[ok]) and np.array_equal(j, rj[ok])
    assert np.any(d2[ok] == R2[ok])


@pytest.mark.parametrize("kind", ["random", "ties"])
def test_avx2_and_baseline_selection_accept_the_same_pairs(kind, dim, rng):
    # The AVX2 candidate selection (chosen at run time where the processor has it) and
    # the SSE2 / scalar baseline compare the same rounded numbers: identical pair lists,
    # also for pairs exactly on the support radius, and both the brute-force truth.
    from spheral._kernels import _neighbors as kn

    if kind == "random":
        n = {1: 1500, 2: 1500, 3: 1200}[dim]
        x = rng.random((n, dim))
        h = rng.uniform(0.6, 1.0, n) * 1.5 * n ** (-1.0 / dim)
    else:
        m = {1: 300, 2: 20, 3: 8}[dim]
        grids = np.meshgrid(*[np.arange(m, dtype=np.float64)] * dim, indexing="ij")
        x = np.stack([g.ravel() for g in grids], axis=1)[rng.permutation(m**dim)]
        h = np.where(rng.random(x.shape[0]) < 0.3, 1.0, 0.5)
    try:
        kn.select_simd(False)
        bi, bj = neighbor_pairs(x, h=h, kernel_extent=2.0)
        has_avx2 = kn.select_simd(True)
        ai, aj = neighbor_pairs(x, h=h, kernel_extent=2.0)
    finally:
        kn.select_simd(True)
    if not has_avx2:
        pytest.skip("no AVX2 path on this processor or compiler")
    assert np.array_equal(ai, bi) and np.array_equal(aj, bj)
    ri, rj = np.triu_indices(x.shape[0], k=1)
    d2 = ((x[ri] - x[rj]) ** 2).sum(axis=1)
    ok = d2 <= (2.0 * np.maximum(h[ri], h[rj])) ** 2
    assert np.array_equal(ai, ri[ok]) and np.array_equal(aj, rj[ok])
    if kind == "ties":
        assert np.any(d2[ok] == (2.0 * np.maximum(h[ri], h[rj]))[ok] ** 2)


def test_single_node_and_coincident_points():
    i, j = neighbor_pairs(np.zeros((1, 2)), h=1.0)
    assert i.size == 0 and j.size == 0
    i, j = neighbor_pairs(np.zeros((50, 3)), h=0.1)   # all at one point: every pair
    assert i.size == 50 * 49 // 2


def test_non_finite_position_names_node(rng):
    x = rng.random((20, 2))
    x[7, 1] = np.nan
    with pytest.raises(sph.NeighborError, match=r"node 7 .*'pts'|node 7"):
        find_pairs(_flat(x, isotropic_H(np.full(20, 0.1), 2), 2.0))


def test_singular_H_is_an_error(rng):
    H = isotropic_H(np.full(10, 0.1), 3)
    H[4] = 0.0
    with pytest.raises(sph.NeighborError, match="node 4"):
        neighbor_pairs(rng.random((10, 3)), H)


def test_bad_arguments():
    with pytest.raises(sph.NeighborError):
        neighbor_pairs(np.zeros((3, 4)), h=1.0)
    with pytest.raises(sph.NeighborError):
        neighbor_pairs(np.zeros((3, 2)))
    with pytest.raises(sph.NeighborError):
        neighbor_pairs(np.zeros((3, 2)), h=-1.0)
    with pytest.raises(sph.NeighborError):
        neighbor_pairs(np.zeros((3, 2)), h=1.0, kernel_extent=0.0)


@pytest.mark.parametrize("n", [2000, 1025, 1024, 333, 17, 2, 1])
def test_morton_order_matches_bit_interleaving(dim, rng, n):
    """Both sorts of the search (merges up to 1024 keys, radix passes above) are the
    stable order."""
    x = rng.random((n, dim))
    x[:n // 4] = x[n // 4:2 * (n // 4)]           # ties keep input order
    order = morton_order(x)
    ref = np.argsort(morton_keys(x, x.min(0), x.max(0)), kind="stable")
    assert np.array_equal(order, ref)


def test_morton_order_makes_pair_lists_local(rng):
    x = rng.random((8000, 3))
    h = np.full(8000, 1.3 / 8000 ** (1 / 3))
    i, j = neighbor_pairs(x, h=h)
    o = morton_order(x)
    mi, mj = neighbor_pairs(x[o], h=h)
    assert as_set(o[mi], o[mj]) == as_set(i, j)
    assert np.median(mj - mi) < 0.05 * np.median(j - i)


def test_pooled_memory_is_reused_and_released(rng):
    from spheral._kernels import _neighbors_pool as pool
    from spheral.neighbors.search import release_workspace

    x = rng.random((60000, 2))
    h = np.full(60000, 1.3 / np.sqrt(60000))
    i, j = neighbor_pairs(x, h=h)
    assert i.flags.c_contiguous and i.flags.writeable and i.dtype == np.int64
    ref = (i.copy(), j.copy())
    del i, j
    held = pool.pool_bytes()
    assert held > 0                                   # released arrays went to the pool
    i2, j2 = neighbor_pairs(x, h=h)                    # built from pooled memory
    assert np.array_equal(i2, ref[0]) and np.array_equal(j2, ref[1])
    assert pool.pool_bytes() < held + 1
    release_workspace()
    assert pool.pool_bytes() == 0
    assert np.array_equal(i2, ref[0])                  # live arrays are not affected


def _threaded_cases(dim, rng):
    """Flat node sets that reach each path of the search: the 1D sweep and the dense table
    (uniform h), several levels (graded h), the exact anisotropic test, ghosts with and
    without ghost-ghost pairs, and two node lists."""
    n = N_BY_DIM[dim] if dim > 1 else 20000     # several blocks of owners in 1D too
    x = rng.random((n, dim))
    uniform = _flat(x, isotropic_H(np.full(n, 1.3 * n ** (-1.0 / dim)), dim), 2.0)
    graded = _flat(x, isotropic_H(2.0 * n ** (-1.0 / dim) * 30.0 ** (x[:, 0] - 1.0), dim), 2.0)
    aniso = _flat(x, random_spd_H(rng, n, dim, 0.5 * n ** (-1.0 / dim), 2.0 * n ** (-1.0 / dim)),
                  2.0)
    m = n // 3                                  # the second list's last m nodes are ghosts
    H = isotropic_H(np.full(n, 1.3 * n ** (-1.0 / dim)), dim).reshape(n, dim * dim)
    two = FlatNodes(np.ascontiguousarray(x), np.ascontiguousarray(H),
                    np.array([0, n // 2, n], np.int64), np.array([n // 2, n - n // 2 - m], np.int64),
                    np.array([0, m], np.int64), np.array([2.0, 2.5]), ("a", "b"), dim)
    return {"uniform": uniform, "graded": graded, "anisotropic": aniso, "ghosts": two}


@pytest.mark.parametrize("ghost_pairs", [False, True])
def test_any_thread_count_finds_the_same_arrays(dim, rng, ghost_pairs):
    # the search and the block sort on 1, 2 and 3 threads (at least one thread per 64
    # estimated pairs, so that every count starts): the same pairs, order and row pointer,
    # and the same work counted
    from spheral._kernels import _neighbors as _kn

    blocks = []
    for name, f in _threaded_cases(dim, rng).items():
        runs = []
        for nt in (1, 2, 3):
            out = _kn.find_pairs(f.x, f.H, f.offsets, f.n_internal, f.extent, ghost_pairs,
                                 nt, 64)
            assert out[0] == 0, name
            assert out[5]["threads"] == nt, name
            blocks.append(out[5]["pair_blocks"])
            runs.append(out)
        for out in runs[1:]:
            for a, b in zip(runs[0][2:5], out[2:5]):
                assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), name
            for key in ("tests", "lookups", "probes", "pairs"):
                assert out[5][key] == runs[0][5][key], (name, key)
    assert max(blocks) > 1          # the block sort itself ran on the threads
    # and the threaded arrays are the pairs
    f = _threaded_cases(dim, rng)["anisotropic"]
    i, j, ptr, _ = find_pairs(f)
    bi, bj = kdtree_pairs(f.x, f.H.reshape(-1, dim, dim), np.full(f.x.shape[0], 2.0))
    assert as_set(i, j) == as_set(bi, bj)


def test_the_search_takes_the_process_thread_count(monkeypatch, rng):
    from spheral import threads

    n = 3000
    x = rng.random((n, 2))
    f = _flat(x, isotropic_H(np.full(n, 1.3 / np.sqrt(n)), 2), 2.0)
    before = threads.get_num_threads()
    try:
        monkeypatch.setattr(threads, "PAIRS_PER_THREAD", 64)
        threads.set_num_threads(2)
        assert find_pairs(f)[3]["threads"] == 2
        threads.set_num_threads(1)
        assert find_pairs(f)[3]["threads"] == 1
        # too few pairs for a second thread
        monkeypatch.setattr(threads, "PAIRS_PER_THREAD", 10 ** 9)
        threads.set_num_threads(2)
        assert find_pairs(f)[3]["threads"] == 1
    finally:
        threads.set_num_threads(before)
