r"""SPH interpolation kernels: the B-spline family and the Wendland C2/C4/C6 functions.

A kernel object is a small immutable description — ``dim``, ``kernel_extent`` (support
radius in units of h), ``kind`` (integer code of its shape function) and ``norm`` (volume
normalisation) — plus numpy methods that evaluate it. The compiled pair loops evaluate the
same analytic expressions through ``kernel_eval(kind, norm, eta, &w, &dw)`` from
``spheral/_kernels/_kernel_eval.pxd``; :func:`spheral._kernels._kernel_table.eval_kernel`
is the vectorised compiled form, tested against the methods here.

Conventions
-----------
With :math:`\eta = |\mathbf{x}|/h` and shape function :math:`f`,

.. math::

    w(\eta) = C_d\, f(\eta), \qquad W(\mathbf{x}, h) = \frac{w(|\mathbf{x}|/h)}{h^d},
    \qquad \int_{\mathbb{R}^d} W\, d^d x = 1 ,

so :math:`C_d` (``norm``) makes :math:`S_d \int_0^{\eta_{max}} C_d f(\eta)\,\eta^{d-1}
d\eta = 1` with :math:`S_1 = 2, S_2 = 2\pi, S_3 = 4\pi`. The B-spline normalisations
are those of Price (2012) [4]_. All constants below are exact rationals (times
:math:`1/\pi` in 2D and 3D), checked against quadrature in the tests.

* B-splines (:class:`NBSpline`, order 3/4/5 = cubic/quartic/quintic) use Schoenberg's [1]_
  centred B-spline :math:`M_{k}` with :math:`k` = order + 1, support
  :math:`\eta_{max} = k/2` (2, 5/2, 3), as Spheral's ``NBSplineKernel``
  (src/Kernel/NBSplineKernel.cc). Deliberate change: Spheral computes the extent with
  integer division, ``(order + 1)/2``, which cuts the quartic spline at 2 instead of its
  support 5/2; we use the full support.
* Wendland functions (:class:`WendlandC2`, :class:`WendlandC4`, :class:`WendlandC6`) have
  ``kernel_extent = 1``: h is the support radius, which is Spheral's convention
  (src/Kernel/WendlandC2KernelInline.hh, ...C4..., ...C6...: ``setKernelExtent(1.0)``).
  A Wendland kernel therefore reaches as many neighbours at ``n_per_h = 2 n`` as a cubic
  spline (extent 2) does at ``n``. In 1D the 1D Wendland functions
  :math:`\psi_{2,1}, \psi_{3,2}, \psi_{4,3}` are used, in 2D and 3D
  :math:`\psi_{3,1}, \psi_{4,2}, \psi_{5,3}`, with the constants of Dehnen & Aly (2012),
  table 1 [3]_ (Wendland's functions [2]_). Deliberate change: Spheral's C6 kernel uses
  the 3D polynomial in 1D and its 2D/3D constants (78/(14 pi), 1365/(128 pi)) are half
  the values that normalise it; ours integrate to one.

References
----------
.. [1] I. J. Schoenberg, "Contributions to the problem of approximation of equidistant
   data by analytic functions", Quart. Appl. Math. 4, 45-99 and 112-141 (1946); and
   "Cardinal interpolation and spline functions", J. Approx. Theory 2, 167-206 (1969).
.. [2] H. Wendland, "Piecewise polynomial, positive definite and compactly supported
   radial functions of minimal degree", Adv. Comput. Math. 4, 389-396 (1995).
.. [3] W. Dehnen and H. Aly, "Improving convergence in smoothed particle hydrodynamics
   simulations without pairing instability", MNRAS 425, 1068-1082 (2012), table 1.
.. [4] D. J. Price, "Smoothed particle hydrodynamics and magnetohydrodynamics",
   J. Comput. Phys. 231, 759-794 (2012), section 2.3 (B-spline normalisations).
"""

import math

import numpy as np

from .errors import ValidationError

__all__ = [
    "Kernel",
    "NBSpline",
    "CubicSpline",
    "WendlandC2",
    "WendlandC4",
    "WendlandC6",
    "KERNEL_NAMES",
    "by_name",
]

