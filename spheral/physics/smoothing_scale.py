r"""Smoothing-scale evolution: the ideal-H iteration or the integrated H, as a package.

:class:`SmoothingScale` runs right after the hydro package that owns it (a
post-subpackage). It fills

* ``"delta H"``: :math:`\dot H_i = -H_i\,(\nabla\cdot\mathbf{v})_i/d` (isotropic
  integrated H, from the hydro package's ``"velocity gradient"``; Spheral's
  ``SPHSmoothingScale::evaluateDerivatives``);
* ``"mass zeroth moment"`` and ``"new H"`` (``method="ideal"``): Spheral's SPH ideal H.
  The zeroth moment of the node distribution seen by node i is the sum of kernel
  gradient magnitudes over its neighbours in its own smoothing scale,

  .. math::

      \psi_i = \sum_{j \ne i} f_{ij}\,|w'(\eta_{ij})|, \qquad \eta_{ij} = |H_i(x_i - x_j)|,

  (unit h; :math:`f_{ij} = 1` within a node list, :math:`m_j\rho_i/(m_i\rho_j)` across
  lists). The effective number of nodes per smoothing length :math:`n_i` is the
  :math:`n` at which a uniform distribution gives the same sum, Spheral's round-shell
  relation :math:`\psi(n) = \sum_{k\ge1} c_d(k)\,|w'(k/n)|` with
  :math:`c_1 = 2,\ c_2 = 2\pi k,\ c_3 = 4\pi k^2` (``TableKernel::sumKernelValues`` with
  ``kernelValueSPH`` = :math:`|W'|`); an isolated node counts as :math:`n_i = n_{target}/2`.
  With :math:`s = \mathrm{clip}(n_{target}/n_i, 1/4, 4)` and :math:`a = 0.4(1+s^2)` for
  :math:`s<1`, :math:`0.4(1+s^{-3})` otherwise, :math:`h_i \to (1 - a + a s)\,h_i`,
  bounded by ``h_min``/``h_max`` (Spheral's src/SmoothingScale/SPHSmoothingScale.cc,
  after Owen et al. 1998, ApJS 116, 155).

The rule relaxes h towards the local spacing (slope :math:`1 - 0.8p` at its fixed point
when :math:`n_i \propto h^p`). Where the moment rises very steeply with h -- a node whose
neighbours all sit near the edge of its kernel, such as the centre node of a planar blast
by its wall -- the slope is below -1, the update overshoots and h alternates between two
values from one replacement to the next. This is Spheral's rule, kept as it is.

The gradient moment (rather than :math:`\sum_j w`) is what Spheral uses: it weighs the
neighbours at the kernel's steep flanks, so h follows the local spacing more closely
through shocks. ``method="ideal"`` updates H with a :class:`~spheral.ReplaceState` (its
increment fallback uses ``"delta H"`` in predictor stages), ``"integrate"`` with an
:class:`~spheral.IncrementState`, ``"fixed"`` leaves H alone. :func:`iterate_ideal_h`
iterates the ideal H to convergence on the initial conditions.

Each evaluation is one compiled pair pass for the zeroth moment
(``spheral._kernels._sph.zeroth_moment_sum``) and one compiled pass per node list
(``spheral._kernels._smoothing.smoothing_nodes``) that inverts the moment table, applies
the update rule and the bounds and writes ``"new H"``, ``"mass zeroth moment"`` and
``"delta H"`` straight into the derivative fields; the flat moment buffer is kept between
calls (with one node list the pair pass sums into the ``"mass zeroth moment"`` field
itself). :func:`ideal_h` is the same rule in numpy, the reference the tests hold the
compiled pass to.
"""

import math

import numpy as np

from .. import threads as _threads
from .._kernels import _smoothing, _sph

from ..errors import PhysicsError, ValidationError
from ..field import Field
from ..field_names import HydroFieldNames as HFN
from ..field_names import KEY_SEPARATOR
from ..state.policies import IncrementState, ReplaceState
from .base import Physics

