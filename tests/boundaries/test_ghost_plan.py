"""The compiled ghost plan (spheral.boundaries._plan): the same ghost values as every
boundary's own methods, kept until the ghosts change, and out of the way of boundaries
that map their ghosts their own way."""

import numpy as np
import pytest

import spheral as sph
from spheral.boundaries import (
    Boundary, ConstantVelocityBoundary, PeriodicBoundary, ReflectingBoundary, refresh_ghosts)
from spheral.boundaries import _plan
from spheral.field import Field


def _lattice(dim, n, rng, name="gas", jitter=0.3):
    g = (np.arange(n) + 0.5) / n
    x = np.stack(np.meshgrid(*([g] * dim), indexing="ij"), -1).reshape(-1, dim)
    x = x + jitter / n * (rng.random(x.shape) - 0.5)
    nl = sph.FluidNodeList(name, n=len(x), dim=dim, kernel_extent=2.0)
    nl.position[:] = x
    nl.H[:] = np.eye(dim) * n / 1.5
    nl.velocity[:] = rng.normal(size=(len(x), dim))
    nl.mass_density[:] = 1.0 + rng.random(len(x))
    return nl


def _extra_fields(nl, rng):
    """Fields of every kind the plan maps: scalar, vector, rank 2 and 3, non-tensor."""
    dim = nl.dim
    out = []
    for name, shape in (("s", ()), ("v", (dim,)), ("t", (dim, dim)), ("r3", (dim,) * 3),
                        ("coeffs", (dim + 2,))):
        f = Field(name, nl, shape)
        f.all_values[...] = rng.normal(size=f.all_values.shape)
        out.append(f)
    return out


def _boundaries(kind, dim):
    e = np.eye(dim)
    if kind == "walls":       # axis-aligned mirrors at 0 on every axis (chained corners)
        return [ReflectingBoundary(point=(0.0,) * dim, normal=tuple(e[k])) for k in range(dim)]
    if kind == "box":         # periodic on the first axis, walls on the others
        bs = [PeriodicBoundary((0.0,) * dim, tuple(e[0]), tuple(e[0]), tuple(-e[0]))]
        return bs + [ReflectingBoundary(point=(1.0,) * dim, normal=tuple(-e[k]))
                     for k in range(1, dim)]
    if kind == "oblique":     # a mirror not aligned with the axes
        n = np.ones(dim) / np.sqrt(dim)
        return [ReflectingBoundary(point=tuple(0.2 * n), normal=tuple(n))]
    raise ValueError(kind)


def _two_copies(dim, n, kind, seed):
    """The same node list, fields and ghosts twice: one to refresh through the plan, one
    through the boundaries' own methods."""
    out = []
    for _ in range(2):
        rng = np.random.default_rng(seed)
        nl = _lattice(dim, n, rng)
        fields = _extra_fields(nl, rng)
        db = sph.DataBase([nl])
        bs = _boundaries(kind, dim)
        for b in bs:
            b.set_ghost_nodes(db)
            b.update_ghost_nodes(db)
        assert nl.n_ghost > 0
        # scramble every ghost row, so that only a refresh puts values there
        for f in [nl.position, nl.H, nl.velocity, nl.mass_density] + fields:
            f.ghost_values[...] = rng.normal(size=f.ghost_values.shape)
        out.append((db, nl, bs, fields))
    return out


def _own_methods(db, nl, bs, fields):
    for b in bs:
        b.update_ghost_nodes(db)
        for f in [nl.position, nl.H, nl.velocity, nl.mass_density] + fields:
            b.apply_ghost_boundary(f)


@pytest.mark.parametrize("dim", [1, 2, 3])
@pytest.mark.parametrize("kind", ["walls", "box"])
def test_plan_gives_the_boundaries_values_bit_for_bit(dim, kind):
    (db, nl, bs, fields), (db2, nl2, bs2, fields2) = _two_copies(dim, 8 if dim < 3 else 5,
                                                                  kind, seed=dim)
    plan = _plan.refresh_fields(db, bs, [nl.velocity, nl.mass_density] + fields,
                                positions_and_H=True)
    assert plan is not None
    _own_methods(db2, nl2, bs2, fields2)
    for a, b in zip([nl.position, nl.H, nl.velocity, nl.mass_density] + fields,
                    [nl2.position, nl2.H, nl2.velocity, nl2.mass_density] + fields2):
        assert a.all_values.tobytes() == b.all_values.tobytes(), a.name