# Kind codes: must equal the KERNEL_* enum of spheral/_kernels/_kernel_eval.pxd.
_BSPLINE3, _BSPLINE4, _BSPLINE5 = 1, 2, 3
_WC2_1D, _WC2, _WC4_1D, _WC4, _WC6_1D, _WC6 = 4, 5, 6, 7, 8, 9


# -- shape functions f(eta) and f'(eta) -------------------------------------------------
# Same expressions, same order of operations as _kernel_eval.pxd.

def _bspline3(q):
    a = np.maximum(2.0 - q, 0.0)
    b = np.maximum(1.0 - q, 0.0)
    return (a * a * a - 4.0 * (b * b * b),
            -3.0 * (a * a) + 12.0 * (b * b))


def _bspline4(q):
    a = np.maximum(2.5 - q, 0.0)
    b = np.maximum(1.5 - q, 0.0)
    c = np.maximum(0.5 - q, 0.0)
    a2, b2, c2 = a * a, b * b, c * c
    return (a2 * a2 - 5.0 * (b2 * b2) + 10.0 * (c2 * c2),
            -4.0 * (a2 * a) + 20.0 * (b2 * b) - 40.0 * (c2 * c))


def _bspline5(q):
    a = np.maximum(3.0 - q, 0.0)
    b = np.maximum(2.0 - q, 0.0)
    c = np.maximum(1.0 - q, 0.0)
    a2, b2, c2 = a * a, b * b, c * c
    return (a2 * a2 * a - 6.0 * (b2 * b2 * b) + 15.0 * (c2 * c2 * c),
            -5.0 * (a2 * a2) + 30.0 * (b2 * b2) - 75.0 * (c2 * c2))


def _wc2_1d(q):
    t = np.maximum(1.0 - q, 0.0)
    q = np.minimum(q, 1.0)
    t2 = t * t
    return t2 * t * (1.0 + 3.0 * q), -12.0 * q * t2


def _wc2(q):
    t = np.maximum(1.0 - q, 0.0)
    q = np.minimum(q, 1.0)
    t2 = t * t
    return t2 * t2 * (1.0 + 4.0 * q), -20.0 * q * (t2 * t)


def _wc4_1d(q):
    t = np.maximum(1.0 - q, 0.0)
    q = np.minimum(q, 1.0)
    t2 = t * t
    t4 = t2 * t2
    return (t4 * t * (1.0 + q * (5.0 + 8.0 * q)),
            -14.0 * q * (1.0 + 4.0 * q) * t4)


def _wc4(q):
    t = np.maximum(1.0 - q, 0.0)
    q = np.minimum(q, 1.0)
    t2 = t * t
    t4 = t2 * t2
    return (t4 * t2 * (1.0 + q * (6.0 + (35.0 / 3.0) * q)),
            -(56.0 / 3.0) * q * (1.0 + 5.0 * q) * (t4 * t))


def _wc6_1d(q):
    t = np.maximum(1.0 - q, 0.0)
    q = np.minimum(q, 1.0)
    t2 = t * t
    t4 = t2 * t2
    return (t4 * t2 * t * (1.0 + q * (7.0 + q * (19.0 + 21.0 * q))),
            -6.0 * q * (3.0 + q * (18.0 + 35.0 * q)) * (t4 * t2))


def _wc6(q):
    t = np.maximum(1.0 - q, 0.0)
    q = np.minimum(q, 1.0)
    t2 = t * t
    t4 = t2 * t2
    return (t4 * t4 * (1.0 + q * (8.0 + q * (25.0 + 32.0 * q))),
            -22.0 * q * (1.0 + q * (7.0 + 16.0 * q)) * (t4 * t2 * t))


_SHAPES = {
    _BSPLINE3: _bspline3, _BSPLINE4: _bspline4, _BSPLINE5: _bspline5,
    _WC2_1D: _wc2_1d, _WC2: _wc2, _WC4_1D: _wc4_1d, _WC4: _wc4,
    _WC6_1D: _wc6_1d, _WC6: _wc6,
}

