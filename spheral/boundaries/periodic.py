"""PeriodicBoundary: a pair of parallel planes identified with each other."""

import numpy as np

from .._kernels import _support
from ..errors import BoundaryError
from ._plane import _Plane
from .base import Boundary, _key_of, support_radius

__all__ = ["PeriodicBoundary"]


class PeriodicBoundary(Boundary):
    """Periodic boundary between two parallel planes, in both directions.

    Parameters
    ----------
    point1, normal1 : array_like, shape (dim,)
        The lower plane and its normal, pointing into the domain.
    point2, normal2 : array_like, shape (dim,)
        The upper plane and its normal, pointing into the domain (so ``normal2`` is
        ``-normal1``).

    Raises
    ------
    BoundaryError
        If the normals are not antiparallel, the planes do not bound a slab of positive
        width, or a node's kernel support exceeds the period.

    Notes
    -----
    With :math:`n = n_1` and period :math:`L = (p_2 - p_1)\\cdot n`, a node within reach of
    plane 1 gets a ghost at :math:`x + L n` (beyond plane 2) and a node within reach of
    plane 2 one at :math:`x - L n`; vectors and tensors are copied unchanged. "Within reach"
    is :math:`0 \\le d \\le R_{max}`, the largest kernel support radius of any node touching
    either plane (Spheral, ``PlanarBoundary::setGhostNodes``). Ghosts of earlier boundaries
    are imaged too, so a second and third periodic boundary produce the edge and corner
    ghosts of a periodic box. Nodes that leave through one plane re-enter through the other
    (positions wrapped by whole periods).

    Examples
    --------
    >>> import spheral as sph
    >>> px = sph.PeriodicBoundary((0.0, 0.0), (1.0, 0.0), (1.0, 0.0), (-1.0, 0.0))  # doctest: +SKIP
    """

    _renews_ghosts = True      # see spheral.boundaries.base.renew_ghost_nodes

    def __init__(self, point1, normal1, point2, normal2):
        super().__init__()
        self.plane1 = _Plane(point1, normal1, "PeriodicBoundary (plane 1)")
        self.plane2 = _Plane(point2, normal2, "PeriodicBoundary (plane 2)")
        if self.plane1.dim != self.plane2.dim:
            raise BoundaryError(
                f"PeriodicBoundary: planes have {self.plane1.dim} and {self.plane2.dim} components")
        n1, n2 = self.plane1.normal, self.plane2.normal
        if not np.isclose(n1 @ n2, -1.0, rtol=0.0, atol=1e-12):
            raise BoundaryError(
                f"PeriodicBoundary: normals {tuple(n1)} and {tuple(n2)} must be antiparallel, "
                "both pointing into the domain")
        self.period = float((self.plane2.point - self.plane1.point) @ n1)
        if not self.period > 0.0:
            raise BoundaryError(
                f"PeriodicBoundary: plane 2 must lie on the side normal1 points to; the planes "
                f"are {self.period} apart along normal1")
        self._shift = self.period * n1

    @property
    def dim(self):
        return self.plane1.dim

    @property
    def shift(self):
        """Translation from plane 1 to plane 2 (``L n1``)."""
        return self._shift.copy()

    def _select(self, nl, extent_factor, rows=None):
        # (rows: only the first rows of the node list, see renew_ghost_nodes)
        x = nl.position.all_values[:rows]
        R = support_radius(nl.H.all_values[:rows], nl.kernel_extent * extent_factor)
        (d1, d2), rmax = self._planes_band((self.plane1, self.plane2), x, R)
        if rmax == 0.0:
            return np.empty(0, dtype=np.int64), {"sign": np.empty(0)}
        if not rmax < self.period:
            raise BoundaryError(
                f"PeriodicBoundary: node list {nl.name!r} has kernel support {rmax} reaching "
                f"beyond the period {self.period}; refine the resolution or enlarge the box")
        c1 = _support.plane_controls(d1, rmax)
        c2 = _support.plane_controls(d2, rmax)
        control = np.concatenate([c1, c2])
        sign = np.concatenate([np.ones(c1.size), -np.ones(c2.size)])
        return control, {"sign": sign, "offset": sign[:, None] * self._shift}

    def _map_positions(self, s, xc):
        return xc + self._ghost_offsets(s)

    def _ghost_form(self):
        return ("offset", self._ghost_offsets, self.operator)

    def _geometry_key(self):
        return _key_of(self.plane1.point, self.plane1.normal, self.plane2.point,
                       self.plane2.normal, self._shift, self.operator)

    def _ghost_offsets(self, s):
        off = s.extra.get("offset")
        if off is None or off.shape != (s.control.size, self.dim):
            off = s.extra["sign"][:, None] * self._shift
        return off

    def _violations(self, x):
        return ((self.plane1.signed_distance(x) < 0.0)
                | (self.plane2.signed_distance(x) < 0.0)).nonzero()[0]

    def _enforce_positions(self, x):
        # wrap by whole periods until 0 <= d1 < L
        d1 = self.plane1.signed_distance(x)
        k = np.floor(d1 / self.period)
        out = x - k[:, None] * self._shift
        # round-off can leave d1 == L exactly; keep such nodes on plane 1 instead
        d1 = self.plane1.signed_distance(out)
        out[d1 >= self.period] -= self._shift
        return out

    def __repr__(self):
        t = lambda a: tuple(a.tolist())  # noqa: E731  plain floats, not numpy reprs
        return (f"PeriodicBoundary(point1={t(self.plane1.point)}, normal1={t(self.plane1.normal)}, "
                f"point2={t(self.plane2.point)}, normal2={t(self.plane2.normal)})")
