"""Restart files (HDF5): everything durable about a running problem, and its exact restore.

A restart file lets a run continue as if it had never stopped: continuing from it gives the
same numbers, bit for bit, as the uninterrupted run. It holds every durable value the
integrator, its packages, their policies and boundaries own; derived data (ghost nodes,
connectivity, the State and StateDerivatives registries) are rebuilt by the integrator.

File layout (format version 1)
------------------------------
Names of groups and datasets are percent-encoded (``/`` -> ``%2F``, ``%`` -> ``%25``), so
field names and registry keys may contain any character. Every dataset carries HDF5's
Fletcher-32 checksum; the root ``digest`` covers every attribute and dataset of the file.

``/`` attributes
    ``format`` (``"spheral-restart"``), ``format_version`` (int), ``spheral_version``,
    ``time``, ``cycle``, ``last_dt``, ``dt_multiplier`` (the integrator clock, copied from
    ``/integrator``), ``dim``, ``node_lists`` and ``packages`` (JSON lists: the order),
    ``rank``, ``n_ranks``, ``created`` (UTC, ISO 8601), ``metadata`` (JSON object supplied
    by the writer, e.g. the command line's scene and options) and ``digest`` (SHA-256 hex).
``/node_lists/<name>``
    attributes ``class``, ``dim``, ``n_internal``; one dataset per field the node list owns
    (``NodeList.fields``: mass, position, velocity, H, work, and for fluids mass density and
    specific thermal energy), internal nodes only, shape ``(n_internal, *value_shape)``.
``/packages/<label>``
    attributes ``class``, ``index`` (position in ``integrator.packages``). One group per
    entry of ``package.restart_fields()``: ``<entry>`` with attribute ``kind`` and
    ``field``: dataset ``values`` (internal nodes), attribute ``node_list``;
    ``field_list``: one dataset per node list; ``array``: dataset ``values``;
    ``scalar``: attribute ``value``.
    A repeated label gets a ``#2``, ``#3``... suffix.
``/policies/<state key>``
    attribute ``class``; entries as for packages, from ``policy.restart_fields()`` of every
    policy of a ``State(db, packages)`` that defines the hook.
``/integrator``
    attributes ``class``, ``time``, ``cycle``, ``last_dt``, ``dt_multiplier``; group
    ``state`` holds ``integrator.restart_state()`` where defined (nested mappings become
    groups, arrays datasets, scalars and strings attributes).
``/boundaries/<i>``
    attribute ``class``; group ``state`` from ``boundary.restart_state()`` where defined.

Hooks
-----
Objects take part through optional methods, looked up with ``getattr``:

``package.restart_fields() -> {name: Field | FieldList | ndarray | scalar}``
    Package-owned durable data. Fields, field lists and arrays are restored in place, and
    the stored names must then be exactly the running ones. A package that also defines
    ``restore_restart_fields(values)`` receives every stored value instead (Field -> array
    of internal values, FieldList -> {node list: array}) and decides itself about entries
    it does not list at the moment (data that exists only after a first step, say);
    scalars need that hook, since a number cannot be restored in place.
``policy.restart_fields()`` / ``policy.restore_restart_fields(values)``
    The same for an update policy that carries durable data. Its package must keep the
    policy object across ``register_state`` calls for the data to matter.
``integrator.restart_state() -> mapping`` / ``integrator.restore_restart_state(mapping)``
    Integrator state beyond the clock (e.g. CheapSynchronousRK2's previous-step midpoint
    derivatives). The clock (``current_time``, ``current_cycle``, ``last_dt``,
    ``dt_multiplier``) is always stored and restored generically, before the hook runs.
``boundary.restart_state()`` / ``boundary.restore_restart_state(mapping)``
    Boundary state beyond construction parameters (e.g. constant velocities).

Restore is all-or-nothing: the file is read completely, its digest and format checked, and
every group compared with the running problem (node lists, node counts, field names and
shapes, packages, policies, integrator and boundary classes) before any value is assigned.
A mismatch raises :class:`~spheral.RestartError` naming what differs. Should a restore hook
raise while values are being applied, the durable state captured just before is put back.

Continuation is bit for bit when the restart is written at a cycle where the integrator
would rebuild ghost nodes and connectivity anyway (every cycle for the default
``update_boundary_frequency=1``); :func:`write_restart` warns otherwise.

Under MPI each rank writes and reads its own file, ``<stem>_rank<r><suffix>``
(:func:`rank_path`); a divided run's files also hold a group ``domain`` (one int64 dataset of
global ids per node list). Such a set restores on the same rank count;
:func:`spheral.io.gather_restart` makes one serial file of it and
:func:`spheral.io.scatter_restart` divides a serial file between K ranks.
"""