__all__ = ["SmoothingScale", "ideal_h", "iterate_ideal_h", "zeroth_moment",
           "moment_from_n_per_h", "pair_etas", "H_METHODS"]

H_METHODS = ("ideal", "integrate", "fixed")


def moment_from_n_per_h(kernel, n_per_h):
    r"""Zeroth moment :math:`\psi(n) = \sum_{k \ge 1} c_d(k)\,|w'(k/n)|` of a uniform distribution.

    Spheral's round-shell relation (``TableKernel::sumKernelValues``, which tabulates
    :math:`\psi^{1/d}`): shells at :math:`\eta = k/n` holding :math:`c_1 = 2`,
    :math:`c_2 = 2\pi k`, :math:`c_3 = 4\pi k^2` neighbours, self excluded. In 1D this is
    the exact lattice sum.

    Parameters
    ----------
    kernel : spheral.kernels.Kernel
    n_per_h : float or array_like of float
        Nodes per smoothing length (> 0).

    Returns
    -------
    float or ndarray
        Shaped like ``n_per_h``; zero for ``n_per_h <= 1/kernel_extent``.

    Raises
    ------
    ValidationError
        If any ``n_per_h`` is not positive and finite.
    """
    n = np.asarray(n_per_h, dtype=np.float64)
    if not np.all(np.isfinite(n) & (n > 0.0)):
        raise ValidationError(f"moment_from_n_per_h: n_per_h must be positive and finite, "
                              f"got {n_per_h!r}")
    flat = n.ravel()
    k_max = max(int(math.ceil(kernel.kernel_extent * float(np.max(flat, initial=0.0)))), 1)
    k = np.arange(1, k_max + 1, dtype=np.float64)
    counts = {1: np.full_like(k, 2.0), 2: 2.0 * np.pi * k, 3: 4.0 * np.pi * k * k}[kernel.dim]
    eta = k[None, :] / flat[:, None]
    g = np.abs(kernel.grad_w(eta))
    out = (g @ counts).reshape(n.shape)
    return float(out) if out.ndim == 0 else out


