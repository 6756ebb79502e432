"""Only the work a scene needs: connectivity, ghosts and derivative evaluations."""

import numpy as np
import pytest

import spheral as sph
from spheral.integrators import ForwardEuler, SynchronousRK2

from _odes import Decay, FakeBoundary, Oscillator, advance


def forbid_connectivity(db):
    def fail(**kw):
        raise AssertionError("connectivity was built although no package requires it")
    db.update_connectivity_map = fail


def record_connectivity(db):
    calls = []

    def fake(ghost=False, overlap=False, intersection=False):
        calls.append((ghost, overlap, intersection))
        db.connectivity_map = object()
        db.connectivity_options = (ghost, overlap, intersection)
        return db.connectivity_map
    db.update_connectivity_map = fake
    return calls


def test_no_connectivity_and_no_ghosts_when_nothing_needs_them(integrator_cls):
    nl = sph.NodeList("line", n=5, dim=1)
    db = sph.DataBase([nl])
    forbid_connectivity(db)
    pkg = Decay(nl, vote=0.01)
    integ = integrator_cls(db, [pkg], dt_max=0.01)
    for _ in range(100):
        integ.step(10.0)
    assert integ.stats["steps"] == 100
    assert integ.stats["neighbor_updates"] == 0
    assert integ.stats["ghost_updates"] == 0
    assert nl.n_ghost == 0 and db.connectivity_map is None


def test_derivative_evaluations_per_step_match_the_class_data(integrator_cls):
    per_step = integrator_cls.derivative_evaluations_per_step
    if per_step is None:
        pytest.skip(f"{integrator_cls.name}: evaluations per step vary")
    nl = sph.NodeList("line", n=5, dim=1)
    db = sph.DataBase([nl])
    integ = integrator_cls(db, [Decay(nl, vote=0.01)])
    integ.step(10.0)
    first = integ.stats["derivative_evaluations"]
    for _ in range(10):
        integ.step(10.0)
    assert (integ.stats["derivative_evaluations"] - first) / 10 == per_step


class NeedsPairs(Decay):
    requires_connectivity = True

    def __init__(self, nl, **kw):
        super().__init__(nl, **kw)
        self.maps_seen = []

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        self.maps_seen.append((state.connectivity_map, db.connectivity_map))
        super().evaluate_derivatives(t, dt, db, state, derivs)


@pytest.mark.parametrize("flags, expected", [
    ({}, (False, False, False)),
    ({"requires_ghost_connectivity": True}, (True, False, False)),
    ({"requires_overlap_connectivity": True}, (False, True, False)),
    ({"requires_intersection_connectivity": True}, (False, False, True)),
])
def test_connectivity_is_built_once_per_step_with_the_packages_flags(integrator_cls, flags,
                                                                     expected):
    nl = sph.NodeList("line", n=5, dim=1)
    db = sph.DataBase([nl])
    calls = record_connectivity(db)
    pkg = NeedsPairs(nl, vote=0.01)
    other = Decay(nl, vote=0.01, name="other")
    other.y = sph.Field("z", nl)
    other.dy = sph.Field("delta z", nl)
    other.key, other.dkey = "z|line", "delta z|line"
    for k, v in flags.items():
        setattr(other, k, v)
    integ = integrator_cls(db, [pkg, other])
    for _ in range(4):
        integ.step(10.0)
    assert calls == [expected] * 4
    assert integ.stats["neighbor_updates"] == 4
    assert integ.stats["ghost_updates"] == 0  # no boundaries
    # the State enrolled the map built for its step
    assert all(s is d for s, d in pkg.maps_seen)


def test_update_boundary_frequency_sets_the_cadence():
    nl = sph.NodeList("line", n=5, dim=1)
    db = sph.DataBase([nl])
    calls = record_connectivity(db)
    pkg = NeedsPairs(nl, vote=0.01)
    fb = pkg.append_boundary(FakeBoundary())
    integ = SynchronousRK2(db, [pkg], update_boundary_frequency=3)
    for _ in range(7):
        integ.step(10.0)
    assert fb.counts["set_ghost_nodes"] == 3  # cycles 0, 3, 6
    assert len(calls) == 3 and integ.stats["neighbor_updates"] == 3