import json
import os

import numpy as np

from ..errors import RestartError
from ..field import Field, FieldList
from ._ranks import (_rank_size, match_division, names_divided_set, rank_path, restart_path,
                     write_division)
from ._tree import (
    Node,
    decode_name,
    digest,
    encode_name,
    normalize,
    read_tree,
    to_python,
    write_stamped,
)

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Restart",
    "write_restart",
    "read_restart",
    "restore_restart",
    "restart_path",
    "rank_path",
    "capture",
]

FORMAT_NAME = "spheral-restart"
FORMAT_VERSION = 1

_CLOCK = ("current_time", "current_cycle", "last_dt", "dt_multiplier")
_CLOCK_ATTRS = {"current_time": "time", "current_cycle": "cycle", "last_dt": "last_dt",
                "dt_multiplier": "dt_multiplier"}


# ---------------------------------------------------------------------------------------
# what the running problem consists of
# ---------------------------------------------------------------------------------------

def _packages(integrator):
    try:
        return list(integrator.packages)
    except (AttributeError, TypeError):
        raise RestartError(
            f"{type(integrator).__name__} has no 'packages' sequence; restarts need an "
            "integrator with db and packages") from None


def _boundaries(integrator, packages):
    """The unique boundaries, in first-seen order (integrator's own list if it has one)."""
    own = getattr(integrator, "boundaries", None)
    if own is not None and not callable(own):
        found = list(own)
    else:
        found = []
        for p in packages:
            for b in getattr(p, "boundaries", ()):
                if not any(b is x for x in found):
                    found.append(b)
    return found


def _labels(packages):
    labels, seen = [], {}
    for p in packages:
        label = str(p.label())
        seen[label] = seen.get(label, 0) + 1
        labels.append(label if seen[label] == 1 else f"{label}#{seen[label]}")
    return labels


def _policies(integrator, packages):
    """(key, policy) for each distinct policy with a ``restart_fields`` hook."""
    if not any(True for _ in packages):
        return []
    from ..state import State

    state = State(integrator.db, packages)
    out, seen = [], set()
    for name, per_key in sorted(state.policies.items()):
        for key, policy in sorted(per_key.items()):
            if id(policy) in seen or not callable(getattr(policy, "restart_fields", None)):
                continue
            seen.add(id(policy))
            out.append((key, policy))
    return out


def _clock(integrator):
    values = {}
    for attr in _CLOCK:
        if not hasattr(integrator, attr):
            raise RestartError(
                f"{type(integrator).__name__} has no attribute {attr!r}; restarts need the "
                f"integrator clock {list(_CLOCK)}")
        values[attr] = getattr(integrator, attr)
    values["current_time"] = float(values["current_time"])
    values["current_cycle"] = int(values["current_cycle"])
    values["last_dt"] = float(values["last_dt"])
    values["dt_multiplier"] = float(values["dt_multiplier"])
    return values


# ---------------------------------------------------------------------------------------
# capture: running problem -> tree
# ---------------------------------------------------------------------------------------