class _MomentTable:
    r"""Monotone table of the zeroth moment against n_per_h, and its inversion.

    The moment :math:`\psi(n)` (:func:`moment_from_n_per_h`) is tabulated on a grid
    uniform in :math:`n` from :math:`1/\eta_{max}` (where it vanishes) to
    ``n_max = max(2 need, 8)`` for the largest ``need`` asked so far, with ``_POINTS``
    points; points that do not raise :math:`\psi` above every point before them are left
    out, so ``s`` is strictly increasing and its inverse single-valued. :math:`n(\psi)` is
    the piecewise-linear interpolant through the table (``numpy.interp`` here, the same
    formula in the compiled node pass ``spheral._kernels._smoothing``), clamped to the
    table's end values outside it.

    Notes
    -----
    Error bound: linear interpolation of the inverse on a grid of spacing :math:`\Delta n`
    errs by at most :math:`\Delta n^2 \max|\psi''| / (8 \min\psi')` in :math:`n` over a
    table interval (the interpolation remainder of :math:`\psi` divided by its slope).
    With 8193 points on :math:`[1/\eta_{max}, 12]` (:math:`\Delta n \approx 1.4\times
    10^{-3}` for :math:`\eta_{max} = 1`), the measured error against the closed form is
    below :math:`4\times 10^{-6}` relative for :math:`n \ge 1.5/\eta_{max}` for every
    kernel of ``spheral.kernels`` in 1D/2D/3D (tests/physics/test_smoothing_scale.py checks
    :math:`10^{-5}`), far below the relaxation step of the ideal-H update. Closer to
    :math:`1/\eta_{max}` the moment rises from zero as a power of :math:`n - 1/\eta_{max}`
    (the kernel's order at its edge) and the inversion is ill-conditioned (:math:`2\times
    10^{-5}` at :math:`1.2/\eta_{max}`, order 1 at the start): a node whose moment says it
    has hardly a neighbour there is grown by the clipped ratio :math:`s = 4` anyway
    whenever :math:`n_{target} \ge 4 \cdot 1.5/\eta_{max}`.
    """

    _POINTS = 8193

    def __init__(self, kernel):
        self.kernel = kernel
        self.n_max = 0.0
        self.n = self.s = None

    def ensure(self, need):
        """Make the table reach at least ``2 * need`` nodes per h; returns ``(n, s)``."""
        if need > self.n_max:
            n_max = max(2.0 * need, 8.0)
            n = np.linspace(1.0 / self.kernel.kernel_extent, n_max, self._POINTS)
            s = moment_from_n_per_h(self.kernel, n)
            prior = np.maximum.accumulate(np.concatenate([[-np.inf], s[:-1]]))
            keep = s > prior                                # strictly above every earlier point
            self.n = np.ascontiguousarray(n[keep])
            self.s = np.ascontiguousarray(s[keep])
            self.n_max = n_max
            self._index()
        return self.n, self.s

    _BINS_PER_POINT = 4
    _LOG_RANGE = 1.0e-8     # moments below this fraction of the table's largest are bisected

    def _index(self):
        """Bracket index over bins of the moments' bit patterns, for the compiled inversion.

        Positive doubles compare like their IEEE bits read as int64, so bins of
        ``2**shift`` consecutive bit patterns from those of ``s[j0]`` are bins in
        (piecewise linear) log psi. ``index[b]`` is the ``j`` with ``s[j] <= e_b < s[j+1]``
        for the bin's lower edge ``e_b``; there are about ``_BINS_PER_POINT`` bins per table
        point. ``j0`` is the first point above ``_LOG_RANGE`` times the largest moment.
        """
        s = self.s
        m = s.shape[0]
        j0 = int(np.searchsorted(s, max(self._LOG_RANGE * s[-1], np.nextafter(0.0, 1.0))))
        j0 = min(max(j0, 0), m - 2)
        bits = s.view(np.int64)
        span = int(bits[-1] - bits[j0])
        shift = max(0, int(math.ceil(math.log2(max(span, 1) / (self._BINS_PER_POINT * m)))))
        nbins = (span >> shift) + 2
        edges = (bits[j0] + (np.arange(nbins, dtype=np.int64) << shift)).view(np.float64)
        j = np.searchsorted(s, edges, side="right") - 1
        self.index = np.ascontiguousarray(np.clip(j, j0, m - 2), dtype=np.int64)
        self.j0, self.shift = j0, shift
        # interval slopes as numpy.interp computes them
        self.slope = np.ascontiguousarray(np.diff(self.n) / np.diff(s))

    def compiled(self, need):
        """``(n, s, slope, index, j0, shift)``: the table, its interval slopes and its
        bracket index, as the compiled node pass takes them."""
        self.ensure(need)
        return self.n, self.s, self.slope, self.index, self.j0, self.shift

    def n_per_h(self, moment, need):
        """n_per_h implied by ``moment`` (array), for targets up to ``need`` (numpy)."""
        n, s = self.ensure(need)
        return np.interp(moment, s, n)


def ideal_h(H, moment, n_per_h, h_min, h_max, table, relaxation=1.0):
    r"""The ideal H for each node (see the module docstring for the update rule).

    The rule in numpy: :class:`SmoothingScale` and :func:`iterate_ideal_h` run it compiled
    (``spheral._kernels._smoothing.smoothing_nodes``), which the tests hold to this function
    to 1e-12 relative.

    Parameters
    ----------
    H : ndarray, shape (n, dim, dim)
        Current H tensors.
    moment : ndarray, shape (n,)
        Zeroth moments :math:`\psi_i` (see :func:`zeroth_moment`).
    n_per_h, h_min, h_max : float
        Target nodes per smoothing length and bounds on h.
    table : object
        The kernel's moment inversion (``table.n_per_h(moment, need)``).
    relaxation : float, optional
        The fraction :math:`r \in (0, 1]` of the rule's change of h taken (default 1,
        Spheral's rule): :math:`h_1 = (1 + r a (s - 1)) h_0`.

    Returns
    -------
    ndarray, shape (n, dim, dim)
    """
    dim = H.shape[1]
    moment = np.asarray(moment, dtype=np.float64)
    n_now = np.where(moment > 0.0, table.n_per_h(moment, 4.0 * n_per_h), 0.5 * n_per_h)
    s = np.clip(n_per_h / np.maximum(n_now, 1.0e-30), 0.25, 4.0)
    a = relaxation * np.where(s < 1.0, 0.4 * (1.0 + s * s), 0.4 * (1.0 + 1.0 / (s * s * s)))
    h0 = dim / np.trace(H, axis1=1, axis2=2)
    h1 = np.clip((1.0 - a + a * s) * h0, h_min, h_max)
    return H * (h0 / h1)[:, None, None]


