"""XDMF time series over the HDF5 snapshots, for ParaView and VisIt.

A run's snapshots become one time series that ParaView and VisIt open directly: an XDMF
file (``<snapshot base>.xdmf``) describing, for each snapshot, one grid of points per node
list with every node-list field as a point attribute, its data read from the snapshot's
own HDF5 file. XDMF was chosen because both readers take it, it adds no dependency, and it
describes data in place instead of copying it into another format.

The readers want points and vectors in 3D and tensors as 3 x 3. Data already in that
shape is referenced where the snapshot keeps it (``/node_lists/<list>/<field>``): the
scalars, and in 3D the positions and vectors. What needs padding with zeros (positions and
vectors in 1D and 2D, rank-2 tensors, flattened to 9 components) is written for the series
under ``/xdmf/<list index>/`` (``position``, ``f0``, ``f1``, ...; the attribute carries the
field's own name), as is a field whose path an XDMF reader could misread (a ``:`` in its
name, or surrounding blanks). Fields of any other shape are left out of the series (they
stay in the snapshot).

Opening: ParaView, File > Open, choose the ``.xdmf`` file and the "Xdmf3ReaderS" (or
"XDMF Reader") reader; VisIt, File > Open, the ``.xdmf`` file.
"""

import os
import xml.etree.ElementTree as ET

import numpy as np

from ._tree import write_atomically

__all__ = ["XDMF_GROUP", "xdmf_arrays", "write_series", "read_series"]

_NUMBER = {"f": "Float", "i": "Int", "u": "UInt"}

#: The group of a snapshot that holds the series' arrays.
XDMF_GROUP = "xdmf"


def _for_readers(values, dim):
    """``(kind, array, in place)`` of a field's internal values for the readers (in place:
    already their shape), or None for a field they cannot show."""
    a = np.asarray(values)
    if a.dtype.kind not in _NUMBER:
        return None
    n = a.shape[0]
    shape = a.shape[1:]
    if shape == ():
        return "Scalar", a, True
    if shape == (dim,):
        if dim == 3:
            return "Vector", a, True
        out = np.zeros((n, 3), dtype=a.dtype)
        out[:, :dim] = a
        return "Vector", out, False
    if shape == (dim, dim):
        out = np.zeros((n, 3, 3), dtype=a.dtype)
        out[:, :dim, :dim] = a
        return "Tensor", out.reshape(n, 9), False
    return None


def _readable(path):
    return ":" not in path and path == path.strip()


def xdmf_arrays(db):
    """The arrays a snapshot holds for the series, and their description.

    Returns
    -------
    arrays : dict
        ``{list index (str): {array name: ndarray}}``, for ``/xdmf``: what the snapshot
        does not already hold in the readers' shape.
    lists : list
        One ``(node list name, n_internal, position dataset, [(field name, kind, dataset,
        shape, number type), ...])`` per node list with nodes; datasets are paths in the
        snapshot, kind is Scalar, Vector or Tensor.
    """
    from ._tree import encode_name

    arrays, lists = {}, []
    dim = int(db.dim or 0)
    for i, nl in enumerate(db.node_lists):
        n = nl.n_internal
        if n == 0 or dim == 0:
            continue
        mine, described, refs = {}, [], {}
        for k, (name, field) in enumerate(sorted(nl.fields.items())):
            got = _for_readers(field.values, dim)
            if got is None:
                continue
            kind, a, in_place = got
            key = "position" if name == "position" else f"f{k}"
            ref = f"/node_lists/{encode_name(nl.name)}/{encode_name(name)}"
            if not (in_place and _readable(ref)):
                mine[key] = a
                ref = f"/{XDMF_GROUP}/{i}/{key}"
            refs[name] = ref
            if name != "position":
                described.append((name, kind, ref, a.shape,
                                  (_NUMBER[a.dtype.kind], a.dtype.itemsize)))
        if mine:
            arrays[str(i)] = mine
        lists.append((nl.name, n, refs["position"], described))
    return arrays, lists