def _owned_entries(node, owner, entries):
    """Store a ``restart_fields()`` mapping under ``node``, one group per entry."""
    if not hasattr(entries, "items"):
        raise RestartError(f"{owner}: restart_fields() must return a mapping, got "
                           f"{type(entries).__name__}")
    for name, value in entries.items():
        g = node.group(encode_name(name))
        if isinstance(value, Field):
            g.attrs["kind"] = "field"
            g.attrs["node_list"] = value.node_list.name
            g.set("values", np.array(value.values))
        elif isinstance(value, FieldList):
            g.attrs["kind"] = "field_list"
            for f in value:
                g.data[encode_name(f.node_list.name)] = normalize(np.array(f.values))
        elif isinstance(value, np.ndarray):
            g.attrs["kind"] = "array"
            g.data["values"] = normalize(value.copy())
        elif isinstance(value, (bool, int, float, str, np.number, np.bool_)):
            g.attrs["kind"] = "scalar"
            g.attrs["value"] = normalize(value)
        else:
            raise RestartError(
                f"{owner}: restart field {name!r} is a {type(value).__name__}; restart fields "
                "must be Field, FieldList, numpy array or scalar")


def _nested(node, owner, mapping, path="state"):
    if not hasattr(mapping, "items"):
        raise RestartError(f"{owner}: restart state must be a mapping, got "
                           f"{type(mapping).__name__}")
    for key, value in mapping.items():
        if not isinstance(key, str):
            raise RestartError(f"{owner}: restart state key {key!r} at {path!r} is not a string")
        name = encode_name(key)
        if hasattr(value, "items"):
            _nested(node.group(name), owner, value, f"{path}/{key}")
            continue
        if isinstance(value, Field):
            value = np.array(value.values)
        try:
            v = normalize(value)
        except TypeError as exc:
            raise RestartError(f"{owner}: restart state entry {path}/{key}: {exc}") from None
        if isinstance(v, np.ndarray) and v.ndim >= 1:
            node.data[name] = v
        else:
            node.attrs[name] = v


def capture(integrator, metadata=None):
    """The durable state of the running problem as an in-memory tree (no file is written).

    Parameters
    ----------
    integrator : Integrator
        Supplies ``db``, ``packages``, the clock and the hooks (see the module notes).
    metadata : mapping, optional
        JSON-serialisable facts to store with the file (e.g. how to rebuild the problem).

    Returns
    -------
    Node
    """
    db = integrator.db
    packages = _packages(integrator)
    clock = _clock(integrator)
    root = Node()
    rank, size = _rank_size()
    try:
        meta = json.dumps({} if metadata is None else dict(metadata), sort_keys=True)
    except (TypeError, ValueError) as exc:
        raise RestartError(f"restart metadata is not JSON-serialisable: {exc}") from None
    labels = _labels(packages)
    root.attrs.update({
        "format": FORMAT_NAME,
        "format_version": normalize(FORMAT_VERSION),
        "spheral_version": _spheral_version(),
        "dim": normalize(int(db.dim or 0)),
        "node_lists": json.dumps([nl.name for nl in db.node_lists]),
        "packages": json.dumps(labels),
        "rank": normalize(rank),
        "n_ranks": normalize(size),
        "metadata": meta,
    })
    for attr, name in _CLOCK_ATTRS.items():
        root.attrs[name] = normalize(clock[attr])

    nls = root.group("node_lists")
    for nl in db.node_lists:
        g = nls.group(encode_name(nl.name))
        g.attrs["class"] = type(nl).__name__
        g.attrs["dim"] = normalize(int(nl.dim))
        g.attrs["n_internal"] = normalize(int(nl.n_internal))
        for fname, field in nl.fields.items():
            g.data[encode_name(fname)] = normalize(np.array(field.values))

    write_division(root, db)

    pk = root.group("packages")
    for i, (label, p) in enumerate(zip(labels, packages)):
        g = pk.group(encode_name(label))
        g.attrs["class"] = type(p).__name__
        g.attrs["index"] = normalize(i)
        hook = getattr(p, "restart_fields", None)
        entries = hook() if callable(hook) else {}
        _owned_entries(g, f"package {label!r}", entries)

    pol = root.group("policies")
    for key, policy in _policies(integrator, packages):
        g = pol.group(encode_name(key))
        g.attrs["class"] = type(policy).__name__
        _owned_entries(g, f"policy {type(policy).__name__} on {key!r}", policy.restart_fields())

    ig = root.group("integrator")
    ig.attrs["class"] = type(integrator).__name__
    for attr, name in _CLOCK_ATTRS.items():
        ig.attrs[name] = normalize(clock[attr])
    hook = getattr(integrator, "restart_state", None)
    if callable(hook):
        _nested(ig.group("state"), f"integrator {type(integrator).__name__}", hook())

    bg = root.group("boundaries")
    for i, b in enumerate(_boundaries(integrator, packages)):
        g = bg.group(str(i))
        g.attrs["class"] = type(b).__name__
        hook = getattr(b, "restart_state", None)
        if callable(hook):
            _nested(g.group("state"), f"boundary {i} ({type(b).__name__})", hook())
    return root