def pair_etas(x, H, pi, pj):
    r"""Normalised pair distances :math:`|H_i x_{ij}|` and :math:`|H_j x_{ij}|`.

    Parameters
    ----------
    x : ndarray, shape (n, dim)
        Positions.
    H : ndarray, shape (n, dim, dim)
        Symmetric H tensors.
    pi, pj : ndarray of int, shape (npairs,)
        The pairs.

    Returns
    -------
    eta_i, eta_j : ndarray, shape (npairs,)

    Notes
    -----
    When every H is a multiple of the identity (to 1e-12 relative, the usual SPH case)
    :math:`|H_i x_{ij}| = |x_{ij}| H_{i,00}`, which avoids gathering a tensor per pair.
    """
    n, dim = x.shape
    r = x[pi] - x[pj]
    if dim == 1:
        d = np.abs(r[:, 0])
        h = H[:, 0, 0]
        return d * h[pi], d * h[pj]
    diag = np.einsum("kaa->ka", H)
    scale = np.abs(diag[:, :1])
    off = H - diag[:, :, None] * np.eye(dim)[None]
    if (np.all(np.abs(off).reshape(n, -1) <= 1e-12 * scale)
            and np.all(np.abs(diag - diag[:, :1]) <= 1e-12 * scale)):
        d = np.sqrt(np.einsum("ka,ka->k", r, r))
        h = diag[:, 0]
        return d * h[pi], d * h[pj]
    eta_i = np.sqrt(np.sum(np.einsum("kab,kb->ka", H[pi], r) ** 2, axis=1))
    eta_j = np.sqrt(np.sum(np.einsum("kab,kb->ka", H[pj], r) ** 2, axis=1))
    return eta_i, eta_j


def zeroth_moment(db, kernel, cm=None, out=None, layout=None):
    r"""Zeroth moments :math:`\psi_i = \sum_{j\ne i} f_{ij}|w'(\eta_{ij})|` of the fluid nodes.

    Parameters
    ----------
    db : DataBase
        Positions, H, masses and densities are read from its fluid node lists (internal
        and ghost nodes, as they are).
    kernel : spheral.kernels.Kernel
    cm : ConnectivityMap, optional
        Neighbour pairs (default ``db.connectivity_map``).
    out : ndarray of float64, shape (n_total,), optional
        Buffer for the result (overwritten); a new array if omitted or of the wrong size.
    layout : spheral.physics.hydro._layout.Layout, optional
        The flat numbering to use (built from ``db`` and ``cm`` if omitted).

    Returns
    -------
    layout : spheral.physics.hydro._layout.Layout
        The flat numbering of the result.
    moment : ndarray, shape (n_total,)
        Per flat node; meaningful for internal nodes.

    Notes
    -----
    :math:`f_{ij} = 1` for pairs within a node list and :math:`m_j\rho_i/(m_i\rho_j)`
    (its inverse for node j) across lists, Spheral's weighting. One compiled pair pass
    (``spheral._kernels._sph.zeroth_moment_sum``).
    """
    from .hydro._layout import Layout

    cm = db.connectivity_map if cm is None else cm
    lay = Layout(db, cm) if layout is None else layout
    pi, pj = lay.pairs()
    n = lay.n_total
    dim = db.dim
    if out is None or out.shape != (n,):
        out = np.empty(n)
    # the pair pass zeroes the moments itself (zero=True)
    _sph.zeroth_moment_sum(
        pi, pj, dim, kernel.kind, kernel.norm,
        np.ascontiguousarray(lay.gather(HFN.position)),
        np.ascontiguousarray(lay.gather(HFN.H)).reshape(n, dim * dim),
        np.ascontiguousarray(lay.gather(HFN.mass)),
        np.ascontiguousarray(lay.gather(HFN.mass_density)),
        lay.list_id, out, zero=True, **lay.schedule())
    return lay, out