_PI = math.pi
# norm[kind][dim]: 1 / (S_d * integral_0^extent f(q) q^(d-1) dq), exact rationals
# (Price 2012 sec. 2.3 for the B-splines; Dehnen & Aly 2012 table 1 for Wendland).
_NORMS = {
    _BSPLINE3: {1: 1.0 / 6.0, 2: 5.0 / (14.0 * _PI), 3: 1.0 / (4.0 * _PI)},
    _BSPLINE4: {1: 1.0 / 24.0, 2: 96.0 / (1199.0 * _PI), 3: 1.0 / (20.0 * _PI)},
    _BSPLINE5: {1: 1.0 / 120.0, 2: 7.0 / (478.0 * _PI), 3: 1.0 / (120.0 * _PI)},
    _WC2_1D: {1: 5.0 / 4.0},
    _WC2: {2: 7.0 / _PI, 3: 21.0 / (2.0 * _PI)},
    _WC4_1D: {1: 3.0 / 2.0},
    _WC4: {2: 9.0 / _PI, 3: 495.0 / (32.0 * _PI)},
    _WC6_1D: {1: 55.0 / 32.0},
    _WC6: {2: 78.0 / (7.0 * _PI), 3: 1365.0 / (64.0 * _PI)},
}

# Neighbour shells of a uniform distribution with unit spacing: (radius, count) pairs.
# "round": Spheral's round-tensor shells at radius k holding 2, 2 pi k, 4 pi k^2 neighbours
# (src/Kernel/TableKernel.cc, sumKernelValues); "lattice": the exact shells of the
# integer lattice Z^dim, radius sqrt(m) holding r_dim(m) points.
_LATTICE_COUNTS = {}


def _lattice_counts(dim, m_max):
    """r_dim(m), the number of integer vectors with squared length m, for m <= m_max."""
    have = _LATTICE_COUNTS.get(dim)
    if have is None or len(have) <= m_max:
        m_max = max(m_max, 2 * (len(have) if have is not None else 64))
        k = np.arange(-math.isqrt(m_max), math.isqrt(m_max) + 1)
        sq = k * k
        total = sq
        for _ in range(dim - 1):
            total = np.add.outer(total, sq).ravel()
        have = np.bincount(total[total <= m_max], minlength=m_max + 1)
        _LATTICE_COUNTS[dim] = have
    return have


def _shells(dim, lattice, r_max):
    """Radii (in units of the spacing) and neighbour counts of the shells within r_max."""
    if lattice:
        m_max = max(int(math.ceil(r_max * r_max)), 1)
        counts = _lattice_counts(dim, m_max)[1:m_max + 1]
        m = np.flatnonzero(counts) + 1
        return np.sqrt(m.astype(np.float64)), counts[m - 1].astype(np.float64)
    k = np.arange(1, max(int(math.ceil(r_max)), 1) + 1, dtype=np.float64)
    if dim == 1:
        return k, np.full_like(k, 2.0)
    if dim == 2:
        return k, 2.0 * _PI * k
    return k, 4.0 * _PI * k * k


def _check_dim(dim, owner):
    if isinstance(dim, bool) or dim not in (1, 2, 3):
        raise ValidationError(f"{owner}: dim must be 1, 2 or 3, got {dim!r}")
    return int(dim)


