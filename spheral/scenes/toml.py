"""TOML scene files: a problem setup written as data.

Two forms. A file with a ``scene`` key starts from a built-in or plugin scene and sets its
options::

    scene = "sod"                 # any name from `spheral scenes`
    goal_time = 0.15              # optional: overrides the scene's goal time
    [options]                     # the scene's declared options
    n = 400
    integrator = "SynchronousRK2"
    [output]
    plot = true
    restart_every = 100

Without ``scene`` the file describes the whole problem; the analytic solution is then not
known. Packages are found by entry-point name in ``spheral.physics`` (so plugin physics
needs no code), integrators in ``spheral.integrators``; kernels (``spheral.kernels``),
equations of state (``spheral.eos``) and boundaries (``spheral.boundaries``) by class
name::

    name = "blast"
    dimension = 1
    goal_time = 0.1

    [integrator]                  # keyword arguments of the integrator class
    type = "CheapSynchronousRK2"
    dt_max = 0.01

    [[node_lists]]
    name = "gas"
    type = "FluidNodeList"        # or "NodeList"
    n_per_h = 1.35                # further NodeList keyword arguments
    eos = { type = "GammaLawGas", gamma = 1.4 }
    lattice = { n = [200], xmin = [0.0], xmax = [1.0] }   # cell-centred nodes
    [node_lists.initial]          # values everywhere ...
    "mass density" = 1.0
    "specific thermal energy" = 2.5
    velocity = [0.0]
    [[node_lists.regions]]        # ... then inside boxes (xmin/xmax) or balls (center/radius)
    xmin = [0.5]
    xmax = [1.0]
    "mass density" = 0.125
    pressure = 0.1                # fluids: sets the specific thermal energy through the EOS

    [[packages]]
    type = "SPH"                  # entry point in spheral.physics
    kernel = { type = "WendlandC4" }   # tables with a type are built (dim filled in)
    cfl = 0.25

    [[boundaries]]
    type = "ReflectingBoundary"
    point = [0.0]
    normal = [1.0]
    packages = ["SPH"]            # optional: default every package

Unless ``mass`` is given, a node's mass is its density times its lattice cell volume; H is
isotropic with :math:`h = n_{per\\,h}\\,\\Delta x`. Every error names the file, the key
(and its line where it can be found) and the allowed values.
"""

import dataclasses
import inspect
import os
import re
import sys

import numpy as np

from ..errors import PluginError, SceneError, SpheralError
from .base import Option, Problem, Scene

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = ["TomlScene", "load_file", "load_text"]

_FORM_A_KEYS = ("scene", "description", "goal_time", "options", "output")
_FORM_B_KEYS = ("name", "description", "dimension", "goal_time", "integrator", "node_lists",
                "packages", "boundaries", "output")
_OUTPUT_KEYS = ("plot", "restart_every", "snapshot_every")
_NODE_LIST_KEYS = ("name", "type", "eos", "lattice", "initial", "regions", "n_per_h",
                   "kernel_extent", "h_min", "h_max", "h_ratio_min", "rho_min", "rho_max")
_NODE_LIST_TYPES = ("FluidNodeList", "NodeList")
_LATTICE_KEYS = ("n", "xmin", "xmax")
_FLUID_VALUES = ("mass", "mass density", "specific thermal energy", "pressure", "velocity")
_SOLID_VALUES = ("mass", "velocity")
_GEOMETRY_KEYS = ("xmin", "xmax", "center", "radius")
_DEFAULT_INTEGRATOR = "CheapSynchronousRK2"


