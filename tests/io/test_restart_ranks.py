"""Restart files between rank counts, on files alone (spheral.io.gather_restart and
scatter_restart): a serial file scattered to K ranks and gathered back is the same file,
each part holds the nodes distribute would give its rank, and what cannot be combined is
refused by name. Continuing from them under mpiexec: tests/mpi."""

import h5py
import numpy as np
import pytest

from spheral import RestartError
from spheral._domains import owners
from spheral.controller import Controller
from spheral.io import gather_restart, read_restart, scatter_restart
from spheral.io._tree import digest, read_tree, write_tree
from spheral.scenes import load


def _written(tmp_path, scene="noh", steps=6, **opts):
    p = load(scene, **opts).build()
    c = Controller(p.integrator, progress=False, print_stats=False)
    c.step(steps)
    return p, c.write_restart(str(tmp_path / "run.h5"))


def _tree(path):
    with h5py.File(path, "r") as f:
        return read_tree(f, None)


def _flat(node, path=""):
    out = {}
    for k, v in node.attrs.items():
        out[f"{path}@{k}"] = v
    for k, v in node.data.items():
        out[f"{path}/{k}"] = v
    for k, g in node.groups.items():
        out.update(_flat(g, f"{path}/{k}"))
    return out


def _same(a, b):
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape \
            and a.tobytes() == b.tobytes()
    return a == b


@pytest.mark.parametrize("scene,opts", [("noh", {"geometry": "cylindrical", "n": 12}),
                                        ("sod", {"n": 40})])
@pytest.mark.parametrize("ranks", [2, 3])
def test_scattered_and_gathered_back_is_the_same_file(tmp_path, scene, opts, ranks):
    _, path = _written(tmp_path, scene, **opts)
    parts = scatter_restart(path, ranks, out=tmp_path / "parts" / "run.h5")
    assert parts == [str(tmp_path / "parts" / f"run_rank{r:04d}.h5") for r in range(ranks)]
    back = gather_restart(parts[1], out=tmp_path / "back.h5")
    a, b = _flat(_tree(path)), _flat(_tree(back))
    assert a.keys() == b.keys()
    differ = [k for k in a if not _same(a[k], b[k]) and k not in ("@created", "@digest")]
    assert differ == []
    # the SPH dt votes, and CheapSynchronousRK2's midpoints, are among what moved
    assert any("dt votes" in k for k in a)
    if a["/integrator@class"] == "CheapSynchronousRK2":
        assert any("/midpoint/" in k for k in a)


def test_each_part_holds_the_nodes_distribute_gives_its_rank(tmp_path):
    p, path = _written(tmp_path, "noh", geometry="cylindrical", n=12)
    parts = scatter_restart(path, 3)
    whole = _tree(path).groups["integrator"].groups["state"].groups["midpoint"].data
    nl = p.db.node_lists[0]
    want = owners(np.array(nl.position.values), np.ones(nl.n_internal), 3)
    seen = []
    for r, part in enumerate(parts):
        t = _tree(part)
        ids = t.groups["domain"].data["gas"]
        assert np.array_equal(ids, (want == r).nonzero()[0])
        g = t.groups["node_lists"].groups["gas"]
        assert int(g.attrs["n_internal"]) == ids.size
        assert np.array_equal(g.data["position"], nl.position.values[ids])
        # the integrator's node-ordered state (CheapSynchronousRK2's midpoints) follows
        mid = t.groups["integrator"].groups["state"].groups["midpoint"].data
        assert mid and all(np.array_equal(v, whole[k][ids]) for k, v in mid.items())
        assert (int(t.attrs["rank"]), int(t.attrs["n_ranks"])) == (r, 3)
        classes = [t.groups["boundaries"].groups[k].attrs["class"]
                   for k in sorted(t.groups["boundaries"].groups, key=int)]
        assert classes == ["ReflectingBoundary", "ReflectingBoundary", "DistributedBoundary"]
        seen.append(ids)
    assert np.array_equal(np.sort(np.concatenate(seen)), np.arange(nl.n_internal))


