"""Node lists: named sets of nodes (particles) that own their durable fields."""

import weakref

import numpy as np

from ._kernels._ghost_refresh import resize_ghost_rows as _resize_ghost_rows
from ._kernels._ghost_refresh import zero_ghost_rows as _zero_ghost_rows
from .errors import FieldError, ValidationError
from .field import Field, _check_name
from .field_names import HydroFieldNames as HFN

__all__ = ["NodeList", "FluidNodeList"]


def _positive(name, value, owner):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{owner}: {name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise ValidationError(f"{owner}: {name} must be positive and finite, got {value!r}")
    return v


class NodeList:
    """A named set of ``n`` nodes in ``dim`` dimensions.

    Owns the durable fields every node has: ``mass`` (scalar), ``position`` and
    ``velocity`` (shape ``(dim,)``), ``H`` (symmetric inverse smoothing-scale tensor,
    ``(dim, dim)``, identity by default) and ``work`` (scalar cost estimate). Ghost nodes,
    created by boundaries, are stored after the internal nodes of every field.

    Parameters
    ----------
    name : str
        Unique name within a DataBase; the node-list part of registry keys.
    n : int
        Number of internal nodes (>= 0).
    dim : {1, 2, 3}
        Spatial dimension.
    kernel_extent : float, optional
        Kernel support in units of h (default 2.0).
    n_per_h : float, optional
        Target number of nodes per smoothing length for the ideal-H iteration (default 2.01).
    h_min, h_max : float, optional
        Bounds on the smoothing length (defaults 1e-20, 1e20).
    h_ratio_min : float, optional
        Smallest allowed ratio of the minor to major axis of H (default 0.1).
    """

    def __init__(self, name, n, dim, kernel_extent=2.0, n_per_h=2.01, h_min=1e-20, h_max=1e20,
                 h_ratio_min=0.1):
        self._name = _check_name(name, "node list")
        owner = f"node list {name!r}"
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
            raise ValidationError(f"{owner}: n must be a non-negative integer, got {n!r}")
        if dim not in (1, 2, 3):
            raise ValidationError(f"{owner}: dim must be 1, 2 or 3, got {dim!r}")
        self._dim = int(dim)
        self._n_internal = int(n)
        self._n_ghost = 0
        # every Field on this list, by id, as weak references (a field that is no longer
        # used removes itself); resized together when the node counts change
        self._attached = {}
        self._fields = {}
        self._global_ids = None
        #: True once :func:`spheral.parallel.distribute` divided this list between the MPI
        #: ranks: another rank may then need this rank's rows in a ghost refresh even when
        #: this rank holds no ghost of the list, so refreshes do not skip it
        self.divided = False
        self.kernel_extent = _positive("kernel_extent", kernel_extent, owner)
        self.n_per_h = _positive("n_per_h", n_per_h, owner)
        self.h_min = _positive("h_min", h_min, owner)
        self.h_max = _positive("h_max", h_max, owner)
        if self.h_min > self.h_max:
            raise ValidationError(f"{owner}: h_min ({h_min}) exceeds h_max ({h_max})")
        self.h_ratio_min = _positive("h_ratio_min", h_ratio_min, owner)
        d = self._dim
        self.mass = self._own(Field(HFN.mass, self))
        self.position = self._own(Field(HFN.position, self, (d,)))
        self.velocity = self._own(Field(HFN.velocity, self, (d,)))
        self.H = self._own(Field(HFN.H, self, (d, d)))
        self.H.all_values[...] = np.eye(d)
        self.work = self._own(Field(HFN.work, self))
        # integrators zero the work estimate before every derivative evaluation; most
        # evaluations never touch it, so the fill waits for the first access
        self.work.zero_on_demand = True

    def _own(self, field):
        self._fields[field.name] = field
        return field

    def _attach(self, field):
        attached = self._attached
        key = id(field)
        attached[key] = weakref.ref(field, lambda _ref, key=key: attached.pop(key, None))

    # -- sizes --------------------------------------------------------------------------
    @property
    def name(self):
        return self._name

    @property
    def dim(self):
        return self._dim

    @property
    def n_internal(self):
        """Number of internal (owned, evolved) nodes."""
        return self._n_internal

    @property
    def n_ghost(self):
        """Number of ghost nodes stored after the internal ones."""
        return self._n_ghost

    @property
    def num_nodes(self):
        """Internal plus ghost nodes."""
        return self._n_internal + self._n_ghost

    def __len__(self):
        return self._n_internal

    @property
    def global_ids(self):
        """The internal nodes' global ids (int64, read-only): the row of each node in the
        whole problem, ``0 .. n - 1`` unless :func:`spheral.parallel.distribute` gave this
        rank part of the nodes. Results gathered from several ranks are put in this order."""
        ids = self._global_ids
        if ids is None or ids.shape[0] != self._n_internal:
            ids = np.arange(self._n_internal, dtype=np.int64)
            if self._global_ids is not None and self._global_ids.size:
                # nodes added after a distribution: new ids after every id this rank knows
                k = min(self._global_ids.shape[0], self._n_internal)
                ids[:k] = self._global_ids[:k]
                ids[k:] = self._global_ids.max() + 1 + np.arange(self._n_internal - k)
            ids.setflags(write=False)
            self._global_ids = ids
        return ids

    def _set_global_ids(self, ids):
        ids = np.array(ids, dtype=np.int64)
        if ids.shape != (self._n_internal,):
            raise ValidationError(
                f"node list {self._name!r}: {ids.shape[0] if ids.ndim else 0} global ids for "
                f"{self._n_internal} internal nodes")
        ids.setflags(write=False)
        self._global_ids = ids

    def set_ghost_count(self, n_ghost):
        """Resize every field to hold ``n_ghost`` ghosts.

        Internal values are kept, and so are the first ``min(old, new)`` ghost values (a
        boundary appends its ghosts after those of earlier boundaries); new ghosts are 0.
        """
        n_ghost = int(n_ghost)
        if n_ghost < 0:
            raise ValidationError(f"node list {self._name!r}: ghost count must be >= 0, got {n_ghost}")
        if n_ghost == self._n_ghost:
            return
        self._n_ghost = n_ghost
        # the resizes that only move the end of the ghost rows inside a field's spare
        # capacity are done in one compiled pass; the others by Field._resize
        for f in _resize_ghost_rows(list(self._attached.values()), self._n_internal + n_ghost):
            f._resize(self._n_internal, self._n_internal, self.num_nodes)

    def _zero_ghost_rows(self):
        """Zero the ghost rows of every field, keeping the ghost count and the fields'
        arrays: what ``set_ghost_count(0)`` and growing the count back leave in them (the
        boundaries make their ghosts anew in the same rows, see
        :func:`spheral.boundaries.base.renew_ghost_nodes`)."""
        _zero_ghost_rows(list(self._attached.values()), self._n_internal)

    def resize(self, n_internal):
        """Change the number of internal nodes (ghosts are dropped; kept values preserved)."""
        n_internal = int(n_internal)
        if n_internal < 0:
            raise ValidationError(f"node list {self._name!r}: n must be >= 0, got {n_internal}")
        old = self._n_internal
        self._n_internal, self._n_ghost = n_internal, 0
        for ref in list(self._attached.values()):
            f = ref()
            if f is not None:
                f._resize(old, n_internal, n_internal)

    # -- fields -------------------------------------------------------------------------
    @property
    def fields(self):
        """Mapping name -> Field of the node list's own durable fields."""
        return dict(self._fields)

    def field(self, name):
        try:
            return self._fields[name]
        except KeyError:
            raise FieldError(
                f"node list {self._name!r} has no field {name!r}; it has {sorted(self._fields)}"
            ) from None

    def h(self):
        """Isotropic smoothing length per internal node: ``dim / trace(H)``."""
        Hv = self.H.values
        return self._dim / np.trace(Hv, axis1=1, axis2=2)

    def __repr__(self):
        return (f"{type(self).__name__}({self._name!r}, n={self._n_internal}, dim={self._dim}, "
                f"n_ghost={self._n_ghost})")


class FluidNodeList(NodeList):
    """A NodeList of fluid: adds ``mass_density``, ``specific_thermal_energy`` and an EOS.

    Parameters
    ----------
    name, n, dim, kernel_extent, n_per_h, h_min, h_max, h_ratio_min
        As for :class:`NodeList`.
    eos : object
        Equation of state (e.g. :class:`spheral.GammaLawGas`) used by hydro packages.
    rho_min, rho_max : float, optional
        Bounds on the mass density enforced by density update policies
        (defaults 1e-200, 1e200).
    """

    def __init__(self, name, n, dim, eos=None, rho_min=1e-200, rho_max=1e200, **kwargs):
        super().__init__(name, n, dim, **kwargs)
        owner = f"node list {name!r}"
        self.eos = eos
        self.rho_min = _positive("rho_min", rho_min, owner)
        self.rho_max = _positive("rho_max", rho_max, owner)
        if self.rho_min > self.rho_max:
            raise ValidationError(f"{owner}: rho_min ({rho_min}) exceeds rho_max ({rho_max})")
        self.mass_density = self._own(Field(HFN.mass_density, self))
        self.specific_thermal_energy = self._own(Field(HFN.specific_thermal_energy, self))