def _spheral_version():
    from .._version import __version__

    return __version__


# ---------------------------------------------------------------------------------------
# write
# ---------------------------------------------------------------------------------------

def write_restart(path, integrator, metadata=None):
    """Write a restart file for the running problem, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Logical file name; under MPI each rank writes :func:`rank_path` of it.
        Missing parent directories are created.
    integrator : Integrator
    metadata : mapping, optional
        JSON-serialisable facts stored in the ``metadata`` attribute.

    Returns
    -------
    str
        The file written (this rank's).

    Raises
    ------
    RestartError
        A hook returned something that cannot be stored, or the file could not be written.
    """
    _warn_if_inexact(integrator)
    return write_stamped(rank_path(path), capture(integrator, metadata))


def _warn_if_inexact(integrator):
    """Warn when a continuation from now cannot repeat the uninterrupted run bit for bit.

    Between ghost-node updates (every ``update_boundary_frequency`` cycles) an integrator
    reuses ghosts and connectivity built at an earlier cycle; a restored run builds them
    afresh at its first step, from the current positions.
    """
    f = getattr(integrator, "update_boundary_frequency", 1) or 1
    rigorous = bool(getattr(integrator, "rigorous_boundaries", False))
    cycle = int(getattr(integrator, "current_cycle", 0))
    if f > 1 and not rigorous and cycle % f != 0:
        import warnings

        try:
            from ..integrators import SpheralWarning as category
        except ImportError:  # pragma: no cover
            category = UserWarning
        warnings.warn(
            f"restart written at cycle {cycle}, which is not a multiple of "
            f"update_boundary_frequency={f}: the continuation rebuilds ghost nodes and "
            "connectivity at once and will not repeat the uninterrupted run bit for bit; "
            f"write restarts at multiples of {f}", category, stacklevel=3)


# ---------------------------------------------------------------------------------------
# read
# ---------------------------------------------------------------------------------------