class Kernel:
    r"""Base class of the analytic interpolation kernels.

    Subclasses set ``kind``, ``dim``, ``kernel_extent`` and ``norm``; every evaluation
    method is defined here in terms of them. Kernels are immutable and compare equal when
    their class and parameters agree.

    Attributes
    ----------
    dim : int
        Spatial dimension (1, 2 or 3).
    kernel_extent : float
        Support radius in units of h: ``w(eta) = 0`` for ``eta >= kernel_extent``.
    kind : int
        Code of the shape function, shared with ``_kernel_eval.pxd``.
    norm : float
        Volume normalisation :math:`C_d` so that :math:`\int W\,d^dx = 1`.
    name : str
        Registry name (see :func:`by_name`).

    Notes
    -----
    :math:`w(\eta) = C_d f(\eta)`, :math:`W(r, h) = w(r/h)/h^d` and
    :math:`\partial W/\partial r = w'(r/h)/h^{d+1}`.
    """

    __slots__ = ("_dim", "_kind", "_extent", "_norm", "_nperh_table")
    name = "kernel"

    def __init__(self, kind, dim, kernel_extent):
        self._dim = dim
        self._kind = kind
        self._extent = float(kernel_extent)
        self._norm = _NORMS[kind][dim]
        self._nperh_table = None

    # -- description ----------------------------------------------------------------
    @property
    def dim(self):
        return self._dim

    @property
    def kind(self):
        return self._kind

    @property
    def kernel_extent(self):
        return self._extent

    @property
    def norm(self):
        return self._norm

    def _params(self):
        return (self._dim,)

    def __repr__(self):
        return f"{type(self).__name__}(dim={self._dim})"

    def __eq__(self, other):
        return type(other) is type(self) and other._params() == self._params()

    def __hash__(self):
        return hash((type(self).__name__,) + self._params())

    def __reduce__(self):
        return (type(self), self._params())

    # -- evaluation -----------------------------------------------------------------
    def _eta(self, eta, what="eta"):
        eta = np.asarray(eta, dtype=np.float64)
        ok = np.isfinite(eta) & (eta >= 0.0)
        if not np.all(ok):
            raise ValidationError(
                f"{self!r}: {what} must be finite and >= 0, got values such as "
                f"{eta[~ok].ravel()[:3]}"
            )
        return eta

    def _h(self, h):
        h = np.asarray(h, dtype=np.float64)
        if not np.all(np.isfinite(h) & (h > 0.0)):
            raise ValidationError(f"{self!r}: h must be positive and finite, got {h!r}")
        return h

    def w_and_grad(self, eta):
        r"""Kernel value and radial derivative in one pass.

        Parameters
        ----------
        eta : array_like of float, any shape
            Normalised distances :math:`\eta = r/h \ge 0`.

        Returns
        -------
        w, dw : ndarray
            :math:`w(\eta) = C_d f(\eta)` and :math:`dw/d\eta`, shaped like ``eta``.

        Raises
        ------
        ValidationError
            If any ``eta`` is negative or not finite.
        """
        eta = self._eta(eta)
        f, df = _SHAPES[self._kind](eta)
        return self._norm * f, self._norm * df

    def w(self, eta, out=None):
        r"""Kernel value :math:`w(\eta) = C_d f(\eta)` for unit smoothing length.

        Parameters
        ----------
        eta : array_like of float, any shape
            Normalised distances :math:`\eta = r/h \ge 0`.
        out : ndarray, optional
            Float64 array shaped like ``eta`` to receive the result.

        Returns
        -------
        ndarray
            Shaped like ``eta``; zero for ``eta >= kernel_extent``.

        Raises
        ------
        ValidationError
            If any ``eta`` is negative or not finite.

        Examples
        --------
        >>> from spheral.kernels import CubicSpline
        >>> float(CubicSpline(dim=1).w(0.0))  # (2^3 - 4) / 6
        0.6666666666666666
        """
        eta = self._eta(eta)
        f, _ = _SHAPES[self._kind](eta)
        return np.multiply(self._norm, f, out=out)

    def grad_w(self, eta, out=None):
        r"""Radial derivative :math:`dw/d\eta = C_d f'(\eta)` for unit smoothing length.

        Parameters
        ----------
        eta : array_like of float, any shape
            Normalised distances :math:`\eta \ge 0`.
        out : ndarray, optional
            Float64 array shaped like ``eta`` to receive the result.

        Returns
        -------
        ndarray
            Shaped like ``eta``; non-positive, zero at ``eta = 0`` and beyond the extent.

        Raises
        ------
        ValidationError
            If any ``eta`` is negative or not finite.
        """
        eta = self._eta(eta)
        _, df = _SHAPES[self._kind](eta)
        return np.multiply(self._norm, df, out=out)

    def w_h(self, eta, h):
        r"""Physical kernel :math:`W = w(\eta)/h^d` at normalised distance ``eta``.

        Parameters
        ----------
        eta : array_like of float
            Normalised distances :math:`\eta \ge 0`.
        h : float or array_like of float
            Smoothing lengths (> 0), broadcast against ``eta``.

        Returns
        -------
        ndarray
            :math:`W` in units of 1/length^dim.

        Raises
        ------
        ValidationError
            If ``eta`` is negative or not finite, or ``h`` is not positive and finite.
        """
        h = self._h(h)
        return self.w(eta) / h ** self._dim

    def grad_w_h(self, eta, h):
        r"""Physical radial gradient :math:`\partial W/\partial r = w'(\eta)/h^{d+1}`.

        Parameters
        ----------
        eta : array_like of float
            Normalised distances :math:`\eta \ge 0`.
        h : float or array_like of float
            Smoothing lengths (> 0), broadcast against ``eta``.

        Returns
        -------
        ndarray
            :math:`\partial W/\partial r`; the vector gradient is this times
            :math:`\hat{\mathbf{r}}`.

        Raises
        ------
        ValidationError
            If ``eta`` is negative or not finite, or ``h`` is not positive and finite.
        """
        h = self._h(h)
        return self.grad_w(eta) / h ** (self._dim + 1)

    def __call__(self, r, h):
        r"""Physical kernel :math:`W(r, h) = w(r/h)/h^d` at distance ``r``.

        Parameters
        ----------
        r : array_like of float
            Distances (>= 0).
        h : float or array_like of float
            Smoothing lengths (> 0), broadcast against ``r``.

        Returns
        -------
        ndarray
            :math:`W(r, h)`.

        Raises
        ------
        ValidationError
            If ``r`` is negative or not finite, or ``h`` is not positive and finite.
        """
        h = self._h(h)
        r = self._eta(r, "r")
        return self.w(r / h) / h ** self._dim

    # -- equivalent neighbour sums (ideal-H iteration) -------------------------------
    def _sums(self, n, lattice):
        """Neighbour sum and its derivative d/dn at n_per_h values ``n`` (1D array)."""
        radii, counts = _shells(self._dim, lattice,
                                self._extent * float(np.max(n, initial=0.0)))
        eta = radii[None, :] / n[:, None]
        f, df = _SHAPES[self._kind](eta)
        s = self._norm * (f @ counts)
        ds = -self._norm * ((df * eta) @ counts) / n
        return s, ds

    def w_sum_from_n_per_h(self, n_per_h, lattice=False):
        r"""Kernel-weighted neighbour sum of a uniform distribution with ``n_per_h``.

        Spheral's relation (``TableKernel::equivalentWsum``, "round tensor" definition):
        a node whose neighbours sit ``n_per_h`` per smoothing length in every direction
        sees

        .. math::

            \Sigma(n) = \sum_{k \ge 1} c_d(k)\, w(k/n), \qquad
            c_1 = 2,\; c_2 = 2\pi k,\; c_3 = 4\pi k^2 ,

        shells at :math:`\eta = k/n` holding :math:`c_d(k)` neighbours, self excluded.
        With ``lattice=True`` the sum runs over the exact shells of the square (2D) or
        simple cubic (3D) lattice of spacing h/n instead,
        :math:`\Sigma(n) = \sum_{m \ge 1} r_d(m)\, w(\sqrt{m}/n)` with
        :math:`r_d(m)` the number of integer vectors of squared length m: the value
        :math:`\sum_{j \ne i} w(\eta_{ij})` a pair loop finds on that lattice. In 1D both
        are the exact lattice sum.

        Parameters
        ----------
        n_per_h : float or array_like of float
            Nodes per smoothing length (> 0).
        lattice : bool, optional
            Exact square/cubic lattice shells instead of Spheral's round shells
            (default False). The two differ by O(1/n_per_h) relative in 2D and 3D.

        Returns
        -------
        float or ndarray
            :math:`\Sigma`, shaped like ``n_per_h``: zero for
            ``n_per_h <= 1/kernel_extent``, strictly increasing above.

        Raises
        ------
        ValidationError
            If any ``n_per_h`` is not positive and finite.

        Notes
        -----
        Spheral tabulates :math:`\Sigma^{1/d}`; this returns the plain sum, the quantity a
        pair loop accumulates, which carries the same information. The inverse is
        :meth:`n_per_h_from_w_sum`.
        """
        n = np.asarray(n_per_h, dtype=np.float64)
        if not np.all(np.isfinite(n) & (n > 0.0)):
            raise ValidationError(
                f"{self!r}: n_per_h must be positive and finite, got {n_per_h!r}")
        s, _ = self._sums(n.ravel(), bool(lattice))
        s = s.reshape(n.shape)
        return float(s) if s.ndim == 0 else s

    def _table(self, need, lattice):
        """Strictly increasing (n, sum) table reaching at least ``need``."""
        if self._nperh_table is None:
            self._nperh_table = {}
        tab = self._nperh_table.get(lattice)
        if tab is None or tab[1][-1] < need:
            n_lo = 1.0 / self._extent
            # Sigma + w(0) ~ n**dim for a normalised kernel: start from that estimate.
            guess = 1.25 * (need + self._norm * _SHAPES[self._kind](0.0)[0]) ** (1.0 / self._dim)
            n_hi = max(n_lo + 8.0, n_lo + guess, 0.0 if tab is None else tab[0][-1])
            while True:
                n = np.linspace(n_lo, n_hi, 513)
                s, _ = self._sums(n, lattice)
                if s[-1] >= need:
                    break
                n_hi = 2.0 * n_hi
            tab = self._nperh_table[lattice] = (n, s)
        return tab

    def n_per_h_from_w_sum(self, w_sum, lattice=False):
        r"""Invert :meth:`w_sum_from_n_per_h`: nodes per h implied by a neighbour sum.

        Spheral's ``TableKernel::equivalentNodesPerSmoothingScale``, solved to round-off
        instead of interpolated in a table.

        Parameters
        ----------
        w_sum : float or array_like of float
            :math:`\sum_{j \ne i} w(\eta_{ij})` with unit h (>= 0): the plain, un-rooted
            sum over neighbours, self excluded.
        lattice : bool, optional
            Invert the exact-lattice relation instead of the round-shell one (default
            False); see :meth:`w_sum_from_n_per_h`.

        Returns
        -------
        float or ndarray
            ``n_per_h`` with ``w_sum_from_n_per_h(n_per_h) == w_sum``, shaped like
            ``w_sum``. A zero sum (no neighbour in reach) maps to ``1/kernel_extent``.

        Raises
        ------
        ValidationError
            If any ``w_sum`` is negative or not finite.

        Notes
        -----
        A monotone table gives a bracket and first guess; safeguarded Newton steps
        (bisection when a step leaves the bracket) then converge to round-off.
        """
        lattice = bool(lattice)
        s = np.asarray(w_sum, dtype=np.float64)
        if not np.all(np.isfinite(s) & (s >= 0.0)):
            raise ValidationError(f"{self!r}: w_sum must be finite and >= 0, got {w_sum!r}")
        target = s.ravel()
        n_tab, s_tab = self._table(float(np.max(target, initial=0.0)), lattice)
        i = np.clip(np.searchsorted(s_tab, target), 1, len(s_tab) - 1)
        lo, hi = n_tab[i - 1].copy(), n_tab[i].copy()
        x = np.interp(target, s_tab, n_tab)
        todo = np.flatnonzero(target > 0.0)
        for _ in range(200):
            if todo.size == 0:
                break
            xs = x[todo]
            f, df = self._sums(xs, lattice)
            r = f - target[todo]
            lo[todo] = np.where(r < 0.0, xs, lo[todo])
            hi[todo] = np.where(r > 0.0, xs, hi[todo])
            with np.errstate(divide="ignore", invalid="ignore"):
                step = xs - r / df
            inside = (step >= lo[todo]) & (step <= hi[todo])
            new = np.where(inside, step, 0.5 * (lo[todo] + hi[todo]))
            new = np.where(r == 0.0, xs, new)
            x[todo] = new
            done = (np.abs(new - xs) <= 1e-13 * new) | (r == 0.0)
            todo = todo[~done]
        x[target == 0.0] = 1.0 / self._extent
        x = x.reshape(s.shape)
        return float(x) if x.ndim == 0 else x