class _Source:
    """The text of a scene file, for messages that name the file and a line."""

    def __init__(self, path, text):
        self.path = path
        self.text = text
        self.lines = text.splitlines()

    def line_of(self, key, section=None):
        """First line (1-based) assigning ``key``, searched from the header of ``section``.

        ``section`` is a table name (``"options"``) or the ``i``-th entry of an array of
        tables (``"node_lists[1]"``); without it the whole file is searched.
        """
        quoted = re.escape(key)
        pat = re.compile(rf'^\s*(?:"{quoted}"|\'{quoted}\'|{quoted})\s*=|'
                         rf'^\s*\[+\s*(?:[\w.\-"\' ]*\.)?(?:"{quoted}"|{quoted})\s*\]+')
        start = 0
        if section:
            m = re.fullmatch(r"(\w+)\[(\d+)\]", section)
            name, index = (m.group(1), int(m.group(2))) if m else (section, 0)
            header = re.compile(rf"^\s*\[+\s*{re.escape(name)}\s*\]+")
            seen = -1
            for i, line in enumerate(self.lines):
                if header.match(line):
                    seen += 1
                    if seen == index:
                        start = i
                        break
        for i in range(start, len(self.lines)):
            if pat.search(self.lines[i]):
                return i + 1
        return None

    def error(self, where, message, key=None, section=None):
        if section is None:
            m = re.match(r"(\w+\[\d+\])|(options|output|integrator)\b", where)
            section = (m.group(1) or m.group(2)) if m else None
        line = self.line_of(key, section) if key else None
        at = f", line {line}" if line else ""
        return SceneError(f"{self.path}{at}: {where}: {message}")


def _allowed(src, where, table, allowed, section=None):
    if not isinstance(table, dict):
        raise src.error(where, f"expected a table, got {type(table).__name__} {table!r}")
    unknown = [k for k in table if k not in allowed]
    if unknown:
        raise src.error(where, f"unknown key {unknown[0]!r}; allowed keys: {list(allowed)}",
                        key=unknown[0], section=section)