_NO_ROWS = {}
_NO_INDEX = np.zeros(0, dtype=np.int64)


def _no_rows(shape):
    """A shared empty float64 array of ``shape`` (first axis 0): an output the node pass skips."""
    a = _NO_ROWS.get(shape)
    if a is None:
        a = _NO_ROWS[shape] = np.zeros(shape)
    return a


def _flat_tensors(values):
    """(n, dim*dim) view of a field's (n, dim, dim) values; the compiled pass writes into it,
    so a layout that would need a copy is an error rather than a silent copy."""
    n, d = values.shape[0], values.shape[1]
    flat = values.view()
    flat.shape = (n, d * d)    # raises AttributeError instead of copying
    return flat


def _node_pass(label, nl, start, H, grad, moment, table, dH, H_new, moment_out,
               measure_change=True, relaxation=1.0):
    """Run the compiled smoothing-scale node pass over one node list; returns max h change
    (0 unless ``measure_change``)."""
    if moment is None:
        tn = ts = slope = moment = _no_rows((0,))
        index, j0, shift = _NO_INDEX, 0, 0
    else:
        tn, ts, slope, index, j0, shift = table.compiled(4.0 * nl.n_per_h)
    bad, change = _smoothing.smoothing_nodes(start, nl.n_internal, nl.dim, H, grad, moment,
                                             tn, ts, slope, index, j0, shift, float(nl.n_per_h),
                                             float(nl.h_min), float(nl.h_max), dH, H_new,
                                             moment_out, measure_change, float(relaxation),
                                             _threads.get_num_threads())
    if bad >= 0:
        tr = float(np.trace(H[bad].reshape(nl.dim, nl.dim)))
        psi = float(moment[start + bad]) if moment.shape[0] else float("nan")
        raise PhysicsError(
            f"{label}: node {bad} of node list {nl.name!r} has H trace {tr!r}, zeroth moment "
            f"{psi!r} or velocity gradient that gives no finite smoothing scale; H must be "
            "positive definite and positions finite")
    return change