class NBSpline(Kernel):
    r"""Schoenberg B-spline kernel of the given order (3 cubic, 4 quartic, 5 quintic).

    Parameters
    ----------
    order : {3, 4, 5}
        Polynomial degree of the spline.
    dim : {1, 2, 3}
        Spatial dimension.

    Raises
    ------
    ValidationError
        If ``order`` or ``dim`` is not one of the allowed values.

    Notes
    -----
    With :math:`k` = order + 1, the shape function is :math:`(k-1)!\,M_k(\eta)`,

    .. math::

        f(\eta) = \sum_{i=0}^{k} (-1)^i \binom{k}{i}\, (k/2 - i - \eta)_+^{k-1},

    which for order 3 is :math:`(2-\eta)_+^3 - 4(1-\eta)_+^3` (extent 2), for order 4
    :math:`(5/2-\eta)_+^4 - 5(3/2-\eta)_+^4 + 10(1/2-\eta)_+^4` (extent 5/2) and for
    order 5 :math:`(3-\eta)_+^5 - 6(2-\eta)_+^5 + 15(1-\eta)_+^5` (extent 3). Norms
    (Price 2012, sec. 2.3): cubic 1/6, 5/(14 pi), 1/(4 pi); quartic 1/24,
    96/(1199 pi), 1/(20 pi); quintic 1/120, 7/(478 pi), 1/(120 pi) in 1, 2, 3D.
    Spheral: src/Kernel/NBSplineKernel.cc (which normalises numerically).

    References
    ----------
    I. J. Schoenberg, Quart. Appl. Math. 4, 45-99 (1946); J. Approx. Theory 2, 167-206
    (1969). D. J. Price, J. Comput. Phys. 231, 759-794 (2012).

    Examples
    --------
    >>> from spheral.kernels import NBSpline
    >>> W = NBSpline(5, dim=3)
    >>> W.kernel_extent
    3.0
    """

    __slots__ = ("_order",)
    _KIND = {3: _BSPLINE3, 4: _BSPLINE4, 5: _BSPLINE5}

    def __init__(self, order, dim):
        owner = f"NBSpline(order={order!r}, dim={dim!r})"
        if isinstance(order, bool) or order not in self._KIND:
            raise ValidationError(f"{owner}: order must be 3, 4 or 5, got {order!r}")
        dim = _check_dim(dim, owner)
        self._order = int(order)
        super().__init__(self._KIND[self._order], dim, 0.5 * (self._order + 1))

    @property
    def order(self):
        """Polynomial degree of the spline (3, 4 or 5)."""
        return self._order

    @property
    def name(self):
        return f"bspline{self._order}"

    def _params(self):
        return (self._order, self._dim)

    def __repr__(self):
        return f"NBSpline(order={self._order}, dim={self._dim})"

    def __eq__(self, other):
        return isinstance(other, NBSpline) and other._params() == self._params()

    def __hash__(self):
        return hash(("NBSpline",) + self._params())

    def __reduce__(self):
        return (NBSpline, self._params())