class Restart:
    """A restart file read and checked in memory.

    Attributes
    ----------
    path : str
    format_version : int
    spheral_version : str
    time : float
    cycle : int
    last_dt, dt_multiplier : float
    metadata : dict
    node_lists : list of str
        Node-list names in database order.
    packages : list of str
        Package labels in integrator order.
    integrator_class : str
    tree : Node
        Everything stored, decoded names left encoded.
    """

    def __init__(self, path, tree):
        self.path = path
        self.tree = tree
        a = tree.attrs
        self.format_version = int(to_python(a["format_version"]))
        self.spheral_version = a.get("spheral_version", "")
        self.time = float(to_python(a["time"]))
        self.cycle = int(to_python(a["cycle"]))
        self.last_dt = float(to_python(a["last_dt"]))
        self.dt_multiplier = float(to_python(a["dt_multiplier"]))
        self.metadata = json.loads(a.get("metadata") or "{}")
        self.node_lists = json.loads(a["node_lists"])
        self.packages = json.loads(a["packages"])
        self.integrator_class = tree.groups["integrator"].attrs.get("class")

    def field(self, node_list, name):
        """Stored internal values of ``name`` on ``node_list`` (a numpy array)."""
        g = self.tree.groups["node_lists"].groups.get(encode_name(node_list))
        if g is None or encode_name(name) not in g.data:
            raise RestartError(f"restart file {self.path!r} has no field {name!r} on node "
                               f"list {node_list!r}")
        return g.data[encode_name(name)]

    def restore(self, integrator):
        """Check this file against the running problem, then assign every stored value.

        Raises
        ------
        RestartError
            Naming the first difference found (nothing is assigned in that case), or the
            hook that failed while applying (the previous state is then put back).
        """
        match_division(self.tree, integrator.db, self.path)
        plan = _plan(self.tree, integrator, self.path)
        before = _plan(capture(integrator), integrator, "(running state)", rollback=True)
        failed = None
        try:
            for failed, action in plan:
                action()
        except Exception as exc:
            problems = []
            for what, undo in before:
                try:
                    undo()
                except Exception as uexc:  # keep putting back the rest
                    problems.append(f"{what} ({type(uexc).__name__}: {uexc})")
            back = ("the running state was put back as it was" if not problems else
                    "putting the running state back also failed for " + "; ".join(problems))
            raise RestartError(
                f"restoring {self.path!r} failed while applying {failed}: {exc}; {back}") from exc
        return self

    def __repr__(self):
        return (f"Restart({self.path!r}, time={self.time!r}, cycle={self.cycle}, "
                f"node_lists={self.node_lists})")


def read_restart(path):
    """Read and verify a restart file (this rank's file under MPI).

    Parameters
    ----------
    path : str or os.PathLike
        Logical restart file name (see :func:`rank_path`).

    Returns
    -------
    Restart

    Raises
    ------
    RestartError
        The file is missing, not HDF5, truncated, corrupted (checksum or digest mismatch),
        not a spheral restart file, of another format version, or for another rank.
    """
    rank, size = _rank_size()
    logical, path = path, rank_path(path)
    if size == 1 and names_divided_set(logical):
        raise RestartError(
            f"restart file {path!r} does not exist, but {rank_path(logical, 0, 2)!r} does: "
            "the set of a run divided between MPI ranks; restore it on its rank count, or "
            "make one serial file of it with spheral.io.gather_restart")
    tree = read_verified(path)
    a = tree.attrs
    frank, fsize = int(to_python(a.get("rank", 0))), int(to_python(a.get("n_ranks", 1)))
    if (frank, fsize) != (rank, size):
        raise RestartError(
            f"restart file {path!r} was written by rank {frank} of {fsize}; this is rank "
            f"{rank} of {size}" + (
                " (spheral.io.gather_restart makes one serial file of a divided run's files,"
                " spheral.io.scatter_restart divides a serial file between K ranks)"
                if fsize != size else ""))
    return Restart(path, tree)


