"""StateDerivatives: the registry of derivative, replacement, scratch and pairwise data."""

import numbers

import numpy as np

from .._kernels._registry import zero_fields
from ..field import Field
from .base import StateBase

__all__ = ["StateDerivatives"]


class StateDerivatives(StateBase):
    """Registry of derivative fields, filled by packages in ``evaluate_derivatives``.

    Constructing one runs ``package.register_derivatives(db, derivs)`` for each package and
    enrols the database's connectivity map if built.

    Parameters
    ----------
    db : DataBase, optional
    packages : iterable of Physics, optional
    """

    def __init__(self, db=None, packages=()):
        super().__init__()
        self.db = db
        if db is not None and getattr(db, "connectivity_map", None) is not None:
            self.connectivity_map = db.connectivity_map
        for package in packages:
            package.register_derivatives(db, self)

    def zero(self):
        """Zero every registered entry that has a zero.

        Fields (ghosts included) and numpy arrays are filled with 0; numbers become 0 of their
        type; lists, dicts and sets are emptied; objects with a ``zero()`` method have it
        called. Anything else (e.g. a kernel object) is left alone.
        """
        # the Fields in one compiled pass (spheral._kernels._registry); the rest here
        for key in zero_fields(self, Field):
            v = self._storage[key]
            if isinstance(v, Field):
                v.zero()
            elif isinstance(v, np.ndarray):
                v.fill(0)
            elif isinstance(v, bool):
                self._replace(key, False)
            elif isinstance(v, numbers.Number):
                self._replace(key, type(v)(0))
            elif isinstance(v, (list, dict, set)):
                v.clear()
            elif hasattr(v, "zero") and callable(v.zero):
                v.zero()

    Zero = zero  # Spheral's spelling