def test_rigorous_boundaries_rebuild_ghosts_and_connectivity_before_every_stage():
    nl = sph.NodeList("line", n=5, dim=1)
    db = sph.DataBase([nl])
    calls = record_connectivity(db)
    pkg = NeedsPairs(nl, vote=0.01)
    fb = pkg.append_boundary(FakeBoundary())
    integ = SynchronousRK2(db, [pkg], rigorous_boundaries=True)
    integ.step(10.0)
    # at State construction, after the trial update, after the final update
    assert fb.counts["set_ghost_nodes"] == 3
    assert len(calls) == 3
    # each derivative evaluation saw the map of its own stage
    (s0, d0), (s1, d1) = pkg.maps_seen
    assert s0 is d0 and s1 is d1 and s0 is not s1
    assert nl.n_ghost == 1


def test_ghosts_follow_the_boundary_protocol(integrator_cls):
    nl = sph.NodeList("line", n=4, dim=1)
    db = sph.DataBase([nl])
    forbid_connectivity(db)
    nl.position.values[:, 0] = [0.5, 1.0, 1.5, 2.0]
    nl.velocity.values[:, 0] = [0.1, 0.0, -0.1, 0.2]
    osc = Oscillator(nl, vote=0.05)
    fb = FakeBoundary()
    osc.append_boundary(fb)
    decay = Decay(nl, vote=0.05)
    decay.append_boundary(fb)  # shared: applied once
    integ = integrator_cls(db, [osc, decay])
    integ.step(10.0)
    c = fb.counts
    assert c["set_ghost_nodes"] == 1
    assert c["update_ghost_nodes"] >= 2  # after set_ghost_nodes, then per refresh
    assert c["apply_ghost_boundary"] == 3 * (c["update_ghost_nodes"] - 1)  # 3 state fields
    assert c["enforce_boundary"] >= 1
    assert c["set_violation_nodes"] == c["enforce_boundary"] + c["set_ghost_nodes"]
    assert integ.stats["ghost_updates"] == c["update_ghost_nodes"]
    assert integ.boundaries == (fb,)
    # ghosts hold the mirror of node 0 of the final state
    assert nl.n_ghost == 1
    assert nl.position.ghost_values[0, 0] == -nl.position.values[0, 0]
    assert nl.velocity.ghost_values[0, 0] == -nl.velocity.values[0, 0]
    assert decay.y.ghost_values[0] == decay.y.values[0]
    # creation: set and update per boundary, then the violation nodes
    assert fb.calls[:3] == ["set_ghost_nodes", "update_ghost_nodes", "set_violation_nodes"]


def test_overlap_connectivity_doubles_kernel_extents_while_ghosts_are_set():
    nl = sph.NodeList("line", n=3, dim=1, kernel_extent=2.0)
    db = sph.DataBase([nl])
    record_connectivity(db)
    seen = []

    class Watching(FakeBoundary):
        def set_ghost_nodes(self, db):
            seen.append(db.node_lists[0].kernel_extent)
            super().set_ghost_nodes(db)

    pkg = NeedsPairs(nl, vote=0.1)
    pkg.requires_overlap_connectivity = True
    pkg.append_boundary(Watching())
    ForwardEuler(db, [pkg]).step(1.0)
    assert seen == [4.0] and nl.kernel_extent == 2.0


