r"""HeatConduction: thermal conduction of the specific thermal energy, a stiff package.

.. math::

    \rho c_v \frac{\partial T}{\partial t} = \nabla\cdot(\kappa\nabla T),\qquad
    T = \varepsilon / c_v,\qquad \kappa = \kappa_0 (T/T_0)^n,

discretised pair by pair in the form of Brookshaw (1985) with the harmonic mean of the
two conductivities (Cleary & Monaghan 1999),

.. math::

    \dot\varepsilon_i = \sum_j \frac{m_j}{\rho_i\rho_j}
        \frac{4\kappa_i\kappa_j}{\kappa_i+\kappa_j}(T_i - T_j)
        \frac{\mathbf{r}_{ij}\cdot\nabla_i \bar W_{ij}}{r_{ij}^2},

:math:`\bar W` the mean of the kernel with each node's own H. Each pair moves heat from the
hotter node to the colder one and conserves :math:`\sum_i m_i\varepsilon_i` exactly
(spheral._kernels._sph_conduction, mode 1). The rate is registered as ``"delta specific
thermal energy heat conduction"``: a hydro package's energy policy adds it to its own;
alone, the package integrates the energy with a plain increment. P. Brookshaw, Proc.
Astron. Soc. Aust. 6, 207 (1985); P. W. Cleary and J. J. Monaghan, J. Comput. Phys. 148,
227 (1999).
"""

import math

import numpy as np

from .._kernels import _sph
from ..errors import PhysicsError, ValidationError
from ..field import Field
from ..field_names import HydroFieldNames as HFN
from ..field_names import KEY_SEPARATOR
from ..state.policies import IncrementState
from .base import Physics
from .hydro._layout import layout_of

__all__ = ["HeatConduction", "DELTA_EPS_HEAT_CONDUCTION"]

#: the energy rate this package registers, per node list
DELTA_EPS_HEAT_CONDUCTION = HFN.delta_specific_thermal_energy + " heat conduction"


