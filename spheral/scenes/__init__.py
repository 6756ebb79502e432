"""Scenes: named problem setups, built-in, from plugins, or from TOML files.

A scene is a :class:`Scene` subclass with declared :class:`Option` s; ``build()`` returns a
:class:`Problem` (database, integrator with its packages and boundaries, goal time, and the
analytic solution where one exists). Built-in and plugin scenes are found through the
``spheral.scenes`` entry-point group (:func:`names`, :func:`get`); a TOML file describes
the same thing (:mod:`spheral.scenes.toml`). :func:`load` accepts either.

Examples
--------
>>> from spheral import scenes
>>> scene = scenes.load("sod", n=200)              # doctest: +SKIP
>>> problem = scene.build()                        # doctest: +SKIP
"""

import os

from ..errors import PluginError, SceneError, SpheralError
from .base import Option, Problem, Scene, norms

__all__ = ["Option", "Scene", "Problem", "norms", "names", "get", "load", "is_scene_file",
           "scene_options"]

GROUP = "spheral.scenes"


def names():
    """Names of the scenes in the ``spheral.scenes`` entry-point group (nothing imported)."""
    from .. import plugins

    return plugins.names(GROUP)


def get(name):
    """The object registered under ``name``: a Scene subclass, instance or factory.

    Raises
    ------
    SceneError
        No scene of that name (the message lists the available ones), or it failed to load.
    """
    from .. import plugins

    available = names()
    if name not in available and ":" not in name:   # "dist:name" is a clashing plugin's
        raise SceneError(f"unknown scene {name!r}; available scenes: {list(available)} (or give "
                         "a TOML scene file)")
    try:
        return plugins.load(GROUP, name)
    except PluginError as exc:
        raise SceneError(f"scene {name!r} could not be loaded: {exc}") from exc


def scene_options(obj):
    """The declared options of a scene class, instance or factory (a factory declares none
    unless it has an ``options`` attribute)."""
    return tuple(getattr(obj, "options", ()) or ())


def is_scene_file(spec):
    """True when ``spec`` names a TOML scene file (by suffix, or an existing file)."""
    spec = os.fspath(spec)
    return spec.endswith(".toml") or (os.path.sep in spec and os.path.isfile(spec))


def instantiate(obj, name, options):
    """A Scene instance from a registered object and option values."""
    if not (isinstance(obj, (type, Scene)) or callable(obj)):
        raise SceneError(f"scene {name!r} is a {type(obj).__name__}, not a scene")
    try:
        if isinstance(obj, type) and issubclass(obj, Scene):
            scene = obj(**options)
        elif isinstance(obj, Scene):
            scene = type(obj)(**{**obj.params, **options})
        else:
            scene = obj(**options)
    except SpheralError:
        raise
    except Exception as exc:
        # a plugin's constructor: name it, and where it comes from
        from .. import plugins

        raise SceneError(plugins.creation_failure(f"scene {name!r}", obj, exc)) from exc
    if not isinstance(scene, Scene):
        raise SceneError(f"scene {name!r}: its factory returned a {type(scene).__name__}, "
                         "expected a spheral.scenes.Scene")
    if name is not None:
        scene.name = name  # the name it was found by: what rebuilds it from a restart file
    return scene


def load(spec, **options):
    """A scene ready to ``build()``, from a name, a TOML file, a Scene class or instance.

    Parameters
    ----------
    spec : str, os.PathLike, Scene subclass or Scene
        Entry-point name (``"sod"``), path of a ``.toml`` scene file, or the scene itself.
    **options
        Option values (strings are converted by the options' types).

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        Unknown scene or option, bad option value, bad TOML file.
    """
    if isinstance(spec, Scene) or (isinstance(spec, type) and issubclass(spec, Scene)):
        return instantiate(spec, getattr(spec, "name", None) or getattr(spec, "__name__", None),
                           options)
    spec = os.fspath(spec)
    if is_scene_file(spec):
        from .toml import load_file

        return load_file(spec, **options)
    return instantiate(get(spec), spec, options)
