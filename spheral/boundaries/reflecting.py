"""ReflectingBoundary: a mirror plane."""

import numpy as np

from .._kernels import _support
from ..errors import BoundaryError
from ._plane import _Plane
from .base import Boundary, _key_of, support_radius

__all__ = ["ReflectingBoundary"]


class ReflectingBoundary(Boundary):
    """Mirror boundary through the plane ``(x - point) · normal = 0``.

    The domain is the side the normal points into. Nodes within reach of the plane get
    mirror-image ghosts on the other side; nodes found behind the plane are mirrored back
    with their velocity reflected.

    Parameters
    ----------
    point : array_like, shape (dim,)
        A point on the plane.
    normal : array_like, shape (dim,)
        Normal pointing into the domain (normalised here).

    Raises
    ------
    BoundaryError
        If point and normal differ in length, are not 1-3 dimensional, are not finite, or
        the normal is zero.

    Notes
    -----
    With unit normal :math:`n`, positions map by
    :math:`x' = x - 2\\,[(x - p)\\cdot n]\\,n`, vectors by :math:`R v` and rank-2 tensors
    (H included) by :math:`R T R^T`, where :math:`R = I - 2 n n^T` (Spheral,
    ``planarReflectingOperator``). Control nodes are the nodes with
    :math:`0 \\le (x - p)\\cdot n \\le R_{max}`, where :math:`R_{max}` is the largest
    kernel support radius of any node touching the plane (Spheral,
    ``PlanarBoundary::setGhostNodes``), so gather and scatter neighbours across the plane
    are both covered when h varies.

    Examples
    --------
    >>> import spheral as sph
    >>> wall = sph.ReflectingBoundary(point=(0.0,), normal=(1.0,))   # doctest: +SKIP
    """

    _renews_ghosts = True      # see spheral.boundaries.base.renew_ghost_nodes

    def __init__(self, point, normal):
        super().__init__()
        self.plane = _Plane(point, normal, "ReflectingBoundary")
        n = self.plane.normal
        self.operator = np.eye(n.size) - 2.0 * np.outer(n, n)

    @property
    def dim(self):
        return self.plane.dim

    @property
    def point(self):
        return self.plane.point.copy()

    @property
    def normal(self):
        return self.plane.normal.copy()

    def _select(self, nl, extent_factor, rows=None):
        # (rows: only the first rows of the node list, see renew_ghost_nodes)
        x = nl.position.all_values[:rows]
        R = support_radius(nl.H.all_values[:rows], nl.kernel_extent * extent_factor)
        (d,), rmax = self._planes_band((self.plane,), x, R)
        if rmax == 0.0:
            return np.empty(0, dtype=np.int64), {}
        if not np.isfinite(rmax):
            raise BoundaryError(
                f"ReflectingBoundary: node list {nl.name!r} has a node with singular H near the "
                "plane; its kernel support is unbounded")
        return _support.plane_controls(d, rmax), {}

    def _map_positions(self, s, xc):
        return self._mirror(xc)

    def _mirror(self, x):
        return self.plane.mirror(x)

    def _ghost_form(self):
        return ("mirror", (self.plane.point, self.plane.normal), self.operator)

    def _geometry_key(self):
        return _key_of(self.plane.point, self.plane.normal, self.operator)

    def _violations(self, x):
        return self.plane.behind(x)

    def _enforce_positions(self, x):
        return self._mirror(x)

    def __repr__(self):
        return (f"ReflectingBoundary(point={tuple(self.plane.point.tolist())}, "
                f"normal={tuple(self.plane.normal.tolist())})")
