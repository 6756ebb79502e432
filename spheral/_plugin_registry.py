"""Entry-point discovery, lazy loading and runtime registration behind :mod:`spheral.plugins`.

Data layout
-----------
Discovery reads ``importlib.metadata`` once per group and keeps one ``_Candidate`` per
(distribution, entry point): name, value, distribution name and version, and the
``EntryPoint`` itself. Reading metadata never imports the code an entry point names, so
listing is safe even when a plugin is broken. Importing happens in :meth:`PluginRegistry.load`
for one candidate at a time; the loaded and checked object is cached under
``(group, name, distribution, value)``. A failed load is not cached, so fixing the
environment and calling :meth:`PluginRegistry.refresh` is enough to retry.

Runtime registrations (``register``) live in their own table and shadow entry points of
the same name; they survive :meth:`PluginRegistry.refresh`.

Visibility is decided per call, from the environment: with
``SPHERAL_DISABLE_PLUGIN_AUTOLOAD`` set to a non-empty value other than ``"0"``, only
entry points of the ``spheral`` distribution itself (the built-ins) and runtime
registrations are visible, as pytest does with ``PYTEST_DISABLE_PLUGIN_AUTOLOAD``.
"""

import importlib
import importlib.metadata
import os
import re
import threading
from typing import NamedTuple

from .errors import PluginError

__all__ = ["PluginRegistry", "PluginInfo", "GROUPS", "AUTOLOAD_ENV", "CORE_DISTRIBUTION"]

GROUPS = ("spheral.physics", "spheral.policies", "spheral.integrators", "spheral.scenes")
AUTOLOAD_ENV = "SPHERAL_DISABLE_PLUGIN_AUTOLOAD"
CORE_DISTRIBUTION = "pyspheral"
RUNTIME_DISTRIBUTION = "(runtime)"

_UNSET = object()


def canonical_distribution_name(name):
    """PEP 503 normalisation: ``Spheral_Gravity`` and ``spheral-gravity`` are one name."""
    return re.sub(r"[-_.]+", "-", name).lower()


_PROVIDES = {}   # canonical distribution name -> it provides the spheral package


def provides_spheral(dist):
    """True if the installed distribution ``dist`` (an ``importlib.metadata.Distribution``)
    provides the top-level ``spheral`` package: the host, whatever its name on the index.

    Read from its own metadata (``top_level.txt``, else its file list) and kept per
    distribution name; a distribution without either is the host only under the name
    ``pyspheral`` (:data:`CORE_DISTRIBUTION`). Plugin distributions ship their own
    packages, so this tells the host's entry points from theirs without assuming the
    host's distribution name.
    """
    name = canonical_distribution_name(dist.metadata.get("Name") or "")
    known = _PROVIDES.get(name)
    if known is None:
        top = dist.read_text("top_level.txt")
        if top is not None:
            known = "spheral" in top.split()
        else:
            files = dist.files
            known = (any(str(f).startswith("spheral/") for f in files) if files
                     else name == CORE_DISTRIBUTION)
        _PROVIDES[name] = known
    return known


def autoload_enabled():
    """True unless ``SPHERAL_DISABLE_PLUGIN_AUTOLOAD`` is set to a value other than ``"0"``."""
    value = os.environ.get(AUTOLOAD_ENV, "")
    return value.strip() in ("", "0")


class PluginInfo(NamedTuple):
    """One row of :func:`spheral.plugins.describe`.

    ``distribution`` is ``"(runtime)"`` and ``version`` is ``""`` for objects added with
    :func:`spheral.plugins.register`; ``value`` is then the object's qualified name.
    """

    group: str
    name: str
    distribution: str
    version: str
    value: str


class _Candidate(NamedTuple):
    group: str
    name: str
    value: str
    distribution: str
    version: str
    entry_point: object

    @property
    def builtin(self):
        dist = getattr(self.entry_point, "dist", None)
        if dist is None:
            return canonical_distribution_name(self.distribution) == CORE_DISTRIBUTION
        return provides_spheral(dist)

    def describe(self):
        version = f" {self.version}" if self.version else ""
        return (f"entry point {self.name!r} = {self.value!r} in group {self.group!r} "
                f"(distribution {self.distribution!r}{version})")


def _entry_point_error(cand, what):
    """PluginError about one entry point, carrying group, name, value and distribution."""
    err = PluginError(f"{cand.describe()} {what}")
    err.group, err.name, err.value, err.distribution = (
        cand.group, cand.name, cand.value, cand.distribution)
    return err


def _qualified_name(obj):
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None) or type(obj).__qualname__
    return f"{module}:{qualname}" if module else qualname


def _kind(obj):
    if isinstance(obj, type):
        return f"class {_qualified_name(obj)}"
    if callable(obj):
        return f"callable {_qualified_name(obj)}"
    return f"{type(obj).__name__} instance {obj!r:.80}"


# ---------------------------------------------------------------------------------------
# Group validators: obj -> None when it fits the group, else a sentence saying what it is
# and what was expected. Base classes are imported only when a validator runs, so the
# registry works before (and independently of) the modules that define them.
# ---------------------------------------------------------------------------------------