def _positive(name, value, zero_ok=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"HeatConduction: parameter {name!r} must be a number, got "
                              f"{value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not zero_ok):
        rel = ">= 0" if zero_ok else "> 0"
        raise ValidationError(f"HeatConduction: parameter {name!r} must be finite and {rel}, "
                              f"got {value!r}")
    return v


class HeatConduction(Physics):
    r"""Thermal conduction on every fluid node list (see the module docstring).

    Parameters
    ----------
    db : DataBase
        The node lists; every :class:`~spheral.FluidNodeList` conducts.
    kernel : spheral.kernels.Kernel
        Interpolation kernel of the pair sums.
    conductivity : float, optional
        :math:`\kappa_0 > 0` (default 1).
    exponent : float, optional
        :math:`n` of :math:`\kappa = \kappa_0 (T/T_0)^n` (default 0: constant; 2.5 is
        Spitzer's plasma conductivity). :math:`T \le 0` has zero conductivity for
        :math:`n > 0`.
    temperature_scale : float, optional
        :math:`T_0 > 0` (default 1).
    specific_heat : float, optional
        :math:`c_v > 0`, :math:`T = \varepsilon / c_v` (default 1).
    cfl : float, optional
        Factor of the explicit diffusion limit :math:`C \min_i h_i^2 \rho_i c_v /
        \kappa_i` (default 0.25).
    accuracy : float, optional
        Factor of the implicit vote :math:`a \max_i|\varepsilon_i| / \max_i
        |\dot\varepsilon_i|`: an implicit step changes no energy by more than about
        :math:`a` of the largest (default 0.05).

    Notes
    -----
    With a hydro package, put this package after it in the package list: the hydro's
    energy policy then adds the conduction rate to its own. Alone (static nodes), it
    enrols the specific thermal energy with an increment of its rate. The explicit vote
    is the diffusion limit; :meth:`dt_implicit` an accuracy bound; :meth:`max_residual`
    the largest relative change of the energy between two iterates.

    Examples
    --------
    >>> cond = sph.HeatConduction(db, sph.kernels.WendlandC4(dim=1), conductivity=0.1)  # doctest: +SKIP
    >>> integ = sph.integrators.BackwardEuler(db, [cond])                           # doctest: +SKIP
    """

    # pairs within kernel reach: runs on a divided problem
    local_physics = True
    requires_connectivity = True

    def __init__(self, db, kernel, conductivity=1.0, exponent=0.0, temperature_scale=1.0,
                 specific_heat=1.0, cfl=0.25, accuracy=0.05):
        super().__init__()
        for attr in ("kind", "norm", "kernel_extent", "dim"):
            if not hasattr(kernel, attr):
                raise ValidationError("HeatConduction: parameter 'kernel' must be a "
                                      f"spheral.kernels kernel, got {kernel!r}")
        if not db.fluid_node_lists:
            raise ValidationError("HeatConduction: the DataBase has no FluidNodeList")
        if db.dim is not None and kernel.dim != db.dim:
            raise ValidationError(f"HeatConduction: kernel dimension {kernel.dim} differs "
                                  f"from the DataBase's {db.dim}")
        self.db = db
        self.kernel = kernel
        self.conductivity = _positive("conductivity", conductivity)
        try:
            self.exponent = float(exponent)
        except (TypeError, ValueError):
            raise ValidationError("HeatConduction: parameter 'exponent' must be a number, "
                                  f"got {exponent!r}") from None
        if not math.isfinite(self.exponent):
            raise ValidationError(f"HeatConduction: parameter 'exponent' must be finite, "
                                  f"got {exponent!r}")
        self.temperature_scale = _positive("temperature_scale", temperature_scale)
        self.specific_heat = _positive("specific_heat", specific_heat)
        self.cfl = _positive("cfl", cfl)
        self.accuracy = _positive("accuracy", accuracy)
        self._rates = {}
        self._own_policy = set()      # node lists whose energy this package integrates
        self._last = None             # (max |eps|, max |rate|) of the last evaluation

    def label(self):
        return "HeatConduction"

    # -- registration ------------------------------------------------------------------
    def _rate(self, nl):
        f = self._rates.get(nl.name)
        if f is None or f.node_list is not nl:
            f = self._rates[nl.name] = Field(DELTA_EPS_HEAT_CONDUCTION, nl)
        return f

    def register_state(self, db, state):
        self._own_policy.clear()
        for nl in db.fluid_node_lists:
            # the pair sums read the ghosts' mass and density: in the State, the
            # boundaries refresh them (static nodes keep them as they are)
            for f in (nl.mass, nl.mass_density):
                if state.key(f) not in state:
                    state.enroll(f)
            key = HFN.specific_thermal_energy + KEY_SEPARATOR + nl.name
            if state.policy(key) is None:
                state.enroll(nl.specific_thermal_energy, IncrementState(wildcard_derivs=True))
                self._own_policy.add(nl.name)
            elif key not in state:
                state.enroll(nl.specific_thermal_energy)

    def register_derivatives(self, db, derivs):
        for nl in db.fluid_node_lists:
            derivs.enroll(self._rate(nl))

    def _check_policies(self, state):
        # a hydro package enrolled after this one would leave two energy policies
        for name in self._own_policy:
            if state.policy(HFN.specific_thermal_energy + KEY_SEPARATOR + "*") is not None:
                raise PhysicsError(
                    f"HeatConduction: node list {name!r} has two energy policies, this "
                    "package's increment and another package's (the hydro's compatible "
                    "energy); put HeatConduction after the hydro package in the package list")

    # -- physics -------------------------------------------------------------------------
    def _kappa(self, T):
        k = self.conductivity
        if self.exponent == 0.0:
            return np.full_like(T, k)
        return k * np.power(np.maximum(T, 0.0) / self.temperature_scale, self.exponent)

    def _flat(self, db, state):
        """The flat arrays of the pair pass over the fluid nodes (internal and ghost):
        ``(layout, x, H, m, rho, eps, T, energy keys)``."""
        cm = db.connectivity_map
        if cm is None:
            raise PhysicsError("HeatConduction needs db.connectivity_map; build it with "
                               "db.update_connectivity_map() (integrators do this)")
        lay = layout_of(db, cm)
        n, D = lay.n_total, db.dim
        x = np.ascontiguousarray(lay.gather(HFN.position))
        H = np.ascontiguousarray(lay.gather(HFN.H)).reshape(n, D * D)
        m = np.ascontiguousarray(lay.gather(HFN.mass))
        rho = np.ascontiguousarray(lay.gather(HFN.mass_density))
        keys = [HFN.specific_thermal_energy + KEY_SEPARATOR + nl.name for nl in lay.lists]
        eps = lay.gather_fields([state[k] for k in keys])
        T = np.ascontiguousarray(eps / self.specific_heat)
        return lay, x, H, m, rho, eps, T, keys

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        if self._own_policy:
            self._check_policies(state)
        lay, x, H, m, rho, eps, T, _ = self._flat(db, state)
        pi, pj = lay.pairs()
        n, D = lay.n_total, db.dim
        kappa = self._kappa(T)
        out = np.empty(n)
        _sph.heat_conduction(pi, pj, D, self.kernel.kind, self.kernel.norm, x, H, m, rho,
                             kappa, T, out, **lay.schedule())
        rates = [derivs[DELTA_EPS_HEAT_CONDUCTION + KEY_SEPARATOR + nl.name] for nl in lay.lists]
        lay.scatter(out, rates, internal_only=True)
        # what the implicit vote needs, over the internal nodes
        e_max = r_max = 0.0
        for k, nl, st, ni in lay.segments():
            if ni:
                e_max = max(e_max, float(np.max(np.abs(eps[st:st + ni]))))
                r_max = max(r_max, float(np.max(np.abs(out[st:st + ni]))))
        self._last = (e_max, r_max)

    def implicit_jacobian(self, db, state, derivs, boundaries=()):
        """``{"specific thermal energy|<list>": d(rate)/d(eps)}``, rows the internal nodes,
        columns every row of the node list (scipy.sparse CSR, the conductivities held
        fixed): one pair pass for the pairs' coefficients; a ghost partner stands for the
        internal node it images through ``boundaries`` (the integrator's, which made the
        ghosts; this package's own when none are given), so only the ghost columns of
        another MPI rank's nodes hold values."""
        from scipy import sparse

        from .hydro._image_pairs import ghost_sets

        if db.connectivity_map is None:
            return None
        lay, x, H, m, rho, _, T, keys = self._flat(db, state)
        pi, pj = lay.pairs()
        n, D = lay.n_total, db.dim
        q = np.empty(pi.shape[0])
        _sph.heat_conduction_pairs(pi, pj, D, self.kernel.kind, self.kernel.norm, x, H, rho,
                                   self._kappa(T), q)
        q /= self.specific_heat
        internal, root, _ = ghost_sets(lay, tuple(boundaries) or self.boundaries)
        ri, rj = root[pi], root[pj]
        # rate_i = -sum_j m_j q_ij (T_i - T_j): d/dT_i = -m_j q, d/dT_j = +m_j q; the same
        # for node j with m_i when j is internal
        own_j = internal[pj].astype(bool)
        rows = np.concatenate([pi, pi, pj[own_j], pj[own_j]])
        cols = np.concatenate([pi, rj, pj[own_j], ri[own_j]])
        vals = np.concatenate([-m[pj] * q, m[pj] * q, -m[pi][own_j] * q[own_j],
                               m[pi][own_j] * q[own_j]])
        J = sparse.csr_matrix((vals, (rows, cols)), shape=(n, n))
        out = {}
        for k, (i, nl, s, ni) in zip(keys, lay.segments()):
            out[k] = J[s:s + ni, s:lay.offsets[i + 1]]
        return out

    def save_cache(self):
        return self._last

    def restore_cache(self, saved):
        self._last = saved

    def dt(self, db, state, derivs, t):
        """The explicit diffusion limit :math:`C \\min_i h_i^2\\rho_i c_v/\\kappa_i` over the
        internal nodes, :math:`h_i` the smallest extent of :math:`H_i`, from the state."""
        best, where = math.inf, None
        for nl in db.fluid_node_lists:
            ni = nl.n_internal
            if ni == 0:
                continue
            H = nl.H.values[:ni].reshape(ni, nl.dim, nl.dim)
            h2 = 1.0 / np.max(np.linalg.eigvalsh(H), axis=1) ** 2
            T = state[HFN.specific_thermal_energy + KEY_SEPARATOR + nl.name].values / self.specific_heat
            with np.errstate(divide="ignore"):
                local = h2 * nl.mass_density[:ni] * self.specific_heat / self._kappa(T[:ni])
            i = int(np.argmin(local))
            if local[i] < best:
                best, where = float(local[i]), (nl.name, i)
        if where is None or not math.isfinite(best):
            return 0.0, "HeatConduction: no conducting node"
        dt = self.cfl * best
        return dt, (f"HeatConduction diffusion limit: node {where[1]} of node list "
                    f"{where[0]!r}, dt = {dt:.6g}")

    def dt_implicit(self, db, state, derivs, t):
        """An accuracy bound: ``accuracy * max|eps| / max|deps/dt|`` of the last evaluation."""
        if self._last is None or self._last[1] == 0.0:
            return 0.0, "HeatConduction: no conduction"
        e_max, r_max = self._last[:2]
        dt = self.accuracy * e_max / r_max
        return dt, f"HeatConduction accuracy: {self.accuracy:g} of max|eps| per step, dt = {dt:.6g}"

    def max_residual(self, db, state1, state0, tol):
        """Largest change of the specific thermal energy between two iterates, relative to
        the largest energy of its node list (plus ``tol``)."""
        worst, reason = 0.0, "no fluid nodes"
        for nl in db.fluid_node_lists:
            key = HFN.specific_thermal_energy + KEY_SEPARATOR + nl.name
            e1, e0 = state1[key].values, state0[key].values
            if e1.size == 0:
                continue
            scale = max(float(np.max(np.abs(e0))), float(np.max(np.abs(e1)))) + tol
            r = float(np.max(np.abs(e1 - e0))) / scale
            if r >= worst:
                worst, reason = r, f"specific thermal energy of node list {nl.name!r}"
        return worst, reason
