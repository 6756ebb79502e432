"""Pieces the built-in hydro scenes share: kernels, integrators, walls, start-up, norms."""

from collections.abc import Sequence

import numpy as np

from ..errors import SceneError, SpheralError

__all__ = ["as_bool", "make_kernel", "make_viscosity", "make_integrator", "reflecting", "periodic",
           "start_up", "grid_norms", "lattice_sectors", "radial_bins", "KERNELS", "VISCOSITIES",
           "EXPLICIT_INTEGRATORS", "INTEGRATORS", "RegisteredNames"]

KERNELS = ("CubicSpline", "NBSpline4", "NBSpline5", "WendlandC2", "WendlandC4", "WendlandC6")
VISCOSITIES = ("LimitedMonaghanGingold", "MonaghanGingold", "none")
EXPLICIT_INTEGRATORS = ("ForwardEuler", "SynchronousRK2", "CheapSynchronousRK2",
                        "PredictorCorrector", "Verlet", "SynchronousRK4")


class RegisteredNames(Sequence):
    """The built-in names of an entry-point group, then the other names registered in it.

    A scene option's ``choices``: the built-ins are fixed (and listed first); the plugins'
    are looked up whenever the choices are read, so an integrator a pip-installed
    distribution registers is a valid choice without the scene knowing it. Two of these
    are equal when they list the built-ins of the same group; the hash follows that, and
    does not change when plugins come and go.
    """

    __slots__ = ("group", "builtin")

    def __init__(self, group, builtin):
        self.group = group
        self.builtin = tuple(builtin)

    def _names(self):
        from .. import plugins

        try:
            others = tuple(n for n in plugins.names(self.group) if n not in self.builtin)
        except SpheralError:  # the registry could not be read: the built-ins stand
            others = ()
        return self.builtin + others

    def __getitem__(self, index):
        return self._names()[index]

    def __len__(self):
        return len(self._names())

    def __iter__(self):
        return iter(self._names())

    def __contains__(self, name):
        return name in self.builtin or name in self._names()

    def __eq__(self, other):
        if isinstance(other, RegisteredNames):
            return (self.group, self.builtin) == (other.group, other.builtin)
        return NotImplemented

    def __hash__(self):
        return hash((RegisteredNames, self.group, self.builtin))

    def __repr__(self):
        return repr(self._names())

    def __reduce__(self):
        return (RegisteredNames, (self.group, self.builtin))


#: Every registered integrator: the built-ins, explicit then implicit, then the plugins'.
INTEGRATORS = RegisteredNames("spheral.integrators",
                              EXPLICIT_INTEGRATORS + ("BackwardEuler", "CVODEIntegrator"))


def as_bool(value):
    """Option converter: a bool, or the strings true/false/yes/no/1/0 (any case)."""
    if isinstance(value, bool):
        return value
    v = str(value).strip().lower()
    if v in ("true", "yes", "1", "on"):
        return True
    if v in ("false", "no", "0", "off"):
        return False
    raise ValueError(f"expected a boolean, got {value!r}")


def make_kernel(name, dim):
    from .. import kernels

    if name == "CubicSpline":
        return kernels.CubicSpline(dim)
    if name.startswith("NBSpline"):
        return kernels.NBSpline(int(name[-1]), dim)
    if name in ("WendlandC2", "WendlandC4", "WendlandC6"):
        return getattr(kernels, name)(dim)
    raise SceneError(f"unknown kernel {name!r}; choose one of {list(KERNELS)}")


def make_viscosity(name, kernel, Cl=None, Cq=None):
    """The artificial viscosity ``name`` (one of :data:`VISCOSITIES`).

    Unset coefficients take the defaults of Spheral's ``SPH()`` factory
    (src/SPH/SPHHydros.py), which scale with the kernel extent so that the viscosity
    acts over the same physical width whatever the kernel: ``Cl = 2 (extent/2)``,
    ``Cq = 2 (extent/2)^2`` (3 and 4.5 for the quintic B-spline). ``"none"`` is a
    Monaghan-Gingold viscosity with both coefficients zero.
    """
    from ..physics.viscosity import LimitedMonaghanGingoldViscosity, MonaghanGingoldViscosity

    half = 0.5 * kernel.kernel_extent
    if name == "none":
        return MonaghanGingoldViscosity(Cl=0.0, Cq=0.0)
    Cl = 2.0 * half if Cl is None else Cl
    Cq = 2.0 * half * half if Cq is None else Cq
    if name == "LimitedMonaghanGingold":
        return LimitedMonaghanGingoldViscosity(Cl=Cl, Cq=Cq)
    if name == "MonaghanGingold":
        return MonaghanGingoldViscosity(Cl=Cl, Cq=Cq)
    raise SceneError(f"unknown viscosity {name!r}; choose one of {list(VISCOSITIES)}")