class CubicSpline(NBSpline):
    r"""The cubic B-spline kernel (``NBSpline(3, dim)``), support 2h.

    Parameters
    ----------
    dim : {1, 2, 3}
        Spatial dimension.

    Notes
    -----
    :math:`w = C_d[(2-\eta)_+^3 - 4(1-\eta)_+^3]`, :math:`C_d = 1/6,\ 5/(14\pi),\
    1/(4\pi)` (Monaghan & Lattanzio 1985, A&A 149, 135, rescaled to this form).
    Equal to ``NBSpline(3, dim)``.
    """

    __slots__ = ()

    def __init__(self, dim):
        super().__init__(3, dim)


class _Wendland(Kernel):
    __slots__ = ()
    _KINDS = None  # (1D kind, 2D/3D kind)
    _LABEL = None

    def __init__(self, dim):
        dim = _check_dim(dim, f"{type(self).__name__}(dim={dim!r})")
        super().__init__(self._KINDS[0] if dim == 1 else self._KINDS[1], dim, 1.0)

    @property
    def name(self):
        return self._LABEL


class WendlandC2(_Wendland):
    r"""Wendland C2 kernel, support h (``kernel_extent = 1``).

    Parameters
    ----------
    dim : {1, 2, 3}
        Spatial dimension.

    Notes
    -----
    1D: :math:`w = \tfrac{5}{4}(1-\eta)_+^3(1+3\eta)`; 2D/3D:
    :math:`w = C_d(1-\eta)_+^4(1+4\eta)`, :math:`C_2 = 7/\pi`, :math:`C_3 = 21/(2\pi)`
    (Wendland 1995; Dehnen & Aly 2012, table 1; Spheral
    src/Kernel/WendlandC2KernelInline.hh).
    """

    __slots__ = ()
    _KINDS = (_WC2_1D, _WC2)
    _LABEL = "wendland_c2"


