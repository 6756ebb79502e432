"""Snapshots: the state of a problem at one time, as HDF5 for analysis and plotting.

Unlike a restart file, a snapshot is meant to be read by people and other tools: it holds
the node-list fields (internal nodes), the package fields that the packages declare through
``restart_fields()``, and any extra arrays the caller adds; nothing is checked against a
running problem on reading.

Layout
------
``/`` attributes ``format`` (``"spheral-snapshot"``), ``format_version``,
``spheral_version``, ``time``, ``cycle``, ``dim``, ``node_lists`` (JSON list, the order),
``metadata`` (JSON) and ``digest``. ``/node_lists/<name>/<field>`` datasets of shape
``(n_internal, *value_shape)``; ``/packages/<label>/<name>`` datasets (a FieldList entry
becomes a group with one dataset per node list); ``/extra/<name>`` datasets; in snapshots
written for a time series, ``/xdmf`` (see :mod:`spheral.io.xdmf`). Names are
percent-encoded as in :mod:`spheral.io.restart`.
"""

import json
import os

import numpy as np

from ..errors import RestartError
from ..field import Field, FieldList
from ._tree import Node, atomic_write, decode_name, digest, encode_name, normalize, read_tree
from ._tree import to_python, write_tree

__all__ = ["SNAPSHOT_FORMAT", "write_snapshot", "read_snapshot"]

SNAPSHOT_FORMAT = "spheral-snapshot"
SNAPSHOT_VERSION = 1


def write_snapshot(path, db, time=0.0, cycle=0, packages=(), extra=None, metadata=None,
                   for_series=None):
    """Write the fields of ``db`` (and of ``packages``) to an HDF5 file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        File to write; parent directories are created.
    db : DataBase
    time : float, optional
    cycle : int, optional
    packages : iterable of Physics, optional
        Their ``restart_fields()`` are written under ``/packages/<label>``.
    extra : mapping of str -> array_like, optional
        Further arrays (e.g. the analytic solution) written under ``/extra``.
    metadata : mapping, optional
        JSON-serialisable facts (scene, options, ...).
    for_series : dict, optional
        The arrays of :func:`spheral.io.xdmf.xdmf_arrays`, written under ``/xdmf`` for the
        XDMF time series.

    Returns
    -------
    str
        ``path``.
    """
    from .restart import _labels, _spheral_version

    root = Node()
    root.attrs.update({
        "format": SNAPSHOT_FORMAT,
        "format_version": normalize(SNAPSHOT_VERSION),
        "spheral_version": _spheral_version(),
        "time": normalize(float(time)),
        "cycle": normalize(int(cycle)),
        "dim": normalize(int(db.dim or 0)),
        "node_lists": json.dumps([nl.name for nl in db.node_lists]),
        "metadata": json.dumps({} if metadata is None else dict(metadata), sort_keys=True,
                               default=str),
    })
    nls = root.group("node_lists")
    for nl in db.node_lists:
        g = nls.group(encode_name(nl.name))
        g.attrs["class"] = type(nl).__name__
        for name, field in nl.fields.items():
            g.data[encode_name(name)] = normalize(np.array(field.values))
    packages = list(packages)
    pk = root.group("packages")
    for label, p in zip(_labels(packages), packages):
        hook = getattr(p, "restart_fields", None)
        entries = hook() if callable(hook) else {}
        g = pk.group(encode_name(label))
        for name, value in dict(entries).items():
            if isinstance(value, Field):
                g.set(encode_name(name), np.array(value.values))
            elif isinstance(value, FieldList):
                sub = g.group(encode_name(name))
                for f in value:
                    sub.set(encode_name(f.node_list.name), np.array(f.values))
            else:
                try:
                    g.set(encode_name(name), value)
                except TypeError:
                    continue  # not numeric: nothing a reader could use
    if for_series:
        from .xdmf import XDMF_GROUP

        xg = root.group(XDMF_GROUP)
        for index, arrays in for_series.items():
            sub = xg.group(index)
            for name, value in arrays.items():
                sub.set(name, value)
    if extra:
        ex = root.group("extra")
        for name, value in extra.items():
            ex.set(encode_name(name), np.asarray(value))
    root.attrs["digest"] = digest(root)
    path = os.fspath(path)
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        return atomic_write(path, lambda f: write_tree(f, root))
    except OSError as exc:
        raise RestartError(f"could not write snapshot {path!r}: {exc}") from exc


def _plain(node):
    out = {decode_name(k): to_python(v) for k, v in node.attrs.items()}
    out.update({decode_name(k): v for k, v in node.data.items()})
    out.update({decode_name(k): _plain(g) for k, g in node.groups.items()})
    return out


def read_snapshot(path):
    """Read a snapshot into nested dicts.

    Returns
    -------
    dict
        ``{"time", "cycle", "dim", "metadata", "node_lists": {name: {field: array}},
        "packages": {...}, "extra": {...}}``.

    Raises
    ------
    RestartError
        The file is missing, unreadable, corrupted or not a spheral snapshot.
    """
    import h5py

    path = os.fspath(path)

    def damaged(what, exc):
        raise RestartError(f"snapshot {path!r}: cannot read {what} ({exc}); the file is "
                           "corrupted or truncated") from exc

    try:
        with h5py.File(path, "r") as f:
            tree = read_tree(f, damaged)
    except FileNotFoundError:
        raise RestartError(f"snapshot {path!r} does not exist") from None
    except OSError as exc:
        raise RestartError(f"snapshot {path!r} is not a readable HDF5 file ({exc})") from exc
    if tree.attrs.get("format") != SNAPSHOT_FORMAT:
        raise RestartError(f"{path!r} is not a spheral snapshot (format "
                           f"{tree.attrs.get('format')!r})")
    if tree.attrs.get("digest") != digest(tree):
        raise RestartError(f"snapshot {path!r} is corrupted: its content digest does not match")
    a = tree.attrs
    return {
        "time": float(to_python(a["time"])),
        "cycle": int(to_python(a["cycle"])),
        "dim": int(to_python(a["dim"])),
        "metadata": json.loads(a.get("metadata") or "{}"),
        "node_lists": {decode_name(k): _plain(g) for k, g in tree.groups["node_lists"].groups.items()},
        "packages": _plain(tree.groups["packages"]) if "packages" in tree.groups else {},
        "extra": _plain(tree.groups["extra"]) if "extra" in tree.groups else {},
    }
