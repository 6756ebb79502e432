"""Scenes: named problem setups (node lists, initial conditions, packages, integrator, goal).

A scene is a :class:`Scene` subclass with declared options; ``Scene(**options).build()``
returns a :class:`Problem` ready to advance. Built-in scenes and plugin scenes are found
through the ``spheral.scenes`` entry-point group; TOML scene files give the same options.
"""

import math
from dataclasses import dataclass, field
from typing import Any, Callable

from ..errors import SceneError

__all__ = ["Option", "Scene", "Problem", "norms"]

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


@dataclass(frozen=True)
class Option:
    """One scene option: name, default, type (callable converting a string/TOML value), help.

    ``choices``, when given, lists the allowed values (after conversion). ``low`` and
    ``high``, when given, bound a number (``low`` itself excluded when ``strict_low``); a
    number outside, or a float that is not finite, is refused naming the option. A ``bool``
    option reads the strings ``true/false``, ``yes/no``, ``on/off`` and ``1/0`` (any case).
    """

    name: str
    default: Any
    type: Callable = float
    help: str = ""
    choices: tuple = None
    low: Any = None
    high: Any = None
    strict_low: bool = False

    def range_problem(self, value):
        """Why ``value`` (converted, not None) is outside the declared range, or None."""
        if self.low is None and self.high is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        if isinstance(value, float) and not math.isfinite(value):
            return "must be finite"
        if self.low is not None and (value <= self.low if self.strict_low else value < self.low):
            return f"must be {'>' if self.strict_low else '>='} {self.low}"
        if self.high is not None and value > self.high:
            return f"must be <= {self.high}"
        return None

    def convert(self, value):
        """``value`` converted with :attr:`type` (strings from the command line included)."""
        if self.type is bool:
            if isinstance(value, str):
                v = value.strip().lower()
                if v in _TRUE:
                    return True
                if v in _FALSE:
                    return False
                raise ValueError(f"not a boolean: {value!r} (use one of {_TRUE + _FALSE})")
            if isinstance(value, (bool, int)) and value in (0, 1):
                return bool(value)
            raise ValueError(f"not a boolean: {value!r}")
        if self.type is int and isinstance(value, float) and not value.is_integer():
            raise ValueError(f"not an integer: {value!r}")
        if self.type is int and isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                f = float(value)  # "1e3" is an integer too
                if f.is_integer():
                    return int(f)
                raise ValueError(f"not an integer: {value!r}") from None
        return self.type(value)


@dataclass
class Problem:
    """What a scene builds.

    Attributes
    ----------
    db : DataBase
    integrator : Integrator
        Holds the packages (``integrator.packages``) and time controls.
    goal_time : float
    errors : callable or None
        ``errors(db, t) -> {field name: {"L1": .., "L2": .., "Linf": ..}}`` against the
        analytic solution, where the scene has one.
    profiles : callable or None
        ``profiles(db, t) -> {"x": coords, field name: (numerical, exact or None)}`` for plots.
    info : dict
        Free-form facts about the setup (resolution, dimension, ...), written to summaries.
    outputs : dict
        Output requests of the scene: ``plot`` (bool), ``restart_every`` (cycles),
        ``snapshot_every`` (cycles); the command line's flags take precedence.
    """

    db: Any
    integrator: Any
    goal_time: float
    errors: Callable = None
    profiles: Callable = None
    info: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)


class Scene:
    """Base class of scenes: subclass, set ``name``, ``description``, ``options``; implement build.

    Parameters
    ----------
    **options
        Values for the declared options; unknown names raise SceneError listing the allowed.
    """

    name = None
    description = ""
    options = ()

    def __init__(self, **options):
        allowed = {o.name: o for o in self.options}
        unknown = sorted(set(options) - set(allowed))
        if unknown:
            raise SceneError(
                f"scene {self.name!r}: unknown option(s) {unknown}; allowed: {sorted(allowed)}"
            )
        params = {}
        for name, opt in allowed.items():
            value = options.get(name, opt.default)
            if value is not None and name in options:
                try:
                    value = opt.convert(value)
                except (TypeError, ValueError) as exc:
                    raise SceneError(
                        f"scene {self.name!r}: option {name!r} expects {getattr(opt.type, '__name__', opt.type)}, "
                        f"got {value!r} ({exc})"
                    ) from None
            if opt.choices is not None and value not in opt.choices:
                raise SceneError(
                    f"scene {self.name!r}: option {name!r} must be one of {list(opt.choices)}, got {value!r}"
                )
            problem = None if value is None else opt.range_problem(value)
            if problem:
                raise SceneError(f"scene {self.name!r}: option {name!r} {problem}, got {value!r}")
            params[name] = value
        self.params = params

    def build(self):
        """Return a :class:`Problem`."""
        raise NotImplementedError(f"scene {self.name!r} must implement build()")

    @classmethod
    def option(cls, name):
        """The declared :class:`Option` called ``name``.

        Raises
        ------
        SceneError
            No such option; the message lists the declared ones.
        """
        for o in cls.options:
            if o.name == name:
                return o
        raise SceneError(f"scene {cls.name!r} has no option {name!r}; its options are "
                         f"{sorted(o.name for o in cls.options)}")

    @classmethod
    def option_names(cls):
        """Names of the declared options, in declaration order."""
        return tuple(o.name for o in cls.options)

    def spec(self):
        """JSON-serialisable description that rebuilds this scene (stored in restart files).

        ``{"kind": "entry_point", "name": ..., "options": {...}}``; scenes built from other
        sources (TOML files) override this.
        """
        return {"kind": "entry_point", "name": self.name, "options": _jsonable(self.params)}


def _jsonable(params):
    out = {}
    for k, v in params.items():
        if isinstance(v, (str, bool, int, float)) or v is None:
            out[k] = v
        elif hasattr(v, "item"):
            out[k] = v.item()
        elif isinstance(v, (list, tuple)):
            out[k] = list(v)
        else:
            out[k] = str(v)
    return out


def norms(numerical, exact, weights=None):
    """L1, L2 and Linf norms of ``numerical - exact`` (weighted means for L1/L2)."""
    import numpy as np

    d = np.abs(np.asarray(numerical, dtype=float) - np.asarray(exact, dtype=float))
    w = np.ones_like(d) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    return {"L1": float(np.sum(w * d)), "L2": float(np.sqrt(np.sum(w * d * d))), "Linf": float(d.max())}