def read_verified(path):
    """The tree of the restart file ``path`` (this exact file), its format, version, digest
    and required parts checked; no check of the rank."""
    import h5py

    if not os.path.exists(path):
        raise RestartError(f"restart file {path!r} does not exist")

    def damaged(what, exc):
        raise RestartError(
            f"restart file {path!r}: cannot read {what} ({type(exc).__name__}: {exc}); the "
            "file is corrupted or truncated") from exc

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise RestartError(
            f"restart file {path!r} is not a readable HDF5 file; it is truncated, corrupted "
            f"or of another type ({exc})") from exc
    try:
        tree = read_tree(f, damaged)
    finally:
        f.close()
    a = tree.attrs
    if a.get("format") != FORMAT_NAME:
        raise RestartError(f"{path!r} is not a spheral restart file (attribute 'format' is "
                           f"{a.get('format')!r}, expected {FORMAT_NAME!r})")
    version = a.get("format_version")
    if version is None or int(to_python(version)) != FORMAT_VERSION:
        raise RestartError(
            f"restart file {path!r} has format version {to_python(version)!r}; this spheral "
            f"({_spheral_version()}) reads format version {FORMAT_VERSION} only")
    stored = a.get("digest")
    if stored is None:
        raise RestartError(f"restart file {path!r} has no 'digest' attribute; it was not "
                           "completely written")
    actual = digest(tree)
    if stored != actual:
        raise RestartError(f"restart file {path!r} is corrupted: its content digest is "
                           f"{actual[:16]}..., the file records {str(stored)[:16]}...")
    missing = [k for k in ("time", "cycle", "last_dt", "dt_multiplier", "node_lists",
                           "packages") if k not in a]
    missing += [g for g in ("node_lists", "packages", "policies", "integrator", "boundaries")
                if g not in tree.groups]
    if missing:
        raise RestartError(f"restart file {path!r} lacks {missing}")
    return tree


def restore_restart(path, integrator):
    """Read ``path`` and restore it into the running problem (see :meth:`Restart.restore`)."""
    return read_restart(path).restore(integrator)


# ---------------------------------------------------------------------------------------
# plan: check a tree against the running problem, return the assignments to make
# ---------------------------------------------------------------------------------------