class SmoothingScale(Physics):
    r"""Smoothing-scale (H) update package.

    Parameters
    ----------
    kernel : spheral.kernels.Kernel
        The interpolation kernel of the hydro package (for the n_per_h relation).
    method : {"ideal", "integrate", "fixed"}, optional
        How H evolves (default "ideal").
    relaxation : float, optional
        With "ideal": the fraction :math:`r \in (0, 1]` of the rule's change of h each
        replacement takes, :math:`h \to (1 + r a (s - 1)) h` (default 1, Spheral's rule).
        The rule's slope at its fixed point is :math:`1 - 0.8p` for :math:`n \propto h^p`,
        so where :math:`p > 2.5` it overshoots into a two-cycle; relaxed it is
        :math:`1 - 0.8rp`, which holds up to :math:`p = 2.5/r`. The start-up iteration
        (:func:`iterate_ideal_h`) takes the full rule: it has the same fixed point.

    Raises
    ------
    ValidationError
        If ``method`` is not one of the allowed values, or ``relaxation`` not in (0, 1].

    Notes
    -----
    See the module docstring for the equations. The zeroth moment is accumulated over
    the connectivity pairs by this package itself, as Spheral's SPHSmoothingScale does.
    """

    # moments over the pairs within kernel reach: runs on a divided problem
    local_physics = True
    requires_connectivity = True

    def __init__(self, kernel, method="ideal", relaxation=1.0):
        super().__init__()
        if method not in H_METHODS:
            raise ValidationError(
                f"SmoothingScale: parameter 'method' must be one of {list(H_METHODS)}, got {method!r}")
        try:
            relaxation = float(relaxation)
        except (TypeError, ValueError):
            relaxation = math.nan
        if not 0.0 < relaxation <= 1.0:
            raise ValidationError(
                f"SmoothingScale: parameter 'relaxation' must be in (0, 1], got {relaxation!r}")
        self.kernel = kernel
        self.method = method
        self.relaxation = relaxation
        self._table = _MomentTable(kernel)
        self._dH = {}
        self._newH = {}
        self._moment = {}
        self._moment_buffer = None     # flat zeroth moments, reused across calls
        self._fused = None             # (layout, moments) its hydro package's pass filled
        self._fused_buffer = None

    def label(self):
        return f"SmoothingScale({self.method})"

    def _field(self, store, name, nl, shape=None):
        f = store.get(nl.name)
        if f is None or f.node_list is not nl:
            f = Field(name, nl, (nl.dim, nl.dim) if shape is None else shape)
            # the node pass writes every internal row of the package's derivatives and
            # evaluate_derivatives zeroes the ghost rows, so StateDerivatives.zero leaves
            # them to be zeroed on demand (Field.zero_on_demand) instead of filling them
            f.zero_on_demand = True
            store[nl.name] = f
        return f

    @staticmethod
    def _claim(field):
        """Internal rows of a derivative the node pass writes in full; ghost rows zeroed."""
        a = field.overwrite()
        ni = field.node_list.n_internal
        if a.shape[0] > ni:
            a[ni:] = 0.0
        return a[:ni]

    def register_state(self, db, state):
        # one policy object for every step (the State is new each step; the policy and
        # the update order it gets need not be)
        policy = self.__dict__.get("_H_policy")
        if policy is None or policy[0] != self.method:
            made = (ReplaceState() if self.method == "ideal"
                    else IncrementState() if self.method == "integrate" else None)
            policy = self.__dict__["_H_policy"] = (self.method, made)
        for nl in db.fluid_node_lists:
            state.enroll(nl.H, policy[1])

    def register_derivatives(self, db, derivs):
        if self.method == "fixed":
            return
        for nl in db.fluid_node_lists:
            derivs.enroll(self._field(self._dH, HFN.delta_H, nl))
            if self.method == "ideal":
                derivs.enroll(self._field(self._newH, HFN.new_H, nl))
                derivs.enroll(self._field(self._moment, HFN.mass_zeroth_moment, nl, ()))

    def _layout(self, db):
        """The flat numbering for ``db.connectivity_map``, rebuilt when the map or sizes change."""
        from .hydro._layout import layout_of

        return layout_of(db, db.connectivity_map)

    def fused_moment_buffer(self, lay, kernel):
        """The buffer a hydro package's density pass may fill with this package's zeroth
        moments, for the layout ``lay`` and the package's ``kernel``, or None when it may
        not (another method, several node lists, whose moments carry cross-list weights,
        or another kernel).

        The contract: the hydro package owns this package (as its post-subpackage) and
        fills the buffer in the same derivative evaluation, from the positions and H this
        package's :meth:`evaluate_derivatives` then reads, with the kernel values of
        ``zeroth_moment_sum`` (``spheral._kernels._sph.density_sum(moment=...)``). The
        next :meth:`evaluate_derivatives` on that layout takes the moments from it instead
        of its own pair pass, once; any other evaluation runs its own pass.
        """
        self._fused = None
        if (self.method != "ideal" or not lay.single or kernel.kind != self.kernel.kind
                or kernel.norm != self.kernel.norm):
            return None
        n = lay.n_total
        buf = self._fused_buffer
        if buf is None or buf.shape != (n,):
            buf = self._fused_buffer = np.empty(n)
        self._fused = (lay, buf)
        return buf

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        if self.method == "fixed":
            return
        ideal = self.method == "ideal"
        lay = self._layout(db)
        direct = None
        fused, self._fused = self._fused, None
        if ideal and fused is not None and fused[0] is lay:
            # the hydro's density pass summed them: into the field, as the own pass would
            moment = fused[1]
            f = self._moment.get(lay.lists[0].name)
            if f is not None and f.node_list is lay.lists[0]:
                direct = f.overwrite()
                direct[...] = moment
                moment = direct
        elif ideal:
            if lay.single:
                f = self._moment.get(lay.lists[0].name)
                if f is not None and f.node_list is lay.lists[0]:
                    # one node list: the pair pass sums straight into the derivative field
                    # (flat numbering = the field's rows), no buffer and no copy
                    direct = f.overwrite()
            buf = self._moment_buffer if direct is None else direct
            _, moment = zeroth_moment(db, self.kernel, lay.cm, out=buf, layout=lay)
            if moment is not direct:
                direct = None
                self._moment_buffer = moment
        else:
            moment = None
        for k, nl, s, ni in lay.segments():
            try:
                grad = derivs[HFN.velocity_gradient + KEY_SEPARATOR + nl.name].values
            except KeyError:
                raise PhysicsError(
                    f"{self.label()}: node list {nl.name!r} has no 'velocity gradient' "
                    "derivative; SmoothingScale must run after a hydro package that fills it "
                    "(use it as the hydro's post-subpackage)") from None
            if ideal:
                H_new = _flat_tensors(self._claim(self._newH[nl.name]))
                if direct is None:
                    moment_out = self._claim(self._moment[nl.name])
                else:
                    moment_out = _no_rows((0,))      # the moments are the field already
            else:
                H_new, moment_out = _no_rows((0, nl.dim * nl.dim)), _no_rows((0,))
            _node_pass(self.label(), nl, s, _flat_tensors(nl.H.values), _flat_tensors(grad),
                       moment, self._table, _flat_tensors(self._claim(self._dH[nl.name])),
                       H_new, moment_out, measure_change=False, relaxation=self.relaxation)
            if direct is not None:
                direct[ni:] = 0.0                    # ghost rows: the pair sums' leftovers

    def dt(self, db, state, derivs, t):
        return -1.0, f"{self.label()}: no time-step vote"