def _vector(src, where, key, value, dim):
    if isinstance(value, (int, float)) and not isinstance(value, bool) and dim == 1:
        value = [value]
    if (not isinstance(value, list) or len(value) != dim
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise src.error(where, f"{key!r} must be a list of {dim} number(s) (the dimension), "
                        f"got {value!r}", key=key)
    return np.asarray(value, dtype=float)


def _number(src, where, key, value, positive=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise src.error(where, f"{key!r} must be a number, got {value!r}", key=key)
    if positive and not value > 0:
        raise src.error(where, f"{key!r} must be positive, got {value!r}", key=key)
    return float(value)


def _construct(src, where, cls, kwargs, dim=None, db=None, key=None):
    """``cls(**kwargs)`` with ``dim``/``db`` filled in where the signature asks for them."""
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):
        sig = None
    kwargs = dict(kwargs)
    args = []
    if sig is not None:
        params = list(sig.parameters.values())
        names = [p.name for p in params]
        var_kw = any(p.kind is p.VAR_KEYWORD for p in params)
        if params and params[0].name in ("db", "database", "data_base") and db is not None:
            args.append(db)
            names = names[1:]
        if "dim" in names and "dim" not in kwargs and dim is not None:
            kwargs["dim"] = dim
        unknown = [k for k in kwargs if k not in names]
        if unknown and not var_kw:
            allowed = [n for n in names if sig.parameters[n].kind not in
                       (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)]
            raise src.error(where, f"unknown key {unknown[0]!r} for {cls.__name__}; allowed "
                            f"keys: {allowed}", key=unknown[0])
    try:
        return cls(*args, **kwargs)
    except SpheralError as exc:
        raise src.error(where, f"{cls.__name__}: {exc}", key=key) from exc
    except (TypeError, ValueError) as exc:
        raise src.error(where, f"cannot build {cls.__name__}({kwargs}): {exc}", key=key) from exc
    except Exception as exc:
        from .. import plugins

        raise src.error(where, plugins.creation_failure(cls.__name__, cls, exc), key=key) from exc


def _module_class(src, where, module_name, type_name, key="type"):
    import importlib

    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise src.error(where, f"{module_name} is not available ({exc})", key=key) from exc
    public = [n for n in getattr(module, "__all__", dir(module))
              if isinstance(getattr(module, n, None), type) and not n.startswith("_")]
    if type_name not in public:
        raise src.error(where, f"unknown {key} {type_name!r}; allowed: {public}", key=key)
    return getattr(module, type_name)


def _plugin_class(src, where, group, type_name, key="type"):
    from .. import plugins

    available = list(plugins.names(group))
    if type_name not in available:
        raise src.error(where, f"unknown {key} {type_name!r} (entry points in {group!r}); "
                        f"allowed: {available}", key=key)
    try:
        return plugins.load(group, type_name)
    except PluginError as exc:
        raise src.error(where, str(exc), key=key) from exc


def _typed(src, where, table, key="type"):
    if not isinstance(table, dict):
        raise src.error(where, f"expected a table with a 'type' key, got {table!r}")
    if "type" not in table or not isinstance(table["type"], str):
        raise src.error(where, "missing the string key 'type'", key=where.split(".")[-1])
    rest = {k: v for k, v in table.items() if k != "type"}
    return table["type"], rest


_OBJECT_MODULES = {"kernel": "spheral.kernels", "eos": "spheral.eos"}


def _resolve_value(src, where, key, value, dim):
    """Tables with a ``type`` inside package arguments become objects (kernels, EOS, ...)."""
    if isinstance(value, dict) and "type" in value:
        type_name, rest = _typed(src, f"{where}.{key}", value)
        module = _OBJECT_MODULES.get(key)
        if module is None:
            for candidate in ("spheral.kernels", "spheral.eos", "spheral.boundaries"):
                try:
                    cls = _module_class(src, f"{where}.{key}", candidate, type_name)
                    break
                except SceneError:
                    continue
            else:
                raise src.error(f"{where}.{key}", f"no kernel, equation of state or boundary "
                                f"class is called {type_name!r}", key=key)
        else:
            cls = _module_class(src, f"{where}.{key}", module, type_name)
        rest = {k: _resolve_value(src, f"{where}.{key}", k, v, dim) for k, v in rest.items()}
        return _construct(src, f"{where}.{key}", cls, rest, dim=dim, key=key)
    return value


class TomlScene(Scene):
    """A scene read from a TOML file (see the module documentation for the format).

    Parameters
    ----------
    source : _Source
        File name and text.
    doc : dict
        The parsed file.
    **options
        Option values: for a file with ``scene = NAME`` those of that scene; otherwise
        ``integrator`` (the integrator's entry-point name).
    """

    def __init__(self, source, doc, **options):
        self._source = source
        self._doc = doc
        self._overrides = dict(options)
        self.description = doc.get("description", "")
        if "scene" in doc:
            from . import get, instantiate

            base_name = doc["scene"]
            if not isinstance(base_name, str):
                raise source.error("scene", f"must be a scene name, got {base_name!r}",
                                   key="scene")
            try:
                base = get(base_name)
            except SceneError as exc:
                raise source.error("scene", str(exc), key="scene") from exc
            from_file = doc.get("options", {})
            _allowed(source, "options", from_file,
                     [o.name for o in getattr(base, "options", ())], section="options")
            merged = {**from_file, **options}
            try:
                self._base = instantiate(base, base_name, merged)
            except SceneError as exc:
                bad = next((k for k in merged if k in str(exc)), None)
                raise source.error("options", str(exc), key=bad, section="options") from exc
            self.name = base_name
            self.options = tuple(
                dataclasses.replace(o, default=self._base.params.get(o.name, o.default))
                for o in getattr(self._base, "options", ()))
            self.description = self.description or self._base.description
            self.params = dict(self._base.params)
        else:
            self._base = None
            self.name = doc.get("name") or os.path.splitext(os.path.basename(source.path))[0]
            integ = doc.get("integrator", {})
            default = integ.get("type", _DEFAULT_INTEGRATOR) if isinstance(integ, dict) else None
            self.options = (Option("integrator", default, str,
                                   "integrator entry-point name (spheral.integrators)"),)
            super().__init__(**options)

    def spec(self):
        return {"kind": "toml", "path": self._source.path, "text": self._source.text,
                "options": {k: (v if isinstance(v, (str, int, float, bool)) else str(v))
                            for k, v in self._overrides.items()}}

    # -- build -------------------------------------------------------------------------
    def _outputs(self):
        out = self._doc.get("output", {})
        _allowed(self._source, "output", out, _OUTPUT_KEYS, section="output")
        for k in ("restart_every", "snapshot_every"):
            if k in out and (isinstance(out[k], bool) or not isinstance(out[k], int)
                             or out[k] < 0):
                raise self._source.error("output", f"{k!r} must be an integer >= 0, got "
                                         f"{out[k]!r}", key=k, section="output")
        if "plot" in out and not isinstance(out["plot"], bool):
            raise self._source.error("output", f"'plot' must be true or false, got "
                                     f"{out['plot']!r}", key="plot", section="output")
        return dict(out)

    def build(self):
        src, doc = self._source, self._doc
        outputs = self._outputs()
        if self._base is not None:
            problem = self._base.build()
            if "goal_time" in doc:
                problem.goal_time = _number(src, "goal_time", "goal_time", doc["goal_time"],
                                            positive=True)
            problem.outputs = {**problem.outputs, **outputs}
            problem.info = {**problem.info, "scene_file": src.path}
            return problem
        return self._build_declared(outputs)

    def _build_declared(self, outputs):
        from ..database import DataBase

        src, doc = self._source, self._doc
        dim = doc.get("dimension")
        if dim not in (1, 2, 3):
            raise src.error("dimension", f"must be 1, 2 or 3, got {dim!r}", key="dimension")
        if "goal_time" not in doc:
            raise src.error("goal_time", "missing (the time to advance to)")
        goal = _number(src, "goal_time", "goal_time", doc["goal_time"], positive=True)
        lists = doc.get("node_lists")
        if not isinstance(lists, list) or not lists:
            raise src.error("node_lists", "at least one [[node_lists]] table is needed",
                            key="node_lists")
        node_lists = [self._node_list(i, t, dim) for i, t in enumerate(lists)]
        try:
            db = DataBase(node_lists)
        except SpheralError as exc:
            raise src.error("node_lists", str(exc)) from exc

        packages, labels = [], []
        tables = doc.get("packages", [])
        if not isinstance(tables, list) or not tables:
            raise src.error("packages", "at least one [[packages]] table is needed",
                            key="packages")
        for i, t in enumerate(tables):
            where = f"packages[{i}]"
            type_name, rest = _typed(src, where, t)
            cls = _plugin_class(src, where, "spheral.physics", type_name)
            rest = {k: _resolve_value(src, where, k, v, dim) for k, v in rest.items()}
            packages.append(_construct(src, where, cls, rest, dim=dim, db=db))
            labels.append(type_name)

        for i, t in enumerate(doc.get("boundaries", [])):
            where = f"boundaries[{i}]"
            type_name, rest = _typed(src, where, t)
            targets = rest.pop("packages", None)
            cls = _module_class(src, where, "spheral.boundaries", type_name)
            if "node_list" in rest:
                nl_name = rest["node_list"]
                matches = [nl for nl in node_lists if nl.name == nl_name]
                if not matches:
                    raise src.error(where, f"node_list {nl_name!r} is not one of "
                                    f"{[nl.name for nl in node_lists]}", key="node_list")
                rest["node_list"] = matches[0]
                if isinstance(rest.get("nodes"), dict):
                    rest["nodes"] = self._select(f"{where}.nodes", rest["nodes"], matches[0])
            bc = _construct(src, where, cls, rest, dim=dim)
            if targets is None:
                chosen = packages
            else:
                if not isinstance(targets, list) or not all(t in labels for t in targets):
                    raise src.error(where, f"'packages' must list package types of this file, "
                                    f"allowed: {labels}, got {targets!r}", key="packages")
                chosen = [p for p, lab in zip(packages, labels) if lab in targets]
            for p in chosen:
                p.append_boundary(bc)

        integ_table = doc.get("integrator", {})
        if not isinstance(integ_table, dict):
            raise src.error("integrator", f"expected a table, got {integ_table!r}",
                            key="integrator")
        integ_table = {k: v for k, v in integ_table.items() if k != "type"}
        name = self.params["integrator"]
        cls = _plugin_class(src, "integrator", "spheral.integrators", name)
        integ = _construct(src, "integrator", cls, {"packages": packages, **integ_table}, db=db)
        info = {"dimension": dim, "n": int(db.n_internal), "scene_file": src.path,
                "xlabel": "x" if dim == 1 else "r"}
        return Problem(db=db, integrator=integ, goal_time=goal, info=info, outputs=outputs,
                       profiles=_declared_profiles)

    def _select(self, where, geometry, nl):
        mask = self._region_mask(where, geometry, np.asarray(nl.position.values), nl.dim)
        return np.flatnonzero(mask)

    def _region_mask(self, where, region, x, dim):
        src = self._source
        if "xmin" in region or "xmax" in region:
            lo = _vector(src, where, "xmin", region.get("xmin", [-np.inf] * dim), dim)
            hi = _vector(src, where, "xmax", region.get("xmax", [np.inf] * dim), dim)
            return np.all((x >= lo) & (x <= hi), axis=1)
        if "center" in region or "radius" in region:
            c = _vector(src, where, "center", region.get("center", [0.0] * dim), dim)
            r = _number(src, where, "radius", region.get("radius"), positive=True)
            return np.einsum("ij,ij->i", x - c, x - c) <= r * r
        raise src.error(where, f"a region needs xmin/xmax (a box) or center/radius (a ball); "
                        f"allowed keys: {list(_GEOMETRY_KEYS)}")

    def _node_list(self, i, t, dim):
        from ..nodes import FluidNodeList, NodeList

        src = self._source
        where = f"node_lists[{i}]"
        _allowed(src, where, t, _NODE_LIST_KEYS)
        name = t.get("name")
        if not isinstance(name, str) or not name:
            raise src.error(where, "needs a string 'name'")
        kind = t.get("type", "FluidNodeList")
        if kind not in _NODE_LIST_TYPES:
            raise src.error(where, f"unknown type {kind!r}; allowed: {list(_NODE_LIST_TYPES)}",
                            key="type")
        fluid = kind == "FluidNodeList"
        lattice = t.get("lattice")
        if lattice is None:
            raise src.error(where, "needs a 'lattice' table {n, xmin, xmax}")
        _allowed(src, f"{where}.lattice", lattice, _LATTICE_KEYS)
        n = lattice.get("n")
        if isinstance(n, int) and not isinstance(n, bool):
            n = [n] * dim
        if (not isinstance(n, list) or len(n) != dim
                or not all(isinstance(k, int) and not isinstance(k, bool) and k > 0 for k in n)):
            raise src.error(f"{where}.lattice", f"'n' must be a positive integer or a list of "
                            f"{dim}, got {n!r}", key="n")
        lo = _vector(src, f"{where}.lattice", "xmin", lattice.get("xmin"), dim)
        hi = _vector(src, f"{where}.lattice", "xmax", lattice.get("xmax"), dim)
        if np.any(hi <= lo):
            raise src.error(f"{where}.lattice", f"xmax {hi.tolist()} must exceed xmin "
                            f"{lo.tolist()}", key="xmax")
        dx = (hi - lo) / np.asarray(n)
        axes = [lo[k] + (np.arange(n[k]) + 0.5) * dx[k] for k in range(dim)]
        x = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)

        kwargs = {k: t[k] for k in ("n_per_h", "kernel_extent", "h_min", "h_max", "h_ratio_min")
                  if k in t}
        if fluid:
            kwargs.update({k: t[k] for k in ("rho_min", "rho_max") if k in t})
            eos = None
            if "eos" in t:
                type_name, rest = _typed(src, f"{where}.eos", t["eos"])
                cls = _module_class(src, f"{where}.eos", "spheral.eos", type_name)
                eos = _construct(src, f"{where}.eos", cls, rest, key="eos")
            kwargs["eos"] = eos
        elif any(k in t for k in ("eos", "rho_min", "rho_max")):
            raise src.error(where, "eos, rho_min and rho_max apply to FluidNodeList only")
        cls = FluidNodeList if fluid else NodeList
        try:
            nl = cls(name, n=len(x), dim=dim, **kwargs)
        except SpheralError as exc:
            raise src.error(where, str(exc)) from exc

        allowed = _FLUID_VALUES if fluid else _SOLID_VALUES
        values = {"velocity": np.zeros((len(x), dim))}
        if fluid:
            values["mass density"] = np.ones(len(x))
            values["specific thermal energy"] = np.zeros(len(x))
        initial = t.get("initial", {})
        _allowed(src, f"{where}.initial", initial, allowed)
        regions = t.get("regions", [])
        if not isinstance(regions, list):
            raise src.error(f"{where}.regions", "must be an array of tables [[...regions]]")
        pressure = np.full(len(x), np.nan)
        mass = np.full(len(x), np.nan)
        sets = [(np.ones(len(x), bool), initial, f"{where}.initial")]
        for j, r in enumerate(regions):
            rw = f"{where}.regions[{j}]"
            _allowed(src, rw, r, allowed + _GEOMETRY_KEYS)
            sets.append((self._region_mask(rw, r, x, dim), r, rw))
        for mask, table, w in sets:
            for key, v in table.items():
                if key in _GEOMETRY_KEYS:
                    continue
                if key == "velocity":
                    values["velocity"][mask] = _vector(src, w, key, v, dim)
                elif key == "pressure":
                    pressure[mask] = _number(src, w, key, v)
                elif key == "mass":
                    mass[mask] = _number(src, w, key, v, positive=True)
                else:
                    values[key][mask] = _number(src, w, key, v)
                    if key == "specific thermal energy":
                        pressure[mask] = np.nan  # the later setting wins
        if fluid and np.any(np.isfinite(pressure)):
            if nl.eos is None:
                raise src.error(where, "'pressure' needs an 'eos' to give the specific thermal "
                                "energy", key="pressure")
            sel = np.isfinite(pressure)
            values["specific thermal energy"][sel] = nl.eos.specific_thermal_energy(
                values["mass density"][sel], pressure[sel])
        cell = float(np.prod(dx))
        rho = values.get("mass density", np.ones(len(x)))
        mass = np.where(np.isfinite(mass), mass, rho * cell)
        nl.position.values[...] = x
        nl.velocity.values[...] = values["velocity"]
        nl.mass.values[...] = mass
        if fluid:
            nl.mass_density.values[...] = rho
            nl.specific_thermal_energy.values[...] = values["specific thermal energy"]
        h = nl.n_per_h * dx
        nl.H.values[...] = np.diag(1.0 / h)
        return nl


