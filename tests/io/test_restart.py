"""Restart files: exact continuation for every integrator, layout, and refusal of bad files."""

import json
import os

import h5py
import numpy as np
import pytest

import spheral as sph
import spheral.plugins as plugins
from spheral.controller import Controller
from spheral.io import _tree as tree_module
from spheral.io import restart as rs
from spheral.io._tree import atomic_write, digest, write_tree
from spheral.state import IncrementState

from oscillator import Oscillator, OscillatorScene, make_integrator

INTEGRATORS = plugins.names("spheral.integrators")


def build(n=5, integrator="ForwardEuler", **kw):
    return OscillatorScene(n=n, integrator=integrator, cfl=0.1, **kw).build()


def controller(problem, **kw):
    kw.setdefault("progress", False)
    kw.setdefault("print_stats", False)
    return Controller(problem.integrator, **kw)


def durable(problem):
    """Every durable value of the oscillator problem, copied."""
    integ = problem.integrator
    out = {f"{nl.name}/{k}": f.values.copy() for nl in problem.db.node_lists
           for k, f in nl.fields.items()}
    for p in integ.packages:
        for k, v in p.restart_fields().items():
            out[f"{p.label()}/{k}"] = np.array(v.values if isinstance(v, sph.Field) else v)
    out["clock"] = np.array([integ.current_time, integ.current_cycle, integ.last_dt,
                             integ.dt_multiplier])
    return out


def assert_identical(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), f"{k} differs"


def test_built_in_integrators_are_registered():
    assert {"ForwardEuler", "SynchronousRK2", "CheapSynchronousRK2", "PredictorCorrector",
            "Verlet", "SynchronousRK4", "BackwardEuler"} <= set(INTEGRATORS)


@pytest.mark.parametrize("name", INTEGRATORS)
def test_continuation_is_bit_for_bit(name, tmp_path):
    straight = build(integrator=name)
    c = controller(straight)
    c.step(6)
    path = c.write_restart(str(tmp_path / "r.h5"))
    c.step(7)

    resumed = build(integrator=name)
    c2 = controller(resumed, restore=path)
    assert c2.cycle == 6
    c2.step(7)
    assert_identical(durable(straight), durable(resumed))
    hook = getattr(straight.integrator, "restart_state", None)
    if hook is not None:
        a, b = hook(), resumed.integrator.restart_state()
        assert json.dumps(a, default=lambda v: np.asarray(v).tolist(), sort_keys=True) == \
            json.dumps(b, default=lambda v: np.asarray(v).tolist(), sort_keys=True)


def test_forgetting_integrator_state_changes_the_continuation(tmp_path, monkeypatch):
    # negative control for the test above: CheapSynchronousRK2 predicts from the previous
    # step's midpoint derivatives, so a restore that drops them must change the result
    straight = build(integrator="CheapSynchronousRK2")
    c = controller(straight)
    c.step(6)
    path = c.write_restart(str(tmp_path / "r.h5"))
    c.step(4)
    resumed = build(integrator="CheapSynchronousRK2")
    monkeypatch.setattr(type(resumed.integrator), "restore_restart_state",
                        lambda self, values: self.forget_history())
    c2 = controller(resumed, restore=path)
    c2.step(4)
    a = straight.db.node_lists[0].position.values
    b = resumed.db.node_lists[0].position.values
    assert not np.array_equal(a, b)


def test_layout(tmp_path):
    p = build(n=4)
    c = controller(p, metadata={"who": "test"})
    c.step(3)
    path = c.write_restart(str(tmp_path / "layout.h5"))
    with h5py.File(path, "r") as f:
        a = f.attrs
        assert a["format"] == rs.FORMAT_NAME
        assert int(a["format_version"]) == rs.FORMAT_VERSION
        assert a["spheral_version"] == sph.__version__
        assert int(a["cycle"]) == 3
        assert float(a["time"]) == p.integrator.current_time
        assert json.loads(a["metadata"]) == {"who": "test"}
        assert json.loads(a["node_lists"]) == ["balls"]
        g = f["node_lists/balls"]
        assert int(g.attrs["n_internal"]) == 4
        assert set(g) == set(p.db.node_lists[0].fields)
        np.testing.assert_array_equal(g["position"][()], p.db.node_lists[0].position.values)
        assert g["H"].shape == (4, 1, 1)
        assert g["mass"].fletcher32
        pk = f["packages/Oscillator"]
        assert pk.attrs["class"] == "Oscillator"
        assert pk["phase balls"].attrs["kind"] == "field"
        assert pk["kicks"].attrs["kind"] == "array"
        assert int(pk["finalize calls"].attrs["value"]) == 3
        assert f["integrator"].attrs["class"] == "ForwardEuler"
    assert not [x for x in os.listdir(tmp_path) if x.endswith(".tmp")]