@pytest.mark.parametrize("dim", [2, 3])
def test_plan_matches_an_oblique_mirror_to_round_off(dim):
    (db, nl, bs, fields), (db2, nl2, bs2, fields2) = _two_copies(dim, 6, "oblique", seed=7)
    assert _plan.refresh_fields(db, bs, fields, positions_and_H=True) is not None
    _own_methods(db2, nl2, bs2, fields2)
    for a, b in zip([nl.position, nl.H] + fields, [nl2.position, nl2.H] + fields2):
        np.testing.assert_allclose(a.all_values, b.all_values, rtol=1e-14, atol=1e-14,
                                   err_msg=a.name)
    # a vector's image is R v, a tensor's R T R^T
    n = bs[0].normal
    R = np.eye(dim) - 2.0 * np.outer(n, n)
    s = bs[0]._sets["gas"]
    v, t = fields[1].all_values, fields[2].all_values
    np.testing.assert_allclose(v[s.ghost], v[s.control] @ R.T, atol=1e-13)
    np.testing.assert_allclose(t[s.ghost], R @ t[s.control] @ R.T, atol=1e-13)


def test_only_the_named_fields_without_positions_and_H():
    (db, nl, bs, fields), _ = _two_copies(2, 8, "walls", seed=3)
    x_ghosts = nl.position.ghost_values.copy()
    _plan.refresh_fields(db, bs, fields[:1])
    assert np.array_equal(nl.position.ghost_values, x_ghosts)       # not touched
    s = fields[0].all_values
    b0 = bs[0]._sets["gas"]
    assert np.array_equal(s[b0.ghost], s[b0.control])


def test_the_plan_is_kept_until_the_ghosts_change():
    rng = np.random.default_rng(0)
    nl = _lattice(2, 8, rng)
    db = sph.DataBase([nl])
    bs = _boundaries("walls", 2)
    refresh_ghosts(db, bs)                           # creates ghosts: one build
    first = _plan.plan_builds(db)
    for _ in range(5):
        refresh_ghosts(db, bs, [nl.velocity])        # refreshes reuse it
    assert _plan.plan_builds(db) == first
    refresh_ghosts(db, bs)                           # the same ghosts made again: kept
    refresh_ghosts(db, bs, [nl.velocity])
    assert _plan.plan_builds(db) == first
    far = int(np.argmax(nl.position[:, 0] + nl.position[:, 1]))
    nl.position[far] = 0.01                          # a node moves next to both walls
    refresh_ghosts(db, bs)                           # other ghosts: a new plan
    refresh_ghosts(db, bs, [nl.velocity])
    assert _plan.plan_builds(db) == first + 1
    # and the kept-then-rebuilt plan fills the new ghosts as the boundaries' own methods do
    via_plan = nl.velocity.ghost_values.copy()
    assert via_plan.size
    nl.velocity.ghost_values[...] = np.nan
    for b in bs:
        b.update_ghost_nodes(db)
        b.apply_ghost_boundary(nl.velocity)
    assert np.array_equal(nl.velocity.ghost_values, via_plan)
    nl.set_ghost_count(nl.n_ghost - 1)               # stale counts: not taken by the plan
    with pytest.raises(sph.BoundaryError, match="stale"):
        refresh_ghosts(db, bs, [nl.velocity])


def test_plan_builds_over_a_run_follow_the_ghost_creations():
    """The plan outlives State: it is built when ghosts are created, never per refresh."""
    from spheral import scenes

    integ = scenes.load("noh", geometry="cylindrical", n=12).build().integrator
    db = integ.db
    integ.update_boundary_frequency = 3
    integ.step(1e9)
    builds0, ghosts0 = _plan.plan_builds(db), integ.stats["ghost_updates"]
    for _ in range(9):
        integ.step(1e9)
    creations = 3                                   # cycles 1..9, every third
    # a plan per creation that changed some boundary's ghost set, never per refresh
    assert _plan.plan_builds(db) - builds0 <= creations
    assert integ.stats["ghost_updates"] - ghosts0 > 3 * creations   # refreshes in between


class _OwnMirror(ReflectingBoundary):
    """A plugin's boundary that maps its ghosts its own way (counts its calls)."""

    calls = 0

    def apply_ghost_boundary(self, field):
        type(self).calls += 1
        super().apply_ghost_boundary(field)


class _NotABoundary:
    """Duck-typed boundary without ghosts (not derived from spheral.Boundary)."""

    allow_ghost_culling = False

    def __init__(self):
        self.applied = 0

    def set_ghost_nodes(self, db, extent_factor=1.0):
        pass

    def update_ghost_nodes(self, db=None):
        pass

    def apply_ghost_boundary(self, field):
        self.applied += 1

    def finalize_ghost_boundary(self):
        pass

    def set_violation_nodes(self, db):
        pass

    def enforce_boundary(self, state=None, db=None):
        pass