def _subclass_validator(module, attr, public_name):
    def validate(obj):
        base = getattr(importlib.import_module(module), attr)
        if isinstance(obj, type) and issubclass(obj, base):
            return None
        return f"it is {_kind(obj)}, expected a subclass of {public_name}"
    validate.__doc__ = f"Accept subclasses of {public_name}."
    return validate


def _validate_scene(obj):
    """Accept a Scene subclass, a Scene instance, or a callable that builds a scene.

    Until :mod:`spheral.scenes` defines ``Scene``, any class or callable is accepted.
    """
    try:
        scene_base = importlib.import_module("spheral.scenes").Scene
    except (ModuleNotFoundError, AttributeError):
        scene_base = None
    if scene_base is None:
        if callable(obj):
            return None
        return f"it is {_kind(obj)}, expected a scene class or a callable that builds a scene"
    if isinstance(obj, type):
        if issubclass(obj, scene_base):
            return None
        return f"it is {_kind(obj)}, expected a subclass of spheral.scenes.Scene"
    if isinstance(obj, scene_base) or callable(obj):
        return None
    return (f"it is {_kind(obj)}, expected a spheral.scenes.Scene subclass or instance, "
            f"or a callable that builds one")


def default_validators():
    """The per-group checks applied to every loaded or registered object."""
    return {
        "spheral.physics": _subclass_validator("spheral.physics", "Physics", "spheral.Physics"),
        "spheral.policies": _subclass_validator("spheral.state", "UpdatePolicyBase",
                                                "spheral.UpdatePolicyBase"),
        "spheral.integrators": _subclass_validator("spheral.integrators", "Integrator",
                                                   "spheral.Integrator"),
        "spheral.scenes": _validate_scene,
    }


