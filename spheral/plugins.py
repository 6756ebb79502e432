"""Plugins: physics packages, update policies, integrators and scenes found by entry point.

Third-party distributions extend spheral without touching its integrators by declaring
entry points in one of four groups (PyPA entry-point specification; the groups carry our
distribution name as prefix)::

    [project.entry-points."spheral.physics"]
    Drag = "my_physics:LinearDrag"

spheral's own built-in packages, policies, integrators and scenes are registered through
the same groups in spheral's ``pyproject.toml``: there is no second, hand-kept list.

=======================  =====================================================
group                    an entry point must name
=======================  =====================================================
``spheral.physics``      a subclass of :class:`spheral.Physics` (a class, not a
                         factory: it is instantiated by the caller with its own
                         keyword arguments, and checked when it is loaded)
``spheral.policies``     a subclass of :class:`spheral.UpdatePolicyBase`
``spheral.integrators``  a subclass of :class:`spheral.Integrator`
``spheral.scenes``       a :class:`spheral.scenes.Scene` subclass or instance, or
                         a callable that builds one
=======================  =====================================================

Rules
-----
- :func:`names` and :func:`describe` read installed metadata only; they never import a
  plugin, so a broken plugin cannot break listing.
- :func:`load` imports one entry point, checks the kind of the object against its group
  and caches it. A failure raises :class:`spheral.PluginError` naming the entry point, its
  value and its distribution; every other plugin stays usable.
- Two distributions offering the same name in one group is a clash: :func:`names` lists the
  name once, :func:`load` raises a :class:`~spheral.PluginError` naming both distributions
  and values (see :func:`clashes`). spheral never picks one silently.
- :func:`register` adds an object at run time (scripts, tests). It deliberately shadows an
  installed entry point of the same name; registering a name that is already registered at
  run time needs ``override=True``.
- ``SPHERAL_DISABLE_PLUGIN_AUTOLOAD=1`` (any non-empty value other than ``0``) hides every
  entry point except those of the ``spheral`` distribution itself; runtime registrations stay
  visible. It is read on every call, like pytest's ``PYTEST_DISABLE_PLUGIN_AUTOLOAD``.

Examples
--------
>>> import spheral.plugins as plugins
>>> "spheral.physics" in plugins.GROUPS
True
>>> from spheral.state import UpdatePolicyBase
>>> @plugins.register("spheral.policies", "doc-example-policy")
... class Frozen(UpdatePolicyBase):
...     def update(self, key, state, derivs, multiplier, t, dt):
...         pass
>>> plugins.load("spheral.policies", "doc-example-policy") is Frozen
True
>>> _ = plugins.unregister("spheral.policies", "doc-example-policy")
"""

from ._plugin_registry import (
    AUTOLOAD_ENV,
    GROUPS,
    PluginInfo,
    PluginRegistry,
    _UNSET,
    autoload_enabled,
)

__all__ = [
    "origin",
    "creation_failure",
    "GROUPS",
    "AUTOLOAD_ENV",
    "PluginInfo",
    "names",
    "load",
    "register",
    "unregister",
    "refresh",
    "describe",
    "clashes",
    "check",
    "autoload_enabled",
    "validators",
]

_registry = PluginRegistry()

#: group -> ``validator(obj)``; returns ``None`` when ``obj`` fits, else a sentence saying
#: what it is and what was expected. Used by :func:`load` and :func:`register`.
validators = _registry.validators


def names(group):
    """Names visible in an entry-point group, sorted; never imports a plugin.

    Parameters
    ----------
    group : str
        One of :data:`GROUPS`.

    Returns
    -------
    tuple of str
        Entry-point names plus runtime registrations, each name once (also when two
        distributions clash on it).

    Raises
    ------
    PluginError
        ``group`` is not a known group.
    """
    return _registry.names(group)


def load(group, name):
    """Import (once) and return the object a plugin name stands for.

    Parameters
    ----------
    group : str
        One of :data:`GROUPS`.
    name : str
        A name from :func:`names`.

    Returns
    -------
    object
        The runtime-registered object if there is one, else the entry point's object,
        checked against ``validators[group]`` and cached until :func:`refresh`.

    Raises
    ------
    PluginError
        The name is unknown (the message lists the available names); two distributions
        offer it (the message names both and their values); the entry point failed to
        import (chained to the original exception); or it loaded an object of the wrong
        kind. The error carries ``group``, ``name`` and, for one entry point, ``value`` and
        ``distribution`` attributes.
    """
    return _registry.load(group, name)