def iterate_ideal_h(db, kernel, boundaries=(), max_iterations=100, tol=1.0e-6):
    """Iterate H to the ideal H of the initial node distribution (a start-up step).

    Each iteration refreshes ghost nodes through ``boundaries`` (``set_ghost_nodes`` /
    ``apply_ghost_boundaries`` of each, when they provide them), rebuilds the
    connectivity, computes the zeroth moments (:func:`zeroth_moment`) and replaces H, in
    place, by the ideal H (:func:`ideal_h`'s rule, in the compiled node pass), until the
    largest relative change of h is below ``tol``.

    Parameters
    ----------
    db : DataBase
    kernel : spheral.kernels.Kernel
    boundaries : sequence of Boundary, optional
    max_iterations : int, optional
    tol : float, optional

    Returns
    -------
    int
        Number of iterations done.
    """
    from ..boundaries._plan import refresh_ghosts

    table = _MomentTable(kernel)
    moment = None
    label = "iterate_ideal_h"
    for it in range(1, int(max_iterations) + 1):
        refresh_ghosts(db, boundaries)
        cm = db.update_connectivity_map()
        lay, moment = zeroth_moment(db, kernel, cm, out=moment)
        change = 0.0
        for k, nl, s, ni in lay.segments():
            if not ni:
                continue
            H = _flat_tensors(nl.H.values)
            change = max(change, _node_pass(label, nl, s, H, _no_rows((0, nl.dim * nl.dim)),
                                            moment, table, _no_rows((0, nl.dim * nl.dim)), H,
                                            _no_rows((0,))))
        if change < tol:
            break
    refresh_ghosts(db, boundaries)
    db.update_connectivity_map()
    return it