def test_a_boundary_with_its_own_mapping_runs_its_own_code():
    rng = np.random.default_rng(1)
    nl = _lattice(2, 8, rng)
    db = sph.DataBase([nl])
    own = _OwnMirror(point=(0.0, 0.0), normal=(1.0, 0.0))
    bs = [own, ReflectingBoundary(point=(0.0, 0.0), normal=(0.0, 1.0))]
    _OwnMirror.calls = 0
    refresh_ghosts(db, bs)
    assert _plan.ghost_plan(db, bs) is None
    assert _OwnMirror.calls > 0
    duck = _NotABoundary()
    pair = [ReflectingBoundary(point=(0.0, 0.0), normal=(1.0, 0.0)), duck]
    refresh_ghosts(db, pair)
    assert _plan.ghost_plan(db, pair) is None
    duck.applied = 0
    refresh_ghosts(db, pair, [nl.velocity])
    assert duck.applied == 1


def test_constant_velocity_boundary_rides_along():
    rng = np.random.default_rng(2)
    nl = _lattice(2, 8, rng)
    db = sph.DataBase([nl])
    bs = [ConstantVelocityBoundary(nl, [0, 1]), ReflectingBoundary((0.0, 0.0), (1.0, 0.0))]
    refresh_ghosts(db, bs)
    assert _plan.ghost_plan(db, bs) is not None
    s = bs[1]._sets["gas"]
    v = nl.velocity.all_values
    assert np.array_equal(v[s.ghost, 0], -v[s.control, 0])


def test_fields_created_later_and_pending_zeros_are_refreshed():
    """A field created after the DataBase, and a pending zero, are refreshed as values."""
    rng = np.random.default_rng(4)
    nl = _lattice(2, 8, rng)
    db = sph.DataBase([nl])
    bs = _boundaries("walls", 2)
    refresh_ghosts(db, bs)
    late = Field("late", nl, (2,))
    late.values[...] = 1.0
    late.zero_on_demand = True
    late.zero()
    refresh_ghosts(db, bs, [late])
    assert not late.zero_pending
    assert np.array_equal(late.all_values, np.zeros_like(late.all_values))


def test_a_moved_wall_is_mapped_where_it_now_is():
    """The plan's cached operations follow the boundary's geometry (plane and operator)."""
    from spheral.boundaries._plane import _Plane

    rng = np.random.default_rng(8)
    copies = []
    for _ in range(2):
        nl = _lattice(2, 8, np.random.default_rng(8))
        db = sph.DataBase([nl])
        b = ReflectingBoundary(point=(0.0, 0.0), normal=(1.0, 0.0))
        refresh_ghosts(db, [b])
        b.plane = _Plane((0.05, 0.0), (1.0, 0.0), "moved")   # the wall moves
        copies.append((db, nl, b))
    (db, nl, b), (db2, nl2, b2) = copies
    refresh_ghosts(db, [b])                       # through the plan
    b2.reset()
    nl2.set_ghost_count(0)
    b2.set_ghost_nodes(db2)
    b2.update_ghost_nodes(db2)
    for f in (nl2.position, nl2.H, nl2.velocity):
        b2.apply_ghost_boundary(f)               # through the boundary's own methods
    assert nl.position.all_values.tobytes() == nl2.position.all_values.tobytes()
    del rng


class _NegativeControls(ReflectingBoundary):
    """Selects its controls its own way, counting from the end (-1 is the last node)."""

    def _select(self, nl, extent_factor):
        return np.array([-1, -2], dtype=np.int64), {}


def test_controls_outside_the_node_list_take_the_numpy_path():
    rng = np.random.default_rng(9)
    nl = _lattice(1, 8, rng)
    db = sph.DataBase([nl])
    b = _NegativeControls(point=(0.0,), normal=(1.0,))
    refresh_ghosts(db, [b])
    plan = _plan.ghost_plan(db, [b])
    assert id(nl) not in plan.node_plans              # no compiled table for that list
    refresh_ghosts(db, [b], [nl.position, nl.velocity])   # the boundary's own methods


def test_a_wall_moved_with_the_same_controls_gets_a_new_plan():
    """The plan bakes in each boundary's plane and operator: a wall moved by less than a
    node spacing keeps its controls, and the ghosts must still be mirrored through the
    plane where it now is."""
    from spheral.boundaries._plane import _Plane

    nl = sph.FluidNodeList("gas", n=20, dim=1, kernel_extent=2.0)
    nl.position[:, 0] = (np.arange(20) + 0.5) / 20
    nl.H[:] = np.eye(1) * 20 / 1.5
    db = sph.DataBase([nl])
    b = ReflectingBoundary(point=(0.0,), normal=(1.0,))
    refresh_ghosts(db, [b])
    controls = b._sets["gas"].control.copy()
    b.plane = _Plane((-0.001,), (1.0,), "moved")
    refresh_ghosts(db, [b])
    s = b._sets["gas"]
    assert np.array_equal(s.control, controls)
    x = nl.position.all_values[:, 0]
    np.testing.assert_allclose(x[s.ghost], -0.002 - x[s.control], rtol=0, atol=1e-15)