class WendlandC4(_Wendland):
    r"""Wendland C4 kernel, support h (``kernel_extent = 1``).

    Parameters
    ----------
    dim : {1, 2, 3}
        Spatial dimension.

    Notes
    -----
    1D: :math:`w = \tfrac{3}{2}(1-\eta)_+^5(1+5\eta+8\eta^2)`; 2D/3D:
    :math:`w = C_d(1-\eta)_+^6(1+6\eta+\tfrac{35}{3}\eta^2)`, :math:`C_2 = 9/\pi`,
    :math:`C_3 = 495/(32\pi)` (Wendland 1995; Dehnen & Aly 2012, table 1; Spheral
    src/Kernel/WendlandC4KernelInline.hh).
    """

    __slots__ = ()
    _KINDS = (_WC4_1D, _WC4)
    _LABEL = "wendland_c4"


class WendlandC6(_Wendland):
    r"""Wendland C6 kernel, support h (``kernel_extent = 1``).

    Parameters
    ----------
    dim : {1, 2, 3}
        Spatial dimension.

    Notes
    -----
    1D: :math:`w = \tfrac{55}{32}(1-\eta)_+^7(1+7\eta+19\eta^2+21\eta^3)`; 2D/3D:
    :math:`w = C_d(1-\eta)_+^8(1+8\eta+25\eta^2+32\eta^3)`, :math:`C_2 = 78/(7\pi)`,
    :math:`C_3 = 1365/(64\pi)` (Wendland 1995; Dehnen & Aly 2012, table 1). Spheral's
    src/Kernel/WendlandC6KernelInline.hh uses the 3D polynomial in 1D and half these
    2D/3D constants; see the module notes.
    """

    __slots__ = ()
    _KINDS = (_WC6_1D, _WC6)
    _LABEL = "wendland_c6"