def _plan(tree, integrator, path, rollback=False):
    """Check ``tree`` against the running problem; return ``[(what, action), ...]``.

    With ``rollback`` (putting back a captured state after a failed restore) package and
    policy data are assigned in place wherever they can be, not through their possibly
    failing ``restore_restart_fields`` hooks.
    """
    def refuse(msg):
        raise RestartError(f"restart file {path!r} does not match the running problem: {msg}")

    db = integrator.db
    packages = _packages(integrator)
    plan = []
    groups = tree.groups

    # node lists
    names = [nl.name for nl in db.node_lists]
    stored = [decode_name(k) for k in groups["node_lists"].groups]
    order = json.loads(tree.attrs["node_lists"]) if "node_lists" in tree.attrs else stored
    if order != names or sorted(stored) != sorted(names):
        refuse(f"the file has node lists {order}, the running problem {names}")
    for nl in db.node_lists:
        g = groups["node_lists"].groups[encode_name(nl.name)]
        where = f"node list {nl.name!r}"
        cls = g.attrs.get("class")
        if cls != type(nl).__name__:
            refuse(f"{where} is a {cls} in the file, a {type(nl).__name__} in the running problem")
        n = int(to_python(g.attrs.get("n_internal", -1)))
        if n != nl.n_internal:
            refuse(f"{where} has {n} internal nodes in the file, {nl.n_internal} in the running "
                   "problem")
        d = int(to_python(g.attrs.get("dim", -1)))
        if d != nl.dim:
            refuse(f"{where} has dimension {d} in the file, {nl.dim} in the running problem")
        fields = nl.fields
        have = {decode_name(k) for k in g.data}
        missing = sorted(set(fields) - have)
        extra = sorted(have - set(fields))
        if missing:
            refuse(f"{where} lacks field(s) {missing} in the file")
        if extra:
            refuse(f"{where} has field(s) {extra} in the file that the running problem lacks")
        for fname, field in fields.items():
            data = g.data[encode_name(fname)]
            _check_shape(refuse, f"field {fname!r} of {where}", data, field.values)
            plan.append((f"field {fname!r} of {where}", _copier(field, data)))

    # packages
    labels = _labels(packages)
    stored_labels = json.loads(tree.attrs["packages"]) if "packages" in tree.attrs else []
    if stored_labels != labels:
        refuse(f"the file has packages {stored_labels}, the running problem {labels}")
    for label, p in zip(labels, packages):
        g = groups["packages"].groups.get(encode_name(label))
        if g is None:
            refuse(f"package {label!r} has no group in the file")
        if g.attrs.get("class") != type(p).__name__:
            refuse(f"package {label!r} is a {g.attrs.get('class')} in the file, a "
                   f"{type(p).__name__} in the running problem")
        hook = getattr(p, "restart_fields", None)
        plan += _plan_entries(refuse, f"package {label!r}", g, hook() if callable(hook) else {},
                              getattr(p, "restore_restart_fields", None), rollback)

    # policies
    running = {encode_name(k): pol for k, pol in _policies(integrator, packages)}
    stored_pol = groups["policies"].groups
    if set(running) != set(stored_pol):
        refuse(f"policies with restart data differ: the file has "
               f"{sorted(decode_name(k) for k in stored_pol)}, the running problem "
               f"{sorted(decode_name(k) for k in running)}")
    for k, pol in running.items():
        g = stored_pol[k]
        owner = f"policy {type(pol).__name__} on {decode_name(k)!r}"
        if g.attrs.get("class") != type(pol).__name__:
            refuse(f"policy on {decode_name(k)!r} is a {g.attrs.get('class')} in the file, a "
                   f"{type(pol).__name__} in the running problem")
        plan += _plan_entries(refuse, owner, g, pol.restart_fields(),
                              getattr(pol, "restore_restart_fields", None), rollback)

    # boundaries
    bounds = _boundaries(integrator, packages)
    stored_b = groups["boundaries"].groups
    running_cls = [type(b).__name__ for b in bounds]
    stored_cls = [stored_b[str(i)].attrs.get("class") if str(i) in stored_b else None
                  for i in range(len(stored_b))]
    if running_cls != stored_cls:
        refuse(f"boundaries differ: the file has {stored_cls}, the running problem {running_cls}")
    for i, b in enumerate(bounds):
        plan += _plan_hooked(refuse, f"boundary {i} ({type(b).__name__})", stored_b[str(i)], b)

    # integrator: the clock, then its own state
    ig = groups["integrator"]
    if ig.attrs.get("class") != type(integrator).__name__:
        refuse(f"the file was written by integrator {ig.attrs.get('class')}, the running "
               f"integrator is {type(integrator).__name__}")
    clock = {}
    for attr, name in _CLOCK_ATTRS.items():
        if name not in ig.attrs:
            refuse(f"the integrator group lacks {name!r}")
        clock[attr] = to_python(ig.attrs[name])

    def set_clock():
        for attr, value in clock.items():
            setattr(integrator, attr, value)

    plan.append(("the integrator clock", set_clock))
    plan += _plan_hooked(refuse, f"integrator {type(integrator).__name__}", ig, integrator)
    return plan


def _check_shape(refuse, what, data, target):
    shape = np.shape(target)
    if data.shape != shape:
        refuse(f"{what} has shape {data.shape} in the file, {shape} in the running problem")
    kind = np.asarray(target).dtype.kind
    if data.dtype.kind != kind and not (kind == "f" and data.dtype.kind in "iu"):
        refuse(f"{what} has dtype {data.dtype} in the file, {np.asarray(target).dtype} in the "
               "running problem")


def _copier(field, data):
    def assign():
        field.values[...] = data
    return assign


def _array_copier(target, data):
    def assign():
        np.copyto(target, data, casting="unsafe")
    return assign


def _stored_value(e):
    """A stored restart entry in the form ``restore_restart_fields`` receives."""
    kind = e.attrs.get("kind")
    if kind == "field_list":
        return {decode_name(k): v for k, v in e.data.items()}
    if kind == "scalar":
        return to_python(e.attrs.get("value"))
    return e.data.get("values")


