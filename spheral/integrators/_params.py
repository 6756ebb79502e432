"""Parameter constraints of the integrators, declared as data with one message template.

Each constraint normalises a value (``bool``, ``int`` or ``float``) or raises
:class:`~spheral.ValidationError` with the message
``"<owner>: parameter <name> must be <allowed>, got <value>"``.
"""

import math
import numbers

from ..errors import ValidationError

__all__ = ["Real", "Integer", "Boolean", "check", "TIME_CONTROLS", "TimeControl"]


def _fail(owner, name, allowed, value):
    raise ValidationError(f"{owner}: parameter {name!r} must be {allowed}, got {value!r}")


class Real:
    """A real number in an interval; ``inf`` only if ``allow_inf``; ``None`` if ``optional``."""

    def __init__(self, low=-math.inf, high=math.inf, low_open=False, high_open=False,
                 allow_inf=False, optional=False):
        self.low, self.high = low, high
        self.low_open, self.high_open = low_open, high_open
        self.allow_inf = allow_inf
        self.optional = optional
        lo = f"{'(' if low_open else '['}{low:g}"
        closed = not high_open and (high != math.inf or allow_inf)
        hi = f"{high:g}{']' if closed else ')'}"
        what = "a finite real" if not allow_inf else "a real (inf allowed)"
        self.allowed = f"{what} in {lo}, {hi}" + (" or None" if optional else "")

    def __call__(self, owner, name, value):
        if type(value) is float and self.low < value < self.high:  # the common case, fast
            if value != math.inf or self.allow_inf:
                return value
        if value is None and self.optional:
            return None
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            _fail(owner, name, self.allowed, value)
        v = float(value)
        if math.isnan(v) or (math.isinf(v) and not self.allow_inf):
            _fail(owner, name, self.allowed, value)
        if v < self.low or (self.low_open and v == self.low):
            _fail(owner, name, self.allowed, value)
        if v > self.high or (self.high_open and v == self.high):
            _fail(owner, name, self.allowed, value)
        return v


class Integer:
    """An integer ``>= low``."""

    def __init__(self, low=0):
        self.low = low
        self.allowed = f"an integer >= {low}"

    def __call__(self, owner, name, value):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < self.low:
            _fail(owner, name, self.allowed, value)
        return int(value)


class Boolean:
    """``True`` or ``False`` (numpy booleans accepted)."""

    allowed = "True or False"

    def __call__(self, owner, name, value):
        if value is True or value is False:
            return value
        if type(value).__name__ == "bool_":
            return bool(value)
        _fail(owner, name, self.allowed, value)


def check(owner, name, value, table):
    """Normalise ``value`` of parameter ``name`` by its constraint in ``table``."""
    return table[name](owner, name, value)


#: The time controls and clock of :class:`~spheral.integrators.Integrator`
#: (Spheral defaults in the constructor).
TIME_CONTROLS = {
    "dt_min": Real(low=0.0),
    "dt_max": Real(low=0.0, low_open=True, allow_inf=True),
    "dt_growth": Real(low=0.0, low_open=True),
    "dt_check_frac": Real(low=0.0, high=1.0),
    "allow_dt_check": Boolean(),
    "update_boundary_frequency": Integer(low=1),
    "rigorous_boundaries": Boolean(),
    "cull_ghost_nodes": Boolean(),
    "clamp_dt_min": Boolean(),
    "dt_check_multiplier": Boolean(),
    "last_dt": Real(low=0.0, low_open=True, allow_inf=True),
    "current_time": Real(),
    "current_cycle": Integer(low=0),
    "dt_multiplier": Real(low=0.0, low_open=True),
    "check_contracts": Boolean(),
    "redistribute_every": Integer(low=0),
}


class TimeControl:
    """Descriptor of a validated time control stored as ``_<name>``."""

    def __set_name__(self, owner, name):
        self.name = name
        self.slot = "_" + name

    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        return getattr(obj, self.slot)

    def __set__(self, obj, value):
        value = check(type(obj).__name__, self.name, value, TIME_CONTROLS)
        setattr(obj, self.slot, value)
        if self.name in ("dt_min", "dt_max") and hasattr(obj, "_dt_min") and hasattr(obj, "_dt_max"):
            if obj._dt_min > obj._dt_max:
                raise ValidationError(
                    f"{type(obj).__name__}: parameter 'dt_min' must be <= dt_max "
                    f"({obj._dt_max!r}), got {obj._dt_min!r}")