def test_predictor_corrector_carries_the_predicted_ghost_positions():
    from spheral.integrators import PredictorCorrector

    nl = sph.NodeList("line", n=3, dim=1)
    db = sph.DataBase([nl])
    nl.position.values[:, 0] = [1.0, 2.0, 3.0]
    nl.velocity.values[:, 0] = [1.0, 0.0, 0.0]
    osc = Oscillator(nl, omega=0.0, vote=0.5)
    ghost_x_at_half_update = []

    class Spy(FakeBoundary):
        def update_ghost_nodes(self, db):
            ghost_x_at_half_update.append(nl.position.all_values[-1, 0])
            super().update_ghost_nodes(db)

    osc.append_boundary(Spy())
    PredictorCorrector(db, [osc]).step(10.0)
    # ghost position seen by each refresh before it updates it: the new ghost (0), after
    # construction (-1), after the predictor (-1), between the corrector's halves: the
    # predicted ghost -(1 + 0.5) carried across the restore (not the beginning -1), and
    # after the corrector the ghost of its first half, -(1 + 0.25)
    assert ghost_x_at_half_update == [0.0, -1.0, -1.0, -1.5, -1.25]
    assert nl.position.values[0, 0] == 1.5


def test_copy_ghost_state(line):
    nl, db = line
    integ = ForwardEuler(db)
    nl.set_ghost_count(2)
    s0 = sph.State(db)
    s0.enroll(nl.position)
    s0.enroll(nl.H)
    s1 = s0.copy()
    s1.copy_state()
    nl.position.ghost_values[...] = 7.0
    nl.H.ghost_values[...] = 3.0
    integ.copy_ghost_state(s0, s1)
    assert np.all(s1["position|line"].ghost_values == 7.0)
    assert np.all(s1["H|line"].ghost_values == 3.0)
    assert np.all(s1["position|line"].values == 0.0)


def test_reflecting_boundary_if_available():
    boundaries = pytest.importorskip("spheral.boundaries")
    Reflecting = getattr(boundaries, "ReflectingBoundary", None)
    if Reflecting is None:
        pytest.skip("spheral.boundaries has no ReflectingBoundary yet")
    nl = sph.NodeList("line", n=4, dim=1)
    db = sph.DataBase([nl])
    nl.position.values[:, 0] = [0.1, 0.3, 0.5, 0.7]
    nl.velocity.values[:, 0] = [-1.0, 0.0, 0.0, 0.0]
    h = 0.25
    nl.H.values[:, 0, 0] = 1.0 / h
    osc = Oscillator(nl, omega=0.0, vote=0.01)
    osc.append_boundary(Reflecting(point=(0.0,), normal=(1.0,)))
    integ = SynchronousRK2(db, [osc])
    advance(integ, 0.05)
    assert integ.stats["ghost_updates"] > 0 and nl.n_ghost >= 1
    # ghosts are mirror images of internal nodes about x = 0
    ghosts = np.sort(-nl.position.ghost_values[:, 0])
    internal = np.sort(nl.position.values[:, 0])
    assert np.all(np.isin(np.round(ghosts, 12), np.round(internal, 12)))


def test_the_work_field_reads_zero_in_every_evaluation_without_a_fill_per_evaluation():
    # the integrators zero every node list's work estimate before each evaluation; the
    # fill is deferred to the first access, so a package that reads it sees zeros and one
    # that never does costs nothing
    nl = sph.NodeList("line", n=5, dim=1)
    db = sph.DataBase([nl])
    pkg = Decay(nl, vote=0.01)
    seen = []
    evaluate = pkg.evaluate_derivatives

    def reading(t, dt, db_, state, derivs):
        seen.append(nl.work.values.copy())
        nl.work.values[:] = 7.0   # a package's cost estimate
        return evaluate(t, dt, db_, state, derivs)

    pkg.evaluate_derivatives = reading
    integ = SynchronousRK2(db, [pkg])
    integ.step(10.0)
    assert len(seen) == 2
    for w in seen:
        np.testing.assert_array_equal(w, 0.0)
    assert nl.work.zero_on_demand
    nl.work.zero()
    assert nl.work.zero_pending and nl.work.all_values.shape == (5,)
    np.testing.assert_array_equal(nl.work.values, 0.0)