def make_integrator(name, db, packages, **controls):
    """The integrator registered as ``name`` in ``spheral.integrators``."""
    from .. import plugins

    try:
        cls = plugins.load("spheral.integrators", name)
    except Exception as exc:
        raise SceneError(f"integrator {name!r} could not be loaded: {exc}") from exc
    try:
        return cls(db, packages, **controls)
    except SpheralError:
        raise
    except Exception as exc:
        raise SceneError(plugins.creation_failure(f"integrator {name!r}", cls, exc)) from exc


def reflecting(point, normal):
    """A reflecting wall (spheral.boundaries.ReflectingBoundary)."""
    from ..boundaries import ReflectingBoundary

    return ReflectingBoundary(point=point, normal=normal)


def periodic(point1, normal1, point2, normal2):
    """A periodic pair of planes (spheral.boundaries.PeriodicBoundary)."""
    from ..boundaries import PeriodicBoundary

    return PeriodicBoundary(point1, normal1, point2, normal2)


def start_up(db, hydro, boundaries):
    """Problem start-up: ideal H of the initial nodes, package start-up hooks, and the
    viscosity's velocity gradient of the initial state (ghosts and connectivity current)."""
    from ..boundaries._plan import refresh_ghosts
    from ..physics.smoothing_scale import iterate_ideal_h

    if hydro.h_update == "ideal":
        iterate_ideal_h(db, hydro.kernel, boundaries)
    else:
        refresh_ghosts(db, boundaries)
        db.update_connectivity_map()
    for p in hydro.pre_subpackages() + [hydro] + hydro.post_subpackages():
        p.initialize_problem_startup(db)
    if hydro.Q.needs_gradient:
        hydro.Q.initialize_gradient(db, hydro.kernel)
    hydro._started_up = True  # the Controller's start-up (SPH.startup_iteration) is done


def radial_bins(r, values, bin_width):
    """Means of ``r`` and of ``values`` over the radial bins ``[k w, (k+1) w)`` that hold a
    node, innermost first: the profile of nodes that scatter at one radius (2D/3D)."""
    k = np.floor(np.asarray(r, dtype=float) / bin_width).astype(np.int64)
    counts = np.bincount(k)
    keep = counts > 0
    return (np.bincount(k, weights=r)[keep] / counts[keep],
            np.bincount(k, weights=values)[keep] / counts[keep])


def lattice_sectors(x):
    """Masks of the nodes within 15 degrees of a coordinate axis (``"axis"``) and of those
    more than 30 degrees from every axis (``"diagonal"``): the lattice directions a
    multi-D shock on a Cartesian lattice can run ahead or lag along."""
    x = np.asarray(x, dtype=float)
    r = np.linalg.norm(x, axis=1)
    cos_axis = np.max(np.abs(x), axis=1) / np.maximum(r, 1e-300)
    psi = np.degrees(np.arccos(np.clip(cos_axis, -1.0, 1.0)))
    return {"axis": psi <= 15.0, "diagonal": psi >= 30.0}


def grid_norms(x, numerical, exact, rmin=None, rmax=None):
    """L1/L2/Linf of ``numerical - exact`` over ``[rmin, rmax]`` with grid weights.

    Each node weighs the length of its cell (midpoints between sorted neighbours, clipped
    to the range): Spheral's ``Pnorm.gridpnorm`` (src/SimulationControl/Pnorm.py).
    """
    x = np.asarray(x, dtype=float)
    err = np.abs(np.asarray(numerical, dtype=float) - np.asarray(exact, dtype=float))
    o = np.argsort(x)
    xs, e = x[o], err[o]
    rmin = xs[0] if rmin is None else rmin
    rmax = xs[-1] if rmax is None else rmax
    mid = 0.5 * (xs[1:] + xs[:-1])
    lo = np.clip(np.concatenate([[xs[0]], mid]), rmin, rmax)
    hi = np.clip(np.concatenate([mid, [xs[-1]]]), rmin, rmax)
    w = hi - lo
    inside = (xs >= rmin) & (xs <= rmax)
    wsum = max(float(w.sum()), 1e-300)
    return {"L1": float(np.sum(w * e) / wsum), "L2": float(np.sqrt(np.sum(w * e * e) / wsum)),
            "Linf": float(e[inside].max()) if inside.any() else 0.0}
