"""cull_ghost_nodes: drop ghosts no internal node sees; keep chained controls and values."""

import numpy as np
import pytest

import spheral as sph
from spheral.boundaries import PeriodicBoundary, ReflectingBoundary, cull_ghost_nodes


def _setup(rng, dim=2, n=600):
    nl = sph.FluidNodeList("gas", n=n, dim=dim)
    nl.position[:] = rng.random((n, dim))
    h = rng.uniform(0.03, 0.09, n)                  # varying h: many ghosts are superfluous
    nl.H.values[:] = np.eye(dim)[None] / h[:, None, None]
    nl.mass[:] = rng.random(n)
    db = sph.DataBase([nl])
    bs = [PeriodicBoundary((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (-1.0, 0.0)),
          ReflectingBoundary((0.0, 0.0), (0.0, 1.0)),
          ReflectingBoundary((0.0, 1.0), (0.0, -1.0))]
    for b in bs:
        b.set_ghost_nodes(db)
        b.apply_ghost_boundary(nl.mass)
    return nl, db, bs


def _pair_set(cm, nl):
    i, j = cm.pairs()
    x = nl.position.all_values
    return {(a, tuple(np.round(x[b], 12))) for a, b in zip(i.tolist(), j.tolist())}


def test_culling_keeps_exactly_what_internal_nodes_need(rng):
    nl, db, bs = _setup(rng)
    cm = db.update_connectivity_map()
    before = _pair_set(cm, nl)
    counts_before = cm.neighbor_counts()[: nl.n_internal].copy()
    n_ghost_before = nl.n_ghost
    i, j = cm.pairs()
    seen = set(j[j >= nl.n_internal].tolist())
    maps = cull_ghost_nodes(db, bs)
    assert nl.n_ghost < n_ghost_before
    old2new = maps["gas"]
    kept_old = np.flatnonzero(old2new[nl.n_internal:] >= 0) + nl.n_internal
    assert seen <= set(kept_old.tolist())
    # extra survivors are controls of kept, chained ghosts
    extra = set(kept_old.tolist()) - seen
    controls = set()
    for b in bs:
        controls |= set(b.control_nodes(nl).tolist())
    assert {int(old2new[e]) for e in extra} <= controls
    # connectivity was rebuilt: same pairs by position, same counts
    cm2 = db.connectivity_map
    assert cm2 is not cm and cm2.num_nodes == nl.num_nodes
    assert _pair_set(cm2, nl) == before
    assert np.array_equal(cm2.neighbor_counts()[: nl.n_internal], counts_before)


def test_boundaries_stay_consistent_after_culling(rng):
    nl, db, bs = _setup(rng)
    db.update_connectivity_map()
    x_before = nl.position.all_values.copy()
    m_before = nl.mass.all_values.copy()
    maps = cull_ghost_nodes(db, bs)
    old2new = maps["gas"]
    keep = old2new >= 0
    assert np.array_equal(nl.position.all_values, x_before[keep])
    assert np.array_equal(nl.mass.all_values, m_before[keep])
    # re-running the maps reproduces the kept ghosts exactly
    x = nl.position.all_values.copy()
    for b in bs:
        g, c = b.ghost_nodes(nl), b.control_nodes(nl)
        assert np.all(g >= nl.n_internal) and np.all(c < nl.num_nodes)
        b.update_ghost_nodes(db)
        b.apply_ghost_boundary(nl.mass)
    assert np.allclose(nl.position.all_values, x, rtol=0, atol=1e-15)
    assert np.array_equal(nl.mass.all_values, m_before[keep])


class _ShiftGhosts(sph.Boundary):
    """Test boundary: images the ghosts of earlier boundaries lying beyond x = x0 by a shift."""

    def __init__(self, x0, shift):
        super().__init__()
        self.x0, self.shift = x0, np.asarray(shift, dtype=float)

    def _select(self, nl, extent_factor):
        x = nl.position.all_values
        idx = np.flatnonzero((np.arange(nl.num_nodes) >= nl.n_internal) & (x[:, 0] > self.x0))
        return idx, {}

    def _map_positions(self, s, xc):
        return xc + self.shift


def test_controls_of_kept_chained_ghosts_survive(rng):
    nl = sph.FluidNodeList("gas", n=400, dim=2)
    nl.position[:] = rng.random((400, 2))
    nl.H.values[:] = np.eye(2) / 0.04
    # one wide node touching plane 1 makes the periodic boundary image everything within
    # 0.2 of the planes, farther than the other nodes reach
    nl.position.values[0] = (0.01, 0.5)
    nl.H.values[0] = np.eye(2) / 0.1
    nl.mass[:] = rng.random(400)
    db = sph.DataBase([nl])
    periodic = PeriodicBoundary((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (-1.0, 0.0))
    shifted = _ShiftGhosts(1.1, (-0.15, 0.0))        # unseen far ghosts brought back near x = 1
    bs = [periodic, shifted]
    for b in bs:
        b.set_ghost_nodes(db)
        b.apply_ghost_boundary(nl.mass)
    cm = db.update_connectivity_map()
    i, j = cm.pairs()
    seen = np.zeros(nl.num_nodes, bool)
    seen[j] = True
    src = shifted.control_nodes(nl)[seen[shifted.ghost_nodes(nl)]]
    needed = src[~seen[src]]                          # unseen periodic ghosts feeding seen ones
    assert needed.size > 0
    x_needed = nl.position.all_values[needed].copy()
    maps = cull_ghost_nodes(db, bs)["gas"]
    assert np.all(maps[needed] >= 0)
    assert np.array_equal(nl.position.all_values[maps[needed]], x_needed)
    # the chain still reproduces the shifted ghosts
    x = nl.position.all_values.copy()
    for b in bs:
        b.update_ghost_nodes(db)
    assert np.allclose(nl.position.all_values, x, atol=1e-15)


def _map_arrays(cm):
    i, j = cm.pairs()
    return (i, j, cm.pair_row_ptr, cm.indptr, cm.indices, cm.offsets, cm.n_internal_per_list,
            cm.n_ghost_per_list)


@pytest.mark.parametrize("two_lists", [False, True])
def test_culled_map_equals_a_new_search(rng, two_lists):
    """Culling renumbers the DataBase's map; a new search of the culled nodes gives the
    same arrays, element for element (two node lists: the second list's flat indices move)."""
    nl, db, bs = _setup(rng)
    if two_lists:
        other = sph.FluidNodeList("dust", n=200, dim=2)
        other.position[:] = rng.random((200, 2))
        other.H.values[:] = np.eye(2)[None] / rng.uniform(0.03, 0.09, 200)[:, None, None]
        db = sph.DataBase([nl, other])
        for nlist in db.node_lists:
            nlist.set_ghost_count(0)
        for b in bs:
            b.set_ghost_nodes(db)
    cm = db.update_connectivity_map()
    n_before = [x.num_nodes for x in db.node_lists]
    cull_ghost_nodes(db, bs)
    assert [x.num_nodes for x in db.node_lists] != n_before
    patched = db.connectivity_map
    assert patched is not cm and patched.num_nodes == sum(x.num_nodes for x in db.node_lists)
    fresh = sph.neighbors.ConnectivityMap.build(db)
    for a, b in zip(_map_arrays(patched), _map_arrays(fresh)):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def test_culled_refuses_what_a_renumbering_cannot_give(rng):
    from spheral.errors import NeighborError

    nl, db, bs = _setup(rng)
    cm = db.update_connectivity_map()
    keep = np.ones(cm.num_nodes, dtype=bool)
    with pytest.raises(NeighborError, match="'keep' must have"):
        cm.culled(db, keep[:-1])
    drop_internal = keep.copy()
    drop_internal[0] = False
    with pytest.raises(NeighborError, match="only ghost nodes"):
        cm.culled(db, drop_internal)
    i, j = cm.pairs()
    drop_paired = keep.copy()
    drop_paired[j[j >= nl.n_internal][0]] = False
    with pytest.raises(NeighborError, match="in a pair"):
        cm.culled(db, drop_paired)
    unpaired = np.setdiff1d(np.arange(nl.n_internal, nl.num_nodes), j)
    drop_unpaired = keep.copy()
    drop_unpaired[unpaired[0]] = False
    with pytest.raises(NeighborError, match="does not hold the kept nodes"):
        cm.culled(db, drop_unpaired)            # db still holds every node
    gcm = db.update_connectivity_map(ghost=True)
    with pytest.raises(NeighborError, match="ghost-ghost pairs"):
        gcm.culled(db, np.ones(gcm.num_nodes, dtype=bool))