def _item(parent, shape, number, path):
    d = ET.SubElement(parent, "DataItem", Dimensions=" ".join(str(s) for s in shape),
                      NumberType=number[0], Precision=str(number[1]), Format="HDF")
    d.text = path
    return d


def write_series(path, entries):
    """Write the XDMF time series ``path`` (atomically).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.xdmf`` file.
    entries : iterable of (snapshot path, time, cycle, lists)
        One per snapshot, in time order; ``lists`` as returned by :func:`xdmf_arrays`,
        whose items may carry a fifth element, the file of their own data (the part of
        each MPI rank of a divided problem, in that rank's snapshot). Snapshot paths are
        written relative to the directory of ``path``.
    """
    path = os.fspath(path)
    base = os.path.dirname(os.path.abspath(path))
    root = ET.Element("Xdmf", Version="3.0")
    domain = ET.SubElement(root, "Domain")
    series = ET.SubElement(domain, "Grid", Name="spheral", GridType="Collection",
                           CollectionType="Temporal")
    for snap, time, cycle, lists in entries:
        step = ET.SubElement(series, "Grid", Name=f"cycle {cycle}", GridType="Collection",
                             CollectionType="Spatial")
        ET.SubElement(step, "Time", Value=repr(float(time)))
        for item in lists:
            name, n, position, fields = item[:4]
            own = item[4] if len(item) > 4 else snap
            rel = os.path.relpath(os.path.abspath(own), base).replace(os.sep, "/")
            grid = ET.SubElement(step, "Grid", Name=name, GridType="Uniform")
            ET.SubElement(grid, "Topology", TopologyType="Polyvertex",
                          NumberOfElements=str(n), NodesPerElement="1")
            geometry = ET.SubElement(grid, "Geometry", GeometryType="XYZ")
            _item(geometry, (n, 3), ("Float", 8), f"{rel}:{position}")
            for field, kind, dataset, shape, number in fields:
                attribute = ET.SubElement(grid, "Attribute", Name=field, AttributeType=kind,
                                          Center="Node")
                _item(attribute, shape, number, f"{rel}:{dataset}")
    ET.indent(root)
    text = '<?xml version="1.0" ?>\n' + ET.tostring(root, encoding="unicode") + "\n"
    # atomically, through a hidden temporary file that an interrupted run's clean-up finds
    return write_atomically(path, lambda fh: fh.write(text.encode("utf-8")))


def read_series(path):
    """The entries of the series ``path`` (as :func:`write_series` takes them), with the
    snapshot paths made absolute; ``[]`` if the file does not exist."""
    path = os.fspath(path)
    if not os.path.exists(path):
        return []
    base = os.path.dirname(os.path.abspath(path))
    entries = []
    for step in ET.parse(path).getroot().iterfind("Domain/Grid/Grid"):
        cycle = int(step.get("Name").split()[-1])
        time = float(step.find("Time").get("Value"))
        lists, snap = [], None
        for grid in step.iterfind("Grid"):
            n = int(grid.find("Topology").get("NumberOfElements"))
            own, position = grid.find("Geometry/DataItem").text.strip().rsplit(":", 1)
            snap = own if snap is None else snap
            fields = []
            for a in grid.iterfind("Attribute"):
                item = a.find("DataItem")
                dataset = item.text.strip().rsplit(":", 1)[1]
                shape = tuple(int(s) for s in item.get("Dimensions").split())
                fields.append((a.get("Name"), a.get("AttributeType"), dataset, shape,
                               (item.get("NumberType"), int(item.get("Precision")))))
            item = (grid.get("Name"), n, position, fields)
            lists.append(item if own == snap else item + (os.path.join(base, own),))
        if snap is not None:
            entries.append((os.path.join(base, snap), time, cycle, lists))
    return entries