def test_a_serial_run_is_told_how_to_read_a_divided_runs_set(tmp_path):
    _, path = _written(tmp_path, "sod", n=40)
    scatter_restart(path, 2, out=tmp_path / "two.h5")
    with pytest.raises(RestartError, match="gather_restart"):
        read_restart(tmp_path / "two.h5")
    with pytest.raises(RestartError, match="rank 1 of 2; this is rank 0 of 1.*gather_restart"):
        read_restart(tmp_path / "two_rank0001.h5")


def test_what_cannot_be_combined_is_refused_by_name(tmp_path):
    _, path = _written(tmp_path, "sod", n=40)
    with pytest.raises(RestartError, match="names no set of per-rank"):
        gather_restart(path)
    with pytest.raises(RestartError, match="ranks must be an integer >= 2"):
        scatter_restart(path, 1)
    parts = scatter_restart(path, 3, out=tmp_path / "p.h5")
    with pytest.raises(RestartError, match="gather the set into one serial file first"):
        scatter_restart(parts[0], 2)
    # a value that is not over nodes, made to differ in rank 2's file
    t = _tree(parts[2])
    t.groups["integrator"].attrs["dt_multiplier"] = np.asarray(0.5)
    t.attrs["digest"] = digest(t)
    with h5py.File(parts[2], "w") as f:
        write_tree(f, t)
    with pytest.raises(RestartError, match="the integrator attribute 'dt_multiplier' "
                       "differs between the files of ranks 0 and 2"):
        gather_restart(tmp_path / "p.h5")
    import os

    os.remove(parts[1])
    with pytest.raises(RestartError, match="lacks the file of rank 1 of 3"):
        gather_restart(tmp_path / "p.h5")


def test_a_global_id_in_two_files_is_refused(tmp_path):
    _, path = _written(tmp_path, "sod", n=40)
    parts = scatter_restart(path, 2, out=tmp_path / "p.h5")
    t0, t1 = _tree(parts[0]), _tree(parts[1])
    ids = np.array(t1.groups["domain"].data["gas"])
    ids[0] = t0.groups["domain"].data["gas"][0]
    t1.groups["domain"].data["gas"] = ids
    t1.attrs["digest"] = digest(t1)
    with h5py.File(parts[1], "w") as f:
        write_tree(f, t1)
    with pytest.raises(RestartError, match="global id of node list 'gas' is in more than one"):
        gather_restart(tmp_path / "p.h5")


def test_sph_dt_votes_come_back_from_the_nodes_that_cast_them(tmp_path):
    """The votes are stored at their nodes: restored whole they give the same dt and
    reason; with the voting node gone (another rank's), that kind votes inf."""
    p = load("sod", n=40).build()
    Controller(p.integrator, progress=False, print_stats=False).step(3)
    sph = next(q for q in p.integrator.packages if q.label() == "SPH")
    before = sph.dt(p.db, None, None, 0.0)
    values = {k: np.array(getattr(v, "values", v)) if not isinstance(v, str) else v
              for k, v in sph.restart_fields().items()}
    sph.restore_restart_fields(values)
    assert sph.dt(p.db, None, None, 0.0) == before
    votes = values["gas dt votes"]
    k = int(np.argmin(votes.min(axis=0)))
    votes[np.argmin(votes[:, k]), k] = np.inf
    sph.restore_restart_fields(values)
    dt, _ = sph.dt(p.db, None, None, 0.0)
    assert dt > before[0]



def test_redivide_refuses_what_it_cannot_do(tmp_path, capsys):
    from spheral.cli import main

    _, path = _written(tmp_path, "sod", n=40)
    assert main(["redivide", path, "--ranks", "1"]) == 2
    assert "is a serial restart file already" in capsys.readouterr().err
    assert main(["redivide", path, "--ranks", "2"]) == 2
    assert "--out is needed for K > 1" in capsys.readouterr().err
    out = str(tmp_path / "two" / "run.h5")
    assert main(["redivide", path, "--ranks", "2", "--out", out]) == 0
    assert "continue with: mpiexec -n 2 spheral restart " + out in capsys.readouterr().out
    assert main(["redivide", str(tmp_path / "two" / "run_rank0001.h5"), "--ranks", "1"]) == 2
    assert f"give the logical name, {out!r}" in capsys.readouterr().err
    assert main(["redivide", out, "--ranks", "0"]) == 2
    assert main(["redivide", out, "--ranks", "1"]) == 0
    assert read_restart(out).cycle == read_restart(path).cycle