class PluginRegistry:
    """Entry points of the ``spheral.*`` groups plus objects registered at run time.

    Parameters
    ----------
    validators : mapping group -> callable, optional
        ``validator(obj)`` returns ``None`` when ``obj`` fits the group and otherwise a
        sentence saying what it is and what was expected. The keys are the known groups.
        Defaults to :func:`default_validators`.
    entry_points : callable, optional
        ``entry_points(group) -> iterable of importlib.metadata.EntryPoint``; defaults to
        ``importlib.metadata.entry_points(group=group)``. Tests pass fakes here.
    """

    def __init__(self, validators=None, entry_points=None):
        self.validators = dict(default_validators() if validators is None else validators)
        self._entry_points = entry_points or (
            lambda group: importlib.metadata.entry_points(group=group))
        self._lock = threading.RLock()
        self._discovered = {}  # group -> {name: [_Candidate, ...]}
        self._loaded = {}      # (group, name, distribution, value) -> object
        self._runtime = {}     # group -> {name: object}
        self._warned = set()   # (group, name) whose shadowing plugin was warned about

    # -- discovery ------------------------------------------------------------------------

    def _check_group(self, group):
        if group not in self.validators:
            raise PluginError(
                f"unknown plugin group {group!r}; the groups are {sorted(self.validators)}")

    def _discover(self, group):
        with self._lock:
            found = self._discovered.get(group)
            if found is not None:
                return found
            found = {}
            seen = set()
            for ep in self._entry_points(group):
                dist = getattr(ep, "dist", None)
                if dist is not None:
                    dist_name = dist.metadata.get("Name") or "(unnamed distribution)"
                    version = dist.version or ""
                else:
                    dist_name, version = "(unknown distribution)", ""
                ident = (canonical_distribution_name(dist_name), ep.value, ep.name)
                if ident in seen:  # the same distribution found twice on sys.path
                    continue
                seen.add(ident)
                found.setdefault(ep.name, []).append(
                    _Candidate(group, ep.name, ep.value, dist_name, version, ep))
            self._discovered[group] = found
            return found

    def _visible(self, group):
        """{name: [candidates]} that this call may see (autoload switch applied)."""
        found = self._discover(group)
        if autoload_enabled():
            return found
        return {name: builtins for name, cands in found.items()
                if (builtins := [c for c in cands if c.builtin])}

    def refresh(self):
        """Forget discovered metadata and loaded objects; runtime registrations stay."""
        importlib.invalidate_caches()
        with self._lock:
            self._discovered.clear()
            self._loaded.clear()
            self._warned.clear()
            _PROVIDES.clear()

    # -- queries --------------------------------------------------------------------------

    def names(self, group):
        self._check_group(group)
        with self._lock:
            return tuple(sorted(set(self._visible(group)) | set(self._runtime.get(group, ()))))

    def describe(self, group=None):
        groups = [group] if group is not None else list(self.validators)
        rows = []
        for g in groups:
            self._check_group(g)
            with self._lock:
                for name, cands in sorted(self._visible(g).items()):
                    rows.extend(PluginInfo(g, name, c.distribution, c.version, c.value)
                                for c in cands)
                for name, obj in sorted(self._runtime.get(g, {}).items()):
                    rows.append(PluginInfo(g, name, RUNTIME_DISTRIBUTION, "",
                                           _qualified_name(obj)))
        return rows

    def clashes(self, group=None):
        groups = [group] if group is not None else list(self.validators)
        out = {}
        for g in groups:
            self._check_group(g)
            for name, cands in self._visible(g).items():
                if len(cands) > 1:
                    out[(g, name)] = [PluginInfo(g, name, c.distribution, c.version, c.value)
                                      for c in cands]
        return out

    # -- loading --------------------------------------------------------------------------

    def _not_found(self, group, name):
        visible = self.names(group)
        hint = ""
        if not autoload_enabled() and name in self._discover(group):
            dists = sorted({c.distribution for c in self._discover(group)[name]})
            hint = (f"; it is offered by {', '.join(map(repr, dists))}, but {AUTOLOAD_ENV} "
                    f"is set, so only spheral's built-ins and runtime registrations are "
                    f"visible")
        return PluginError(
            f"no plugin named {name!r} in group {group!r}{hint}; available: "
            f"{', '.join(visible) if visible else '(none)'}")

    def load(self, group, name):
        self._check_group(group)
        with self._lock:
            runtime = self._runtime.get(group, {})
            if name in runtime:
                return runtime[name]
            visible = self._visible(group)
            cands = visible.get(name)
            if not cands and ":" in name:
                # "distribution:name": the entry point of one distribution, by its name
                dist, bare = name.split(":", 1)
                cands = [c for c in visible.get(bare, ())
                         if canonical_distribution_name(c.distribution)
                         == canonical_distribution_name(dist)]
            if not cands:
                raise self._not_found(group, name)
            host = [c for c in cands if c.builtin]
            if len(host) > 1 and len({c.value for c in host}) == 1:
                # the host's entry point recorded twice (a leftover record of the old
                # distribution name beside pyspheral's): one object, so take the current
                keep = min(host, key=lambda c: canonical_distribution_name(c.distribution)
                           != CORE_DISTRIBUTION)
                cands = [c for c in cands if not c.builtin or c is keep]
                host = [keep]
            if len(cands) > 1 and len(host) == 1:
                others = [c for c in cands if not c.builtin]
                import warnings

                from .errors import SpheralWarning
                if (group, name) not in self._warned:
                    self._warned.add((group, name))
                    warnings.warn(SpheralWarning(
                        f"plugin name {name!r} in group {group!r} is also offered by "
                        + "; ".join(c.describe() for c in others)
                        + f"; spheral's own {name!r} is used, the other is reachable as "
                        + ", ".join(repr(f"{c.distribution}:{name}") for c in others)),
                        stacklevel=3)
                cands = host
            if len(cands) > 1:
                listing = "; ".join(c.describe() for c in cands)
                err = PluginError(
                    f"plugin name {name!r} in group {group!r} is offered by "
                    f"{len(cands)} entry points: {listing}. spheral does not pick one: "
                    f"uninstall or rename all but one of them, or register the wanted object "
                    f"with spheral.plugins.register({group!r}, {name!r}, obj)")
                err.group, err.name, err.candidates = group, name, tuple(cands)
                raise err
            cand = cands[0]
            cache_key = (group, name, cand.distribution, cand.value)
            if cache_key in self._loaded:
                return self._loaded[cache_key]
            try:
                obj = cand.entry_point.load()
            except KeyboardInterrupt:
                raise
            except BaseException as exc:
                # anything a plugin's import does, SystemExit included, is its failure,
                # not the host's
                fix = (f"fix or uninstall {cand.distribution!r}"
                       if not cand.builtin else f"reinstall {CORE_DISTRIBUTION}")
                raise _entry_point_error(
                    cand, f"failed to import: {type(exc).__name__}: {exc}. Other plugins are "
                          f"unaffected; {fix}, or set {AUTOLOAD_ENV}=1 to use only spheral's "
                          f"built-ins") from exc
            problem = self._validate(group, obj)
            if problem is not None:
                raise _entry_point_error(cand, f"loaded an object of the wrong kind: {problem}")
            self._loaded[cache_key] = obj
            return obj

    def _validate(self, group, obj):
        return self.validators[group](obj)

    # -- runtime registration -------------------------------------------------------------

    def register(self, group, name, obj=_UNSET, *, override=False):
        self._check_group(group)
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise PluginError(
                f"plugin name in group {group!r} must be a non-empty string without "
                f"surrounding blanks, got {name!r}")
        if obj is _UNSET:
            def decorator(target):
                self.register(group, name, target, override=override)
                return target
            return decorator
        problem = self._validate(group, obj)
        if problem is not None:
            raise PluginError(f"cannot register {name!r} in group {group!r}: {problem}")
        with self._lock:
            table = self._runtime.setdefault(group, {})
            if name in table and not override:
                raise PluginError(
                    f"{name!r} is already registered at run time in group {group!r} "
                    f"(as {_qualified_name(table[name])}); pass override=True to replace it")
            table[name] = obj
        return obj

    def unregister(self, group, name):
        self._check_group(group)
        with self._lock:
            table = self._runtime.get(group, {})
            if name not in table:
                raise PluginError(
                    f"{name!r} was not registered at run time in group {group!r}; runtime "
                    f"registrations there: {sorted(table) or '(none)'}")
            return table.pop(name)