def test_names_with_slashes_round_trip(tmp_path):
    nodes = sph.NodeList("a/b %2F", n=3, dim=1)
    nodes.position.values[:, 0] = [1.0, 2.0, 3.0]
    db = sph.DataBase([nodes])
    integ = make_integrator("ForwardEuler", db, [Oscillator(db)])
    c = Controller(integ, progress=False, print_stats=False)
    c.step(2)
    path = c.write_restart(str(tmp_path / "slash.h5"))
    r = rs.read_restart(path)
    assert r.node_lists == ["a/b %2F"]
    np.testing.assert_array_equal(r.field("a/b %2F", "position"), nodes.position.values)


# -- refusal of bad files ----------------------------------------------------------------

@pytest.fixture
def written(tmp_path):
    p = build(n=5)
    c = controller(p)
    c.step(4)
    return p, c.write_restart(str(tmp_path / "good.h5"))


def running_after_startup(n=5, integrator="ForwardEuler"):
    p = build(n=n, integrator=integrator)
    c = controller(p)
    c.step(2)
    return p, c


def refused(path, match, n=5, integrator="ForwardEuler", problem=None):
    """Restoring ``path`` raises RestartError matching ``match``; nothing was changed."""
    if problem is None:
        p, c = running_after_startup(n, integrator)
    else:
        p = problem
        c = controller(p)
    before = durable(p)
    with pytest.raises(sph.RestartError, match=match):
        c.restore(path)
    assert_identical(before, durable(p))
    return p


def rewrite(path, out, edit):
    """Read ``path`` into a tree, apply ``edit(tree)``, write it with a valid digest."""
    r = rs.read_restart(path)
    tree = r.tree
    edit(tree)
    tree.attrs["digest"] = digest(tree)
    atomic_write(out, lambda f: write_tree(f, tree))
    return out


def test_missing_file(tmp_path):
    refused(str(tmp_path / "nope.h5"), "does not exist")