def _plan_entries(refuse, owner, g, entries, restore_hook, rollback=False):
    """Plan the restore of one ``restart_fields()`` mapping.

    Without a ``restore_restart_fields`` hook the stored entries must be exactly the running
    ones, and each is assigned in place. With the hook, entries present in both are checked
    (kind, node list, shape) and the hook receives every stored entry: a package whose
    durable data varies (present only after a first step, say) decides what to do with
    entries it does not list at the moment.
    """
    if not hasattr(entries, "items"):
        refuse(f"{owner}: restart_fields() returned a {type(entries).__name__}, not a mapping")
    entries = dict(entries)
    stored = {decode_name(k): v for k, v in g.groups.items()}
    hooked = callable(restore_hook)
    if not hooked and set(stored) != set(entries):
        missing = sorted(set(entries) - set(stored))
        extra = sorted(set(stored) - set(entries))
        parts = []
        if missing:
            parts.append(f"the file lacks restart field(s) {missing}")
        if extra:
            parts.append(f"the file has restart field(s) {extra} the running one does not own")
        refuse(f"{owner}: " + "; ".join(parts))
    plan = []
    for name, target in entries.items():
        if name not in stored:
            continue  # only possible with a hook, which decides
        e = stored[name]
        kind = e.attrs.get("kind")
        what = f"restart field {name!r} of {owner}"
        if isinstance(target, Field):
            if kind != "field" or "values" not in e.data:
                refuse(f"{what} is stored as {kind!r}, the running one is a Field")
            if e.attrs.get("node_list") != target.node_list.name:
                refuse(f"{what} lives on node list {e.attrs.get('node_list')!r} in the file, "
                       f"{target.node_list.name!r} in the running problem")
            _check_shape(refuse, what, e.data["values"], target.values)
            plan.append((what, _copier(target, e.data["values"])))
        elif isinstance(target, FieldList):
            if kind != "field_list":
                refuse(f"{what} is stored as {kind!r}, the running one is a FieldList")
            nls = [f.node_list.name for f in target]
            have = sorted(decode_name(k) for k in e.data)
            if sorted(nls) != have:
                refuse(f"{what} covers node lists {have} in the file, {sorted(nls)} in the "
                       "running problem")
            for f in target:
                data = e.data[encode_name(f.node_list.name)]
                _check_shape(refuse, f"{what} on {f.node_list.name!r}", data, f.values)
                plan.append((f"{what} on {f.node_list.name!r}", _copier(f, data)))
        elif isinstance(target, np.ndarray):
            if kind != "array" or "values" not in e.data:
                refuse(f"{what} is stored as {kind!r}, the running one is an array")
            _check_shape(refuse, what, e.data["values"], target)
            plan.append((what, _array_copier(target, e.data["values"])))
        else:
            if kind != "scalar":
                refuse(f"{what} is stored as {kind!r}, the running one is a scalar")
            if not hooked:
                refuse(f"{what} is a scalar, which cannot be restored in place; {owner} must "
                       "define restore_restart_fields(values)")
    if not hooked:
        return plan
    values = {name: _stored_value(e) for name, e in stored.items()}
    hook = [(f"{owner}.restore_restart_fields", lambda: restore_hook(values))]
    if rollback:
        return hook + plan  # in-place values win over a hook that fails half-way
    return hook


def _untree(node):
    out = {decode_name(k): to_python(v) for k, v in node.attrs.items()}
    out.update({decode_name(k): v.copy() for k, v in node.data.items()})
    out.update({decode_name(k): _untree(g) for k, g in node.groups.items()})
    return out


def _plan_hooked(refuse, owner, g, obj):
    has_state = "state" in g.groups
    hook = getattr(obj, "restore_restart_state", None)
    if callable(getattr(obj, "restart_state", None)) and not has_state:
        refuse(f"{owner}: the file has no restart state for it")
    if not has_state:
        return []
    if not callable(hook):
        refuse(f"{owner}: the file holds restart state, but the running {type(obj).__name__} "
               "has no restore_restart_state method")
    state = _untree(g.groups["state"])
    return [(f"{owner}.restore_restart_state", lambda: hook(state))]
