"""ConnectivityMap over a DataBase: flat numbering, pairs, CSR lists, ghosts, options."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

import spheral as sph
from spheral.boundaries import PeriodicBoundary
from spheral.neighbors import ConnectivityMap
from spheral.neighbors.search import pairs_to_csr

from _neighbor_reference import as_set, brute_pairs, isotropic_H, lattice, random_spd_H


def _two_lists(rng, dim, na=300, nb=200, ghosts=(0, 0)):
    a = sph.NodeList("a", n=na, dim=dim)
    b = sph.NodeList("b", n=nb, dim=dim, kernel_extent=2.5)
    for nl, h in ((a, 0.05), (b, 0.07)):
        nl.set_ghost_count(ghosts[0] if nl is a else ghosts[1])
        n = nl.num_nodes
        nl.position.all_values[:] = rng.random((n, dim))
        nl.H.all_values[:] = isotropic_H(np.full(n, h), dim)
    return sph.DataBase([a, b])


def _all(db):
    x = np.concatenate([nl.position.all_values for nl in db.node_lists])
    H = np.concatenate([nl.H.all_values for nl in db.node_lists])
    ext = np.concatenate([np.full(nl.num_nodes, nl.kernel_extent) for nl in db.node_lists])
    ghost = np.concatenate([np.arange(nl.num_nodes) >= nl.n_internal for nl in db.node_lists])
    return x, H, ext, ghost


def test_flat_numbering_and_pair_arrays(dim, rng):
    db = _two_lists(rng, dim, ghosts=(20, 10))
    cm = db.update_connectivity_map()
    assert db.connectivity_map is cm
    a, b = db.node_lists
    assert cm.offsets.tolist() == [0, a.num_nodes, a.num_nodes + b.num_nodes]
    assert cm.offsets.dtype == np.int64
    assert cm.n_internal_per_list.tolist() == [300, 200]
    i, j = cm.pairs()
    assert i.dtype == np.int64 and i.flags.c_contiguous and j.flags.c_contiguous
    il, inode, jl, jnode = cm.pair_arrays()
    assert np.array_equal(cm.offsets[il] + inode, i) and np.array_equal(cm.offsets[jl] + jnode, j)
    assert cm.num_pairs == i.size


def test_pairs_match_bruteforce_and_ghost_rule(dim, rng):
    db = _two_lists(rng, dim, ghosts=(40, 30))
    x, H, ext, ghost = _all(db)
    bi, bj = brute_pairs(x, H, ext)
    cm = db.update_connectivity_map()
    i, j = cm.pairs()
    # without ghost connectivity: every pair touching an internal node, none ghost-ghost
    want = {p for p in as_set(bi, bj) if not (ghost[p[0]] and ghost[p[1]])}
    assert as_set(i, j) == want
    assert not ghost[i].any()                               # i is always internal
    assert np.all((j > i) | ghost[j])
    assert np.array_equal(np.lexsort((j, i)), np.arange(i.size))
    cmg = db.update_connectivity_map(ghost=True)
    gi, gj = cmg.pairs()
    assert as_set(gi, gj) == as_set(bi, bj)
    gg = ghost[gi] & ghost[gj]
    assert gg.any() and np.all(gi[gg] < gj[gg])
    assert np.array_equal(np.lexsort((gj, gi)), np.arange(gi.size))


def test_ghost_bands_behind_a_wall_match_bruteforce(dim, rng):
    """Ghosts in a band behind a wall, as boundaries make them: cells of ghosts only (whose
    pairs among themselves are skipped), cells holding both kinds (ghost-ghost pairs dropped
    as they are found) and cells of internal nodes only, over several h levels."""
    n_int = {1: 400, 2: 900, 3: 1500}[dim]
    nl = sph.NodeList("gas", n=n_int, dim=dim)
    x = rng.random((n_int, dim))
    h = 0.03 * (1.0 + 3.0 * x[:, 0] ** 2) * (0.5 + rng.random(n_int))   # h grows 4x along x
    band = np.flatnonzero(x[:, 0] < 0.35)
    nl.set_ghost_count(band.size)
    xg = x[band].copy()
    xg[:, 0] *= -1.0                                            # mirrored through x = 0
    nl.position.all_values[:] = np.concatenate([x, xg])
    nl.H.all_values[:] = isotropic_H(np.concatenate([h, h[band]]), dim)
    db = sph.DataBase([nl])
    x, H, ext, ghost = _all(db)
    bi, bj = brute_pairs(x, H, ext)
    i, j = db.update_connectivity_map().pairs()
    want = {p for p in as_set(bi, bj) if not (ghost[p[0]] and ghost[p[1]])}
    assert as_set(i, j) == want
    assert np.array_equal(np.lexsort((j, i)), np.arange(i.size))
    gi, gj = db.update_connectivity_map(ghost=True).pairs()
    assert as_set(gi, gj) == as_set(bi, bj)
    keep = ~(ghost[gi] & ghost[gj])
    assert (~keep).sum() > 100                                  # ghost-ghost pairs exist
    assert np.array_equal(gi[keep], i) and np.array_equal(gj[keep], j)


def test_csr_rows_sorted_symmetric_and_ghost_rows(dim, rng):
    db = _two_lists(rng, dim, ghosts=(25, 15))
    cm = db.update_connectivity_map()
    indptr, indices = cm.indptr, cm.indices
    n = cm.num_nodes
    assert indptr.shape == (n + 1,) and indptr.dtype == np.int64
    ghost = cm.is_ghost
    rows = np.repeat(np.arange(n), np.diff(indptr))
    assert not np.any(rows == indices)
    for f in range(n):
        r = indices[indptr[f]:indptr[f + 1]]
        assert np.all(np.diff(r) > 0)
    assert np.all(np.diff(indptr)[ghost] == 0)             # ghost rows not computed
    # every internal row equals the pairs touching it
    i, j = cm.pairs()
    ref = {f: set() for f in range(n)}
    for a, b in zip(i.tolist(), j.tolist()):
        ref[a].add(b)
        ref[b].add(a)
    for f in np.flatnonzero(~ghost):
        assert set(indices[indptr[f]:indptr[f + 1]].tolist()) == ref[f]
    # with ghost connectivity the lists are symmetric over all nodes
    cmg = db.update_connectivity_map(ghost=True)
    p, q = cmg.indptr, cmg.indices
    pairs = set(zip(np.repeat(np.arange(n), np.diff(p)).tolist(), q.tolist()))
    assert pairs == {(b, a) for a, b in pairs}


def test_neighbors_per_node_list(rng):
    db = _two_lists(rng, 2, ghosts=(10, 5))
    cm = db.update_connectivity_map()
    x, H, ext, ghost = _all(db)
    bi, bj = brute_pairs(x, H, ext)
    f = 7                                                 # node 7 of list "a"
    want = sorted(set(bj[bi == f].tolist()) | set(bi[bj == f].tolist()))
    got = cm.neighbors(0, 7)
    assert len(got) == 2
    flat = np.concatenate([got[0] + cm.offsets[0], got[1] + cm.offsets[1]])
    assert flat.tolist() == want
    assert all(g.dtype == np.int64 for g in got)
    assert cm.neighbors("a", 7)[1].tolist() == got[1].tolist()
    assert cm.num_neighbors(0, 7) == len(want)
    with pytest.raises(sph.NeighborError, match="ghost=True"):
        cm.neighbors(0, 305)                              # a ghost of "a"
    with pytest.raises(sph.NeighborError, match="out of range"):
        cm.neighbors(1, 10**6)
    with pytest.raises(sph.NeighborError, match="not in this ConnectivityMap"):
        cm.neighbors("nope", 0)
    cmg = db.update_connectivity_map(ghost=True)
    assert sum(len(g) for g in cmg.neighbors(0, 305)) > 0


def test_intersection_connectivity(rng):
    db = _two_lists(rng, 2, ghosts=(30, 20))
    cm = db.update_connectivity_map()
    with pytest.raises(sph.NeighborError, match="intersection"):
        cm.intersection(0, 0, 0, 1)
    cmi = db.update_connectivity_map(intersection=True)
    # the pair list is that of the plain map; ghosts' neighbour lists are complete
    assert as_set(*cmi.pairs()) == as_set(*cm.pairs())
    x, H, ext, ghost = _all(db)
    bi, bj = brute_pairs(x, H, ext)
    nb = {}
    for a, b in zip(bi.tolist(), bj.tolist()):
        nb.setdefault(a, set()).add(b)
        nb.setdefault(b, set()).add(a)
    i, j = cmi.pairs()
    for k in range(0, i.size, max(1, i.size // 40)):
        fi, fj = int(i[k]), int(j[k])
        want = sorted((nb[fi] & nb[fj]) | {fi, fj})
        li, ni = cmi.split(fi)
        lj, nj = cmi.split(fj)
        got = cmi.intersection(int(li), int(ni), int(lj), int(nj))
        flat = np.concatenate([g + cmi.offsets[m] for m, g in enumerate(got)])
        assert flat.tolist() == want


def test_overlap_map_uses_doubled_extents(rng):
    db = _two_lists(rng, 3)
    cm = db.update_connectivity_map(overlap=True)
    assert cm.overlap and cm.overlap_map is not None
    x, H, ext, ghost = _all(db)
    oi, oj = brute_pairs(x, H, 2.0 * ext)
    assert as_set(*cm.overlap_map.pairs()) == as_set(oi, oj)
    assert as_set(*cm.pairs()) == as_set(*brute_pairs(x, H, ext))
    f = 3
    flat = np.concatenate([g + cm.offsets[m] for m, g in enumerate(cm.overlap_neighbors(0, f))])
    assert set(flat.tolist()) == set(oj[oi == f].tolist()) | set(oi[oj == f].tolist())
    with pytest.raises(sph.NeighborError, match="overlap"):
        db.update_connectivity_map().overlap_neighbors(0, 0)


def test_order_is_morton_permutation_of_internal_nodes(rng):
    db = _two_lists(rng, 2, ghosts=(5, 5))
    cm = db.update_connectivity_map()
    for k, nl in enumerate(db.node_lists):
        o = cm.order[k]
        assert np.array_equal(np.sort(o), np.arange(nl.n_internal))
    # reordering a node list by it keeps the pair set (relabelled)
    a = db.node_lists[0]
    o = cm.order[0]
    before = as_set(*brute_pairs(a.position.values, a.H.values, np.full(a.n_internal, 2.0)))
    x = a.position.values[o].copy()
    a.position.values[:] = x
    cm2 = db.update_connectivity_map()
    i, j = cm2.pairs()
    inside = (j < a.n_internal)
    assert as_set(o[i[inside]], o[j[inside]]) == before


def test_errors_name_the_node_list_and_node(rng):
    db = _two_lists(rng, 2)
    b = db.node_lists[1]
    b.position.values[11, 0] = np.inf
    with pytest.raises(sph.NeighborError, match=r"node 11 \(internal\) of node list 'b'"):
        db.update_connectivity_map()
    b.position.values[11, 0] = 0.5
    b.H.values[3] = np.zeros((2, 2))
    with pytest.raises(sph.NeighborError, match=r"node 3 \(internal\) of node list 'b'"):
        db.update_connectivity_map()
    with pytest.raises(sph.NeighborError, match="no node lists"):
        sph.DataBase([]).update_connectivity_map()


def test_empty_node_list_and_anisotropic_H(rng):
    a = sph.NodeList("a", n=0, dim=3)
    b = sph.NodeList("b", n=300, dim=3)
    b.position[:] = rng.random((300, 3))
    b.H.values[:] = random_spd_H(rng, 300, 3, 0.05, 0.15)
    db = sph.DataBase([a, b])
    cm = db.update_connectivity_map()
    assert cm.offsets.tolist() == [0, 0, 300]
    assert as_set(*cm.pairs()) == as_set(*brute_pairs(b.position.values, b.H.values,
                                                      np.full(300, 2.0)))
    assert cm.stats["anisotropic"]


def test_pairs_to_csr_matches_numpy(rng):
    n = 500
    a = rng.integers(0, n, 4000)
    b = rng.integers(0, n, 4000)
    keep = a != b
    lo, hi = np.minimum(a[keep], b[keep]), np.maximum(a[keep], b[keep])
    key = np.unique(lo * n + hi)
    pi, pj = key // n, key % n
    row_on = (rng.random(n) < 0.8).astype(np.uint8)
    indptr, indices = pairs_to_csr(pi, pj, n, row_on)
    src = np.concatenate([pi, pj])
    dst = np.concatenate([pj, pi])
    sel = row_on[src] == 1
    src, dst = src[sel], dst[sel]
    order = np.lexsort((dst, src))
    ref_ptr = np.zeros(n + 1, np.int64)
    np.add.at(ref_ptr, src + 1, 1)
    assert np.array_equal(indptr, np.cumsum(ref_ptr))
    assert np.array_equal(indices, dst[order])


@pytest.mark.parametrize("kind", ["random", "lattice"])
def test_pairs_with_periodic_ghosts_equal_periodic_kdtree(kind, dim, rng):
    # ground truth: cKDTree with a periodic box; our pairs with ghosts, each ghost mapped
    # back to the internal node it images
    n = {1: 400, 2: 900, 3: 1000}[dim]
    if kind == "random":
        x = rng.random((n, dim))
    else:
        x = lattice(round(n ** (1 / dim)), dim)
        n = x.shape[0]
    h = 1.37 * n ** (-1.0 / dim)
    nl = sph.NodeList("gas", n=n, dim=dim)
    nl.position[:] = x
    nl.H.all_values[:] = isotropic_H(np.full(n, h), dim)
    db = sph.DataBase([nl])
    bounds = []
    for d in range(dim):
        e = np.eye(dim)[d]
        bounds.append(PeriodicBoundary(np.zeros(dim), e, e, -e))
    source = np.arange(n)
    for b in bounds:
        b.set_ghost_nodes(db)
        b.update_ghost_nodes(db)
        # ghost k images control k: follow the chain back to the internal node
        source = np.concatenate([source, source[b.control_nodes(nl)]])
    cm = db.update_connectivity_map()
    i, j = cm.pairs()
    got = as_set(source[i], source[j])
    ref = cKDTree(x, boxsize=1.0).query_pairs(2.0 * h, output_type="ndarray")
    assert got == as_set(ref[:, 0], ref[:, 1])
    # a pair within the box appears once; a pair across the boundary once from each side
    # (i with j's image and j with i's image), and never through a second image
    direct = np.linalg.norm(x[ref[:, 0]] - x[ref[:, 1]], axis=1) <= 2.0 * h
    ghost_j = j >= n
    assert np.count_nonzero(~ghost_j) == np.count_nonzero(direct)
    assert np.count_nonzero(ghost_j) == 2 * np.count_nonzero(~direct)