_BY_NAME = {
    "bspline3": lambda dim: NBSpline(3, dim),
    "cubic_spline": CubicSpline,
    "bspline4": lambda dim: NBSpline(4, dim),
    "bspline5": lambda dim: NBSpline(5, dim),
    "wendland_c2": WendlandC2,
    "wendland_c4": WendlandC4,
    "wendland_c6": WendlandC6,
}
#: Names accepted by :func:`by_name` (scene files and the command line use them).
KERNEL_NAMES = tuple(_BY_NAME)


def by_name(name, dim):
    """Build a kernel from its registry name.

    Parameters
    ----------
    name : str
        One of :data:`KERNEL_NAMES` (``"cubic_spline"``, ``"bspline3"``, ``"bspline4"``,
        ``"bspline5"``, ``"wendland_c2"``, ``"wendland_c4"``, ``"wendland_c6"``).
    dim : {1, 2, 3}
        Spatial dimension.

    Returns
    -------
    Kernel

    Raises
    ------
    ValidationError
        If the name is unknown or ``dim`` is invalid.

    Examples
    --------
    >>> from spheral import kernels
    >>> kernels.by_name("wendland_c4", 2)
    WendlandC4(dim=2)
    """
    try:
        make = _BY_NAME[name]
    except (KeyError, TypeError):
        raise ValidationError(
            f"kernel name must be one of {list(KERNEL_NAMES)}, got {name!r}"
        ) from None
    return make(dim)