def _declared_profiles(db, t):
    """Profiles of a declared problem (no analytic solution): values against x (1D) or r."""
    fluids = db.fluid_node_lists
    lists = fluids or db.node_lists
    pos = np.concatenate([nl.position.values for nl in lists])
    vel = np.concatenate([nl.velocity.values for nl in lists])
    one_d = db.dim == 1
    out = {"x": pos[:, 0] if one_d else np.linalg.norm(pos, axis=1)}
    if fluids:
        out["mass density"] = (np.concatenate([nl.mass_density.values for nl in fluids]), None)
        out["specific thermal energy"] = (
            np.concatenate([nl.specific_thermal_energy.values for nl in fluids]), None)
    out["velocity" if one_d else "speed"] = (vel[:, 0] if one_d else np.linalg.norm(vel, axis=1),
                                             None)
    return out


def load_text(text, path="<string>", **options):
    """A :class:`TomlScene` from TOML text (``path`` names it in messages).

    Raises
    ------
    SceneError
        Bad TOML (with line and column), unknown keys (with the allowed ones), bad values.
    """
    src = _Source(os.fspath(path), text)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{src.path}: invalid TOML: {exc}") from None
    allowed = _FORM_A_KEYS if "scene" in doc else _FORM_B_KEYS
    unknown = [k for k in doc if k not in allowed]
    if unknown:
        form = ("a file with 'scene = NAME'" if "scene" in doc
                else "a file without 'scene' (a full problem description)")
        raise src.error("top level", f"unknown key {unknown[0]!r} for {form}; allowed keys: "
                        f"{list(allowed)}", key=unknown[0])
    return TomlScene(src, doc, **options)


def load_file(path, **options):
    """A :class:`TomlScene` from a file; see :func:`load_text`.

    Raises
    ------
    SceneError
        The file cannot be read, or :func:`load_text` refuses it.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except OSError as exc:
        raise SceneError(f"cannot read scene file {path!r}: {exc}") from exc
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: scene files must be UTF-8 ({exc})") from None
    return load_text(text, path, **options)
