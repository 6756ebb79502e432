"""A plane of the planar boundaries: its signed distances, the band of the nodes whose
support crosses it, the nodes behind it and mirror images, each from one compiled pass
(``spheral._kernels._support``) for a plane along an axis, where that pass gives numpy's
values bit for bit, and from numpy's product otherwise."""

import numpy as np

from .._kernels import _support
from ..errors import BoundaryError

__all__ = []


class _Plane:
    """A plane through ``point`` with unit ``normal``; signed distance positive along it."""

    __slots__ = ("point", "normal", "_aligned")

    def __init__(self, point, normal, owner):
        p = np.asarray(point, dtype=np.float64).reshape(-1)
        n = np.asarray(normal, dtype=np.float64).reshape(-1)
        if p.shape != n.shape or p.size not in (1, 2, 3):
            raise BoundaryError(
                f"{owner}: point {tuple(p.tolist())} and normal {tuple(n.tolist())} must both have 1, 2 or 3 "
                "components (one per dimension)")
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
            raise BoundaryError(f"{owner}: point {tuple(p.tolist())} and normal {tuple(n.tolist())} "
                                "must be finite")
        norm = float(np.sqrt(n @ n))
        if norm == 0.0:
            raise BoundaryError(f"{owner}: normal must be non-zero, got {tuple(n.tolist())}")
        self.point = p
        self.normal = n / norm

    @property
    def dim(self):
        return self.point.size

    @property
    def aligned(self):
        """True when the normal is along one axis: the compiled plane passes
        (``spheral._kernels._support``) then give numpy's values bit for bit, so the planar
        boundaries take them (for other planes numpy's product may round otherwise)."""
        a = getattr(self, "_aligned", None)
        if a is None:
            a = self._aligned = int(np.count_nonzero(self.normal)) == 1
        return a

    def signed_distance(self, x):
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or not self.aligned:
            return (x - self.point) @ self.normal
        return _support.plane_distances(np.ascontiguousarray(x), self.point, self.normal)

    def band(self, x, R):
        """``(d, width)``: the signed distances of the rows of ``x`` and the largest of the
        support radii ``R`` of the rows whose support crosses the plane (``|d| < R``; 0.0
        when none does)."""
        if self.aligned:
            d = np.empty(x.shape[0])
            return d, _support.plane_band(x, R, self.point, self.normal, d)
        d = self.signed_distance(x)
        touching = np.abs(d) < R
        return d, (float(R[touching].max()) if touching.any() else 0.0)

    def behind(self, x):
        """The rows of ``x`` on the far side of the plane (signed distance < 0)."""
        if not self.aligned:
            return (self.signed_distance(x) < 0.0).nonzero()[0]
        return _support.plane_behind(np.ascontiguousarray(x, dtype=np.float64), self.point,
                                     self.normal)

    def mirror(self, x):
        """The mirror images of the rows of ``x``, ``x - 2 d n``."""
        if not self.aligned:
            return x - 2.0 * self.signed_distance(x)[:, None] * self.normal
        return _support.plane_mirror(np.ascontiguousarray(x, dtype=np.float64), self.point,
                                     self.normal)
