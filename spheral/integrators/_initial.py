"""The check of the state a run starts from, made once before an integrator's first step.

A bad initial state otherwise runs for thousands of steps, or fails late with an error that
points elsewhere (a zero mass reported as a non-finite energy, a NaN velocity as an H trace).
Each problem is an :class:`~spheral.errors.InitialStateError` naming the field, the node
list and the first offending nodes. Checked, per node list:

* every node list: finite position, velocity and mass;
* fluid node lists: mass > 0, finite mass density > 0, finite specific thermal energy
  inside the equation of state's domain
  (:meth:`~spheral.eos.EquationOfState.specific_thermal_energy_domain`), and H finite,
  symmetric (to 1e-12 of its largest entry) and positive definite;
* every boundary derived from :class:`spheral.Boundary`: no internal node outside it
  (behind a reflecting wall, outside a periodic box).

A fluid node list of fewer than two nodes gets a :class:`~spheral.SpheralWarning`: SPH
needs neighbours.
"""

import warnings

import numpy as np

from ..errors import InitialStateError, SpheralWarning
from ..nodes import FluidNodeList

__all__ = ["check_initial_state"]

_SHOW = 8          # offending node indices quoted in a message


def _first(mask):
    return np.flatnonzero(mask)[:_SHOW].tolist()


def _refuse(field, nl, what, bad, values=None):
    idx = _first(bad)
    shown = ""
    if values is not None:
        v = np.asarray(values)[np.flatnonzero(bad)[:_SHOW]]
        shown = f" (values {np.array2string(v, precision=6, separator=', ')})"
    raise InitialStateError(
        f"initial state: field {field!r} of node list {nl.name!r} {what} at "
        f"{int(np.count_nonzero(bad))} node(s), first indices {idx}{shown}; fix the set-up "
        "before the run starts")


def _rows(field, ni):
    return np.asarray(field.values)[:ni]


def check_initial_state(db, boundaries=()):
    """Raise :class:`~spheral.errors.InitialStateError` for the first problem found.

    Parameters
    ----------
    db : DataBase
    boundaries : sequence, optional
        The integrator's boundaries; those derived from :class:`spheral.Boundary` are
        checked for internal nodes outside them.
    """
    from ..boundaries.base import Boundary

    for nl in db.node_lists:
        ni = nl.n_internal
        for name, field in (("position", nl.position), ("velocity", nl.velocity),
                            ("mass", nl.mass)):
            v = _rows(field, ni).reshape(ni, int(np.prod(field.values.shape[1:])))
            bad = ~np.all(np.isfinite(v), axis=1)
            if bad.any():
                _refuse(name, nl, "is not finite", bad)
        if not isinstance(nl, FluidNodeList):
            continue
        if ni < 2 and not nl.divided:       # a rank's part of a divided list pairs by ghosts
            warnings.warn(SpheralWarning(
                f"fluid node list {nl.name!r} has {ni} node(s): SPH needs neighbours, so its "
                "hydrodynamics does nothing"), stacklevel=3)
        m = _rows(nl.mass, ni)
        if np.any(m <= 0.0):
            _refuse("mass", nl, "is not > 0", m <= 0.0, m)
        rho = _rows(nl.mass_density, ni)
        bad = ~(rho > 0.0) | ~np.isfinite(rho)
        if bad.any():
            _refuse("mass density", nl, "is not finite and > 0", bad, rho)
        eps = _rows(nl.specific_thermal_energy, ni)
        if not np.all(np.isfinite(eps)):
            _refuse("specific thermal energy", nl, "is not finite", ~np.isfinite(eps))
        eos = getattr(nl, "eos", None)
        if eos is not None and hasattr(eos, "specific_thermal_energy_domain"):
            lo, hi = eos.specific_thermal_energy_domain()
            bad = (eps < lo) | (eps > hi)
            if bad.any():
                _refuse("specific thermal energy", nl,
                        f"is outside the domain [{lo}, {hi}] of its {type(eos).__name__}",
                        bad, eps)
        H = _rows(nl.H, ni)
        if H.size:
            bad = ~np.all(np.isfinite(H.reshape(ni, nl.dim * nl.dim)), axis=1)
            if bad.any():
                _refuse("H", nl, "is not finite", bad)
            scale = np.max(np.abs(H), axis=(1, 2))
            asym = np.max(np.abs(H - np.transpose(H, (0, 2, 1))), axis=(1, 2))
            bad = asym > 1e-12 * scale
            if bad.any():
                _refuse("H", nl, "is not symmetric (to 1e-12 of its largest entry)", bad)
            bad = np.linalg.eigvalsh(0.5 * (H + np.transpose(H, (0, 2, 1))))[:, 0] <= 0.0
            if bad.any():
                _refuse("H", nl, "is not positive definite", bad)
    for b in boundaries:
        if not isinstance(b, Boundary):
            continue
        for nl in db.node_lists:
            if getattr(b, "dim", nl.dim) != nl.dim:
                continue
            ni = nl.n_internal
            viol = np.asarray(b._violations(nl.position.values[:ni]), dtype=np.int64)
            if viol.size:
                raise InitialStateError(
                    f"initial state: field 'position' of node list {nl.name!r}: {viol.size} "
                    f"internal node(s) lie outside {b!r}, first indices "
                    f"{viol[:_SHOW].tolist()} (positions "
                    f"{np.array2string(nl.position.values[viol[:3]], precision=6, separator=', ')}"
                    "); " + _outside_hint(b))


def _outside_hint(boundary):
    """What a node outside ``boundary`` at the start would do to the run."""
    from ..boundaries import PeriodicBoundary, ReflectingBoundary

    if isinstance(boundary, ReflectingBoundary):
        return "a reflecting wall would mirror them into the domain"
    if isinstance(boundary, PeriodicBoundary):
        return "a periodic box would wrap them to its other side"
    return "move them inside the boundary before the first step"