def test_truncated_file(written, tmp_path):
    _, path = written
    data = open(path, "rb").read()
    cut = tmp_path / "cut.h5"
    cut.write_bytes(data[: len(data) // 2])
    refused(str(cut), r"truncated|corrupted")


def test_not_hdf5(tmp_path):
    bad = tmp_path / "text.h5"
    bad.write_text("hello")
    refused(str(bad), "not a readable HDF5 file")


def test_corrupted_dataset_bytes(written, tmp_path):
    p, path = written
    raw = bytearray(open(path, "rb").read())
    needle = np.ascontiguousarray(p.db.node_lists[0].position.values).tobytes()
    at = raw.find(needle)
    assert at >= 0
    raw[at + 3] ^= 0xFF
    bad = tmp_path / "flipped.h5"
    bad.write_bytes(bytes(raw))
    refused(str(bad), "corrupted")


def test_edited_attribute_breaks_the_digest(written, tmp_path):
    _, path = written
    bad = tmp_path / "edited.h5"
    bad.write_bytes(open(path, "rb").read())
    with h5py.File(bad, "a") as f:
        f["integrator"].attrs["time"] = 123.0
    refused(str(bad), "corrupted: its content digest")


def test_missing_digest(written, tmp_path):
    _, path = written
    bad = tmp_path / "nodigest.h5"
    bad.write_bytes(open(path, "rb").read())
    with h5py.File(bad, "a") as f:
        del f.attrs["digest"]
    refused(str(bad), "no 'digest'")


def test_other_format_version(written, tmp_path):
    _, path = written

    def edit(tree):
        tree.attrs["format_version"] = np.asarray(rs.FORMAT_VERSION + 1)
    out = rewrite(path, str(tmp_path / "v2.h5"), edit)
    refused(out, f"format version {rs.FORMAT_VERSION + 1}.*reads format version "
                 f"{rs.FORMAT_VERSION}")


def test_not_a_restart_file(tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3.0)
    refused(str(other), "not a spheral restart file")


def test_wrong_node_count(written):
    _, path = written
    refused(path, r"node list 'balls' has 5 internal nodes in the file, 6 in the running", n=6)


def test_missing_field(written, tmp_path):
    _, path = written

    def edit(tree):
        del tree.groups["node_lists"].groups["balls"].data["velocity"]
    refused(rewrite(path, str(tmp_path / "nofield.h5"), edit),
            r"node list 'balls' lacks field\(s\) \['velocity'\]")


def test_field_shape_mismatch(written, tmp_path):
    _, path = written

    def edit(tree):
        g = tree.groups["node_lists"].groups["balls"]
        g.data["velocity"] = np.zeros((5, 2))
    refused(rewrite(path, str(tmp_path / "shape.h5"), edit),
            r"field 'velocity' of node list 'balls' has shape \(5, 2\) in the file, \(5, 1\)")


def test_missing_package_entry_reaches_the_restore_hook(written, tmp_path):
    # a package with restore_restart_fields decides about entries itself; the Oscillator's
    # hook needs 'kicks', so the restore fails and everything is put back
    _, path = written

    def edit(tree):
        del tree.groups["packages"].groups["Oscillator"].groups["kicks"]
    refused(rewrite(path, str(tmp_path / "nokicks.h5"), edit),
            r"failed while applying package 'Oscillator'.restore_restart_fields: 'kicks'; the "
            r"running state was put back as it was")


def test_other_integrator(written):
    _, path = written
    refused(path, "written by integrator ForwardEuler, the running integrator is "
                  "SynchronousRK2", integrator="SynchronousRK2")


def test_other_packages(written):
    _, path = written
    nodes = sph.NodeList("balls", n=5, dim=1)
    db = sph.DataBase([nodes])

    class Other(Oscillator):
        def label(self):
            return "Other"
    problem = sph.scenes.Problem(db=db, integrator=make_integrator("ForwardEuler", db, [Other(db)]),
                                 goal_time=1.0)
    refused(path, r"the file has packages \['Oscillator'\], the running problem \['Other'\]",
            problem=problem)


def test_other_node_lists(written):
    _, path = written
    nodes = sph.NodeList("stones", n=5, dim=1)
    db = sph.DataBase([nodes])
    problem = sph.scenes.Problem(db=db, integrator=make_integrator("ForwardEuler", db,
                                                                   [Oscillator(db)]),
                                 goal_time=1.0)
    refused(path, r"the file has node lists \['balls'\], the running problem \['stones'\]",
            problem=problem)


def test_failing_restore_hook_puts_the_state_back(written, monkeypatch):
    _, path = written
    p, c = running_after_startup()
    before = durable(p)

    def broken(self, values):
        self.kicks[...] = -1.0
        raise RuntimeError("disk on fire")
    monkeypatch.setattr(Oscillator, "restore_restart_fields", broken)
    with pytest.raises(sph.RestartError, match="failed while applying package 'Oscillator'"
                                               r".restore_restart_fields: disk on fire"):
        c.restore(path)
    monkeypatch.undo()
    assert_identical(before, durable(p))


def test_unstorable_restart_field_is_named(tmp_path, monkeypatch):
    p = build()
    c = controller(p)
    monkeypatch.setattr(Oscillator, "restart_fields", lambda self: {"thing": object()})
    with pytest.raises(sph.RestartError, match="package 'Oscillator': restart field 'thing' "
                                               "is a object"):
        c.write_restart(str(tmp_path / "x.h5"))
    assert not list(tmp_path.iterdir())


def test_failed_write_keeps_the_previous_file(written, monkeypatch):
    p, path = written
    original = open(path, "rb").read()
    c = controller(p, initialize=False)
    c.step(1)

    def boom(h5, tree):
        h5.create_dataset("partial", data=np.zeros(3))
        raise OSError("device full")
    # the writer of every restart tree (spheral.io._tree.write_stamped) fails half-way
    monkeypatch.setattr(tree_module, "write_tree", boom)
    with pytest.raises(sph.RestartError, match="could not write restart file.*device full"):
        c.write_restart(path)
    assert open(path, "rb").read() == original
    assert sorted(os.listdir(os.path.dirname(path))) == ["good.h5"]
    assert rs.read_restart(path).cycle == 4


def test_scalar_restart_field_needs_a_restore_hook(tmp_path, monkeypatch):
    p = build()
    c = controller(p)
    c.step(2)
    path = c.write_restart(str(tmp_path / "s.h5"))
    p2 = build()
    c2 = controller(p2)
    monkeypatch.delattr(Oscillator, "restore_restart_fields")
    with pytest.raises(sph.RestartError, match="'finalize calls' of package 'Oscillator' is a "
                                               "scalar, which cannot be restored in place"):
        c2.restore(path)


# -- policies and boundaries --------------------------------------------------------------

class CountingPolicy(IncrementState):
    """An increment policy that counts its own updates (durable policy data)."""

    def __init__(self):
        super().__init__()
        self.calls = np.zeros(1)

    def update(self, key, state, derivs, multiplier, t, dt):
        self.calls += 1
        super().update(key, state, derivs, multiplier, t, dt)

    def restart_fields(self):
        return {"calls": self.calls}


class PolicyOscillator(Oscillator):
    def __init__(self, db=None, **kw):
        super().__init__(db, **kw)
        self.policy = CountingPolicy()

    def register_state(self, db, state):
        for nl in db.node_lists:
            state.enroll(nl.position, self.policy)
            state.enroll(nl.velocity, IncrementState(wildcard_derivs=True))
            state.enroll(nl.mass)


class RecordingBoundary:
    """A boundary without ghosts that keeps durable state (like ConstantVelocityBoundary)."""

    def __init__(self):
        self.velocities = np.array([1.5, -2.0])
        self.restored = None

    def set_ghost_nodes(self, db):
        pass

    def update_ghost_nodes(self, db):
        pass

    def apply_ghost_boundary(self, field):
        pass

    def finalize_ghost_boundary(self):
        pass

    def set_violation_nodes(self, db):
        pass

    def enforce_boundary(self, state):
        pass

    def restart_state(self):
        return {"velocities": self.velocities, "label": "wall", "nested": {"k": 3}}

    def restore_restart_state(self, values):
        self.restored = values
        self.velocities[...] = values["velocities"]


def policy_problem():
    nodes = sph.NodeList("balls", n=4, dim=1)
    nodes.position.values[:, 0] = np.linspace(0.2, 0.8, 4)
    db = sph.DataBase([nodes])
    pkg = PolicyOscillator(db)
    bc = RecordingBoundary()
    pkg.append_boundary(bc)
    return pkg, bc, make_integrator("ForwardEuler", db, [pkg])


def test_policy_and_boundary_state_round_trip(tmp_path):
    pkg, bc, integ = policy_problem()
    c = Controller(integ, progress=False, print_stats=False)
    c.step(3)
    assert pkg.policy.calls[0] == 3
    bc.velocities[...] = [7.0, 8.0]
    path = c.write_restart(str(tmp_path / "pb.h5"))
    with h5py.File(path, "r") as f:
        assert list(f["policies"]) == ["position|balls"]
        assert f["policies/position|balls"].attrs["class"] == "CountingPolicy"
        assert f["boundaries/0"].attrs["class"] == "RecordingBoundary"
    pkg2, bc2, integ2 = policy_problem()
    Controller(integ2, restore=path, progress=False, print_stats=False)
    assert pkg2.policy.calls[0] == 3
    np.testing.assert_array_equal(bc2.velocities, [7.0, 8.0])
    assert bc2.restored["label"] == "wall" and bc2.restored["nested"] == {"k": 3}


def test_missing_entry_without_a_restore_hook_is_refused(tmp_path):
    pkg, bc, integ = policy_problem()
    c = Controller(integ, progress=False, print_stats=False)
    c.step(1)
    path = c.write_restart(str(tmp_path / "pb.h5"))

    def edit(tree):
        del tree.groups["policies"].groups["position|balls"].groups["calls"]
    out = rewrite(path, str(tmp_path / "nocalls.h5"), edit)
    pkg2, bc2, integ2 = policy_problem()
    c2 = Controller(integ2, progress=False, print_stats=False)
    with pytest.raises(sph.RestartError, match=r"policy CountingPolicy on 'position\|balls': the "
                                               r"file lacks restart field\(s\) \['calls'\]"):
        c2.restore(out)
    assert pkg2.policy.calls[0] == 0


def test_boundary_mismatch_is_refused(tmp_path):
    pkg, bc, integ = policy_problem()
    c = Controller(integ, progress=False, print_stats=False)
    path = c.write_restart(str(tmp_path / "pb.h5"))
    pkg2, bc2, integ2 = policy_problem()
    pkg2.clear_boundaries()
    c2 = Controller(integ2, progress=False, print_stats=False)
    with pytest.raises(sph.RestartError, match=r"boundaries differ: the file has "
                                               r"\['RecordingBoundary'\], the running problem \[\]"):
        c2.restore(path)


# -- names -------------------------------------------------------------------------------------

def test_rank_and_cycle_paths():
    assert rs.restart_path("out/run", 42) == "out/run_cycle000042.h5"
    assert rs.rank_path("out/run_cycle000042.h5", rank=0, size=1) == "out/run_cycle000042.h5"
    assert rs.rank_path("out/run_cycle000042.h5", rank=3, size=4) == \
        "out/run_cycle000042_rank0003.h5"
    assert rs.rank_path("out/run_cycle000042_rank0001.h5", rank=2, size=4) == \
        "out/run_cycle000042_rank0002.h5"


def test_file_of_another_rank_is_refused(written, tmp_path):
    _, path = written

    def edit(tree):
        tree.attrs["rank"] = np.asarray(1)
        tree.attrs["n_ranks"] = np.asarray(2)
    out = rewrite(path, str(tmp_path / "rank1.h5"), edit)
    refused(out, "written by rank 1 of 2; this is rank 0 of 1")