def register(group, name, obj=_UNSET, *, override=False):
    """Register ``obj`` under ``name`` at run time (usable as a class decorator).

    Parameters
    ----------
    group : str
        One of :data:`GROUPS`.
    name : str
        Non-empty, without surrounding blanks. Shadows an installed entry point of the
        same name for this process.
    obj : object, optional
        Checked against ``validators[group]``. Omit it to get a decorator.
    override : bool, optional
        Replace an earlier runtime registration of ``name`` (default False: that raises).

    Returns
    -------
    object
        ``obj`` (or, without ``obj``, a decorator returning its argument).

    Raises
    ------
    PluginError
        Unknown group, bad name, wrong kind of object, or ``name`` already registered at
        run time without ``override=True``.
    """
    return _registry.register(group, name, obj, override=override)


def unregister(group, name):
    """Remove a runtime registration and return its object.

    Raises
    ------
    PluginError
        ``name`` was not registered at run time in ``group``.
    """
    return _registry.unregister(group, name)


def refresh():
    """Re-read installed metadata and forget loaded objects (after a ``pip install``).

    Runtime registrations are kept.
    """
    _registry.refresh()


def describe(group=None):
    """Rows ``(group, name, distribution, version, value)`` for every visible plugin.

    Parameters
    ----------
    group : str, optional
        Restrict to one group; default all of :data:`GROUPS`.

    Returns
    -------
    list of PluginInfo
        Sorted by group then name; a clashing name has one row per entry point; runtime
        registrations have distribution ``"(runtime)"`` and an empty version. Nothing is
        imported.
    """
    return _registry.describe(group)


def origin(obj):
    """Where a plugin object comes from, for error messages: ``"entry point 'name' in group
    'g' (distribution 'd' 1.0)"`` for each entry point whose value is ``obj`` (by module and
    qualified name), ``"module:qualname"`` when none is. Nothing is imported."""
    cls = obj if isinstance(obj, type) or callable(obj) else type(obj)
    module = getattr(cls, "__module__", None)
    qual = getattr(cls, "__qualname__", None) or getattr(cls, "__name__", repr(cls))
    value = f"{module}:{qual}" if module else qual
    rows = [r for r in describe() if r.value == value]
    if not rows:
        return value
    return "; ".join(
        f"entry point {r.name!r} in group {r.group!r} (distribution {r.distribution!r}"
        f"{' ' + r.version if r.version else ''})" for r in rows)


def creation_failure(what, obj, exc):
    """The message for a plugin object ``obj`` whose construction raised ``exc``:
    ``what`` (e.g. ``"scene 'tube'"``), where ``obj`` comes from (:func:`origin`) and the
    exception."""
    return f"{what} ({origin(obj)}) raised {type(exc).__name__} while being created: {exc}"


def clashes(group=None):
    """Names offered by more than one entry point: ``{(group, name): [PluginInfo, ...]}``."""
    return _registry.clashes(group)


def check(package, db):
    """Check that physics packages' state, derivatives and policies fit together.

    Integrators run this on their whole package list when packages are appended
    (``check_contracts=True``). The packages are registered, in order, into a fresh State
    and StateDerivatives exactly as a step does, and every problem is collected:

    1. an increment policy (``IncrementState`` family, and the increment fallback of
       ``ReplaceState``/``ReplaceBoundedState`` used by predictor stages) finds no
       ``"delta <name>..."`` derivative on its node list, or a non-wildcard one finds more
       than one;
    2. a replacement policy (``PureReplaceState`` family) finds no ``"new <key>"`` field;
    3. a derivative or replacement entry is not a Field of the state field's node list and
       value shape;
    4. a dependency names a field that no policy controls (or that is not registered);
    5. the dependencies between field names form a cycle;
    6. a ``"delta ..."`` derivative is read by no policy on its node list (its contribution
       would be dropped);
    7. ``register_state`` or ``register_derivatives`` raised.

    A problem belongs to the package that last enrolled the policy or derivative at fault.

    Parameters
    ----------
    package : spheral.Physics or sequence of spheral.Physics
        A sequence is checked together, which cross-package conventions need (a gravity
        package's ``"delta velocity gravity"`` feeding the hydro velocity policy).
    db : spheral.DataBase

    Raises
    ------
    ContractError
        Listing every problem, each naming the package label, key and node list; the
        ``problems`` attribute holds them as ``(package, key, node_list, message)`` tuples.
    """
    from ._plugin_contract import check_package

    check_package(package, db)
