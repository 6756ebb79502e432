"""The snapshots' XDMF time series: read back with a plain XML parser and h5py."""

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest

import spheral as sph
from spheral.cli import main
from spheral.io.xdmf import xdmf_arrays


def _resolve(series, item):
    """The array a DataItem names, read with h5py."""
    file, dataset = item.text.strip().split(":", 1)
    with h5py.File(Path(series).parent / file, "r") as f:
        return f[dataset][...]


@pytest.mark.parametrize("geometry, dim", [("planar", 1), ("cylindrical", 2)])
def test_cli_snapshots_make_a_time_series(tmp_path, capsys, geometry, dim):
    out = tmp_path / "run"
    code = main(["run", "noh", "--set", f"geometry={geometry}", "--set", "n=16", "--set",
                 "goal_time=0.05", "--snapshot-every", "3", "--out", str(out), "--no-plot"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    series = Path(summary["files"]["series"])
    snapshots = summary["files"]["snapshots"]
    assert series.suffix == ".xdmf" and len(snapshots) >= 2
    root = ET.parse(series).getroot()
    assert root.tag == "Xdmf"
    steps = root.find("Domain/Grid[@CollectionType='Temporal']").findall("Grid")
    assert len(steps) == len(snapshots)
    times = [float(g.find("Time").get("Value")) for g in steps]
    assert times == sorted(times) and times[0] > 0.0
    # the last step is the state the snapshot holds, padded to 3D for the readers
    last = steps[-1].find("Grid")
    snap = sph.io.read_snapshot(snapshots[-1])
    gas = snap["node_lists"]["gas"]
    n = gas["mass"].shape[0]
    assert last.get("Name") == "gas"
    assert last.find("Topology").get("NumberOfElements") == str(n)
    x = _resolve(series, last.find("Geometry/DataItem"))
    assert x.shape == (n, 3)
    np.testing.assert_array_equal(x[:, :dim], gas["position"])
    assert np.all(x[:, dim:] == 0.0)
    attributes = {a.get("Name"): a for a in last.findall("Attribute")}
    assert {"mass", "mass density", "specific thermal energy", "velocity", "H"} <= set(attributes)
    assert attributes["velocity"].get("AttributeType") == "Vector"
    assert attributes["H"].get("AttributeType") == "Tensor"
    np.testing.assert_array_equal(_resolve(series, attributes["mass density"].find("DataItem")),
                                  gas["mass density"])
    # scalars are read where the snapshot keeps them; padded data has its own copy
    assert ":/node_lists/gas/mass density" in attributes["mass density"].find("DataItem").text
    assert ":/xdmf/0/" in attributes["velocity"].find("DataItem").text
    v = _resolve(series, attributes["velocity"].find("DataItem"))
    np.testing.assert_array_equal(v[:, :dim], gas["velocity"])
    H = _resolve(series, attributes["H"].find("DataItem")).reshape(n, 3, 3)
    np.testing.assert_array_equal(H[:, :dim, :dim], gas["H"])
    for a in attributes.values():
        item = a.find("DataItem")
        assert tuple(int(s) for s in item.get("Dimensions").split()) == \
            _resolve(series, item).shape


def test_series_skips_empty_lists_and_fields_readers_cannot_show():
    full = sph.FluidNodeList("full", n=3, dim=2)
    empty = sph.FluidNodeList("empty", n=0, dim=2)
    full._fields["odd shape"] = sph.Field("odd shape", full, (4,))   # as a subclass may
    db = sph.DataBase([full, empty])
    arrays, lists = xdmf_arrays(db)
    assert [name for name, *_ in lists] == ["full"]
    names = [f[0] for f in lists[0][3]]
    assert "odd shape" not in names and "mass density" in names
    assert set(arrays) == {"0"} and arrays["0"]["position"].shape == (3, 3)


def test_a_restarted_run_continues_the_series(tmp_path, capsys):
    out = tmp_path / "run"
    common = ["--snapshot-every", "2", "--no-plot", "--quiet"]
    code = main(["run", "noh", "--set", "n=16", "--set", "goal_time=0.05", "--restart-every",
                 "4", "--max-steps", "7", "--out", str(out), *common])
    assert code == 0, capsys.readouterr().err
    series = out / "snapshots" / "noh.xdmf"

    def cycles():
        steps = ET.parse(series).getroot().find("Domain/Grid").findall("Grid")
        return [int(g.get("Name").split()[-1]) for g in steps]

    assert cycles() == [2, 4, 6]
    # continue from cycle 4: the snapshots before it stay, the later ones are made again,
    # and --snapshot-every is remembered
    code = main(["restart", str(out / "restart" / "noh_cycle000004.h5"), "--no-plot",
                 "--quiet"])
    assert code == 0, capsys.readouterr().err
    got = cycles()
    assert got[:3] == [2, 4, 6] and len(got) > 3 and got == sorted(set(got))
    summary = json.loads((out / "summary.json").read_text())
    assert Path(summary["files"]["series"]) == series
    for step in ET.parse(series).getroot().find("Domain/Grid").findall("Grid"):
        item = step.find("Grid/Geometry/DataItem")
        assert (series.parent / item.text.strip().split(":", 1)[0]).exists()


def test_in_3d_only_tensors_and_awkward_names_are_copied():
    gas = sph.FluidNodeList("gas", n=4, dim=3)
    odd = sph.FluidNodeList("a:b", n=2, dim=3)
    arrays, lists = xdmf_arrays(sph.DataBase([gas, odd]))
    (name, n, position, fields), (oname, _, oposition, ofields) = lists
    assert position == "/node_lists/gas/position" and set(arrays["0"]) == {
        key for f in fields if f[1] == "Tensor" for key in [f[2].rsplit("/", 1)[1]]}
    assert all(f[2].startswith("/node_lists/") for f in fields if f[1] != "Tensor")
    # a ':' in the node list's name would split the reader's "file:path": copied
    assert oposition == "/xdmf/1/position"
    assert all(f[2].startswith("/xdmf/1/") for f in ofields)
