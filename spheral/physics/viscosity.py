r"""Artificial viscosity packages: Monaghan-Gingold and its limited form.

An artificial viscosity is its own :class:`~spheral.Physics` package, run by the
integrator right before the hydro package that owns it (a pre-subpackage). It carries the
coefficients and options and, when it needs one, the velocity gradient it is evaluated
with; the pairwise viscous terms themselves are evaluated inside the hydro pair loop
(one pass over the pairs), from the numbers this object exposes.

Monaghan-Gingold (Monaghan & Gingold 1983; Spheral's
src/ArtificialViscosity/MonaghanGingoldViscosity.cc): for a pair with
:math:`\mathbf{v}_{ij} = \mathbf{v}_i - \mathbf{v}_j` and
:math:`\boldsymbol\eta_i = H_i(\mathbf{x}_i - \mathbf{x}_j)`,

.. math::

    \mu_i = \frac{\mathbf{v}_{ij}\cdot\boldsymbol\eta_i}{|\boldsymbol\eta_i|^2 + \epsilon^2},
    \qquad
    \Pi_i = \frac{f}{\rho_i}\left(-C_l c_i \min(0, \mu_i) + C_q \min(0, \mu_i)^2\right),

entering the momentum equation as :math:`\tfrac12(\Pi_i\nabla W_i + \Pi_j\nabla W_j)`.
The Balsara (1995) switch sets :math:`f = (f_i + f_j)/2` with
:math:`f_i = |\nabla\cdot\mathbf{v}|/(|\nabla\cdot\mathbf{v}| + |\nabla\times\mathbf{v}| +
10^{-4}c_i/h_i)`, otherwise :math:`f = 1`.
"""

import numpy as np

from .._kernels import _policy_ops, _sph

from ..errors import PhysicsError, ValidationError
from ..field import Field
from ..field_names import HydroFieldNames as HFN
from ..field_names import KEY_SEPARATOR
from .base import Physics

__all__ = ["ArtificialViscosity", "MonaghanGingoldViscosity", "LimitedMonaghanGingoldViscosity"]

#: State field holding the velocity gradient the viscosity uses (Spheral's name).
Q_VELOCITY_GRADIENT = "ArtificialViscosity velocity gradient"


def _coefficient(owner, name, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{owner}: parameter {name!r} must be a number >= 0, got {value!r}") from None
    if not np.isfinite(v) or v < 0.0:
        raise ValidationError(f"{owner}: parameter {name!r} must be finite and >= 0, got {value!r}")
    return v


class ArtificialViscosity(Physics):
    """Base of the artificial viscosities the SPH pair loop evaluates.

    Subclasses set the class attribute ``limiter``. The package registers nothing unless it
    needs a velocity gradient (Balsara switch or limiter): then it owns the State field
    ``"ArtificialViscosity velocity gradient"`` per fluid node list, refreshed from the
    hydro package's ``"velocity gradient"`` at the end of every completed step (so the
    viscosity of a step uses the gradient of the previous one, as in Spheral), and measured
    from the initial state at start-up (:meth:`initialize_gradient`).
    """

    # pairs within kernel reach: runs on a divided problem
    local_physics = True
    limiter = False

    def __init__(self, Cl=1.0, Cq=1.0, linear_in_expansion=False, quadratic_in_expansion=False,
                 balsara=False, epsilon2=1.0e-2, kernel=None):
        super().__init__()
        owner = type(self).__name__
        self.kernel = kernel
        self.Cl = _coefficient(owner, "Cl", Cl)
        self.Cq = _coefficient(owner, "Cq", Cq)
        self.epsilon2 = _coefficient(owner, "epsilon2", epsilon2)
        self.linear_in_expansion = bool(linear_in_expansion)
        self.quadratic_in_expansion = bool(quadratic_in_expansion)
        self.balsara = bool(balsara)
        self._gradients = {}

    @property
    def needs_gradient(self):
        return self.balsara or self.limiter

    def label(self):
        return type(self).__name__

    def _gradient_field(self, nl):
        f = self._gradients.get(nl.name)
        if f is None or f.node_list is not nl:
            f = Field(Q_VELOCITY_GRADIENT, nl, (nl.dim, nl.dim))
            self._gradients[nl.name] = f
        return f

    def register_state(self, db, state):
        if not self.needs_gradient:
            return
        for nl in db.fluid_node_lists:
            state.enroll(self._gradient_field(nl))

    def register_derivatives(self, db, derivs):
        pass

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        # the pairwise terms are evaluated in the hydro pair loop
        pass

    def dt(self, db, state, derivs, t):
        return -1.0, f"{self.label()}: no time-step vote (the hydro package includes the viscosity)"

    def initialize_problem_startup_dependencies(self, db, state, derivs):
        """Start from the velocity gradient of the initial state (see :meth:`initialize_gradient`)."""
        if self.needs_gradient and db.connectivity_map is not None:
            self.initialize_gradient(db, self._kernel_of(db))

    def _kernel_of(self, db):
        kernel = getattr(self, "kernel", None)
        if kernel is None:
            raise PhysicsError(
                f"{self.label()}: no kernel to measure the start-up velocity gradient with; "
                "set the viscosity's 'kernel' attribute (the SPH package does) or call "
                "initialize_gradient(db, kernel)")
        return kernel

    def initialize_gradient(self, db, kernel, cm=None):
        r"""Measure the velocity gradient of the current state into the viscosity's field.

        The limiter and the Balsara switch read the gradient of the previous step; before
        the first step there is none, and a zero gradient switches the limiter fully on.
        This measures the linearly corrected SPH gradient (Spheral's
        ``ArtificialViscosity::updateVelocityGradient`` with a rigorous gradient),

        .. math::

            (\partial v)_i = \Big(-\sum_j m_j\,\mathbf{v}_{ij}\otimes\nabla W_{ij}(h_i)\Big)
                M_i^{-1},\qquad M_i = -\sum_j m_j\,\mathbf{x}_{ij}\otimes\nabla W_{ij}(h_i),

        falling back to the uncorrected sum over :math:`\rho_i` where :math:`|\det M_i| \le
        10^{-10}` or node i has at most :math:`2^d` neighbours.

        Parameters
        ----------
        db : DataBase
            Fluid node lists with current positions, velocities, H, masses, densities and
            ghost values.
        kernel : spheral.kernels.Kernel
        cm : ConnectivityMap, optional
            Default ``db.connectivity_map``.

        Raises
        ------
        PhysicsError
            Without a connectivity map, or when the gradient of some internal node is not
            finite (naming the node list and node); the viscosity's field is then left as
            it was.
        """
        from .hydro._layout import Layout

        if not self.needs_gradient:
            return
        cm = db.connectivity_map if cm is None else cm
        if cm is None:
            raise PhysicsError(f"{self.label()}: initialize_gradient needs db.connectivity_map; "
                               "build it with db.update_connectivity_map()")
        lay = Layout(db, cm)
        pi, pj = lay.pairs()
        n, dim = lay.n_total, db.dim
        out = np.empty((n, dim, dim))
        # one compiled pair pass and node pass (spheral._kernels._sph_gradient); the tests
        # hold it to a numpy reference of the formula above
        _sph.velocity_gradient(
            pi, pj, dim, kernel.kind, kernel.norm,
            np.ascontiguousarray(lay.gather(HFN.position)),
            np.ascontiguousarray(lay.gather(HFN.velocity)),
            np.ascontiguousarray(lay.gather(HFN.H)).reshape(n, dim * dim),
            np.ascontiguousarray(lay.gather(HFN.mass)),
            np.ascontiguousarray(lay.gather(HFN.mass_density)),
            float(2 ** dim), 1.0e-10, out.reshape(n, dim * dim))
        for k, nl, s, ni in lay.segments():
            bad = _policy_ops.first_nonfinite(out[s:s + ni].reshape(-1))
            if bad >= 0:
                i = bad // (dim * dim)
                raise PhysicsError(
                    f"{self.label()}: the start-up velocity gradient of node {i} of node list "
                    f"{nl.name!r} is not finite (mass density {nl.mass_density[i]!r}, velocity "
                    f"{nl.velocity.values[i].tolist()}); densities must be positive and "
                    "velocities finite")
        for k, nl, s, ni in lay.segments():
            self._gradient_field(nl).values[...] = out[s:s + ni]

    def finalize(self, t, dt, db, state, derivs):
        if not self.needs_gradient:
            return
        for nl in db.fluid_node_lists:
            key = HFN.velocity_gradient + KEY_SEPARATOR + nl.name
            if key in derivs:
                self._gradient_field(nl).values[...] = derivs[key].values

    def restart_fields(self):
        return {f"{name} {Q_VELOCITY_GRADIENT}": f for name, f in self._gradients.items()}

    def shear_factors(self, gradient, H, cs, dim):
        r"""Balsara factors :math:`f_i` for flat arrays (gradient ``(N, dim*dim)``)."""
        g = gradient.reshape(-1, dim, dim)
        div = np.abs(np.trace(g, axis1=1, axis2=2))
        if dim == 1:
            curl = np.zeros_like(div)
        elif dim == 2:
            curl = np.abs(g[:, 1, 0] - g[:, 0, 1])
        else:
            curl = np.sqrt((g[:, 2, 1] - g[:, 1, 2]) ** 2 + (g[:, 0, 2] - g[:, 2, 0]) ** 2
                           + (g[:, 1, 0] - g[:, 0, 1]) ** 2)
        h = dim / np.trace(H.reshape(-1, dim, dim), axis1=1, axis2=2)
        return div / np.maximum(div + curl + 1.0e-4 * cs / h, 1.0e-300)

    def __repr__(self):
        return (f"{type(self).__name__}(Cl={self.Cl}, Cq={self.Cq}, balsara={self.balsara}, "
                f"linear_in_expansion={self.linear_in_expansion}, "
                f"quadratic_in_expansion={self.quadratic_in_expansion})")


class MonaghanGingoldViscosity(ArtificialViscosity):
    r"""The Monaghan-Gingold artificial viscosity.

    Parameters
    ----------
    Cl, Cq : float, optional
        Linear and quadratic coefficients (default 1, 1, Spheral's defaults).
    linear_in_expansion, quadratic_in_expansion : bool, optional
        Keep the linear/quadratic term in expansion too (default False: compression only).
    balsara : bool, optional
        Apply the Balsara (1995) shear switch (default False).
    epsilon2 : float, optional
        :math:`\epsilon^2` guarding :math:`\mu` against close pairs (default 0.01).
    kernel : spheral.kernels.Kernel, optional
        Kernel of the start-up velocity gradient (:meth:`initialize_gradient`); the SPH
        package sets its own when this is None.

    Raises
    ------
    ValidationError
        If a coefficient is negative or not a number.

    Notes
    -----
    See the module docstring for the equations. J. J. Monaghan and R. A. Gingold, "Shock
    simulation by the particle method SPH", J. Comput. Phys. 52, 374-389 (1983);
    D. S. Balsara, "von Neumann stability analysis of smoothed particle hydrodynamics",
    J. Comput. Phys. 121, 357-372 (1995).

    Examples
    --------
    >>> Q = MonaghanGingoldViscosity(Cl=1.0, Cq=1.5)
    >>> Q.Cq
    1.5
    """


class LimitedMonaghanGingoldViscosity(ArtificialViscosity):
    r"""Monaghan-Gingold viscosity on limited, linearly reconstructed velocities.

    The velocity jump is reconstructed to the pair midpoint with the (previous) velocity
    gradient, :math:`\mathbf{v}_{ij} \to \mathbf{v}_{ij} - \tfrac{\phi}{2}(\partial\mathbf{v}_i
    + \partial\mathbf{v}_j)\mathbf{x}_{ij}`, limited by the symmetric van Leer limiter
    :math:`\phi(r) = 4r/(1+r)^2` of the ratio of the projected gradients; for pairs closer
    than ``eta_crit_frac/n_per_h`` the limiter fades out so the full viscosity returns
    (Spheral's src/ArtificialViscosity/LimitedMonaghanGingoldViscosity.cc). Smooth
    compressions are then nearly inviscid while shocks keep the full viscosity.

    Parameters
    ----------
    Cl, Cq, linear_in_expansion, quadratic_in_expansion, balsara, epsilon2, kernel
        As for :class:`MonaghanGingoldViscosity`.
    eta_crit_frac, eta_fold_frac : float, optional
        Critical pair distance and fade-out width in units of ``1/n_per_h``
        (defaults 1 and 0.2, Spheral's).

    Notes
    -----
    B. van Leer, "Towards the ultimate conservative difference scheme II", J. Comput. Phys.
    14, 361-370 (1974).

    The reconstruction goes to the pair midpoint (half the separation from each node), so
    a linear velocity field gives a zero jump for :math:`\phi = 1` and the jump keeps its
    sign for :math:`\phi \le 1`. Spheral's LimitedMonaghanGingoldViscosity.cc extrapolates
    each node's velocity over the whole separation (:math:`\mathbf{v}_i - \phi\,
    \partial\mathbf{v}_i\,\mathbf{x}_{ij}`, :math:`\mathbf{v}_j + \phi\,
    \partial\mathbf{v}_j\,\mathbf{x}_{ij}`), which reverses the jump of a linear field; with
    that form the planar Noh scene's density L1 error is 1.14 instead of 0.054 (Spheral's
    own SPH reference norm is 0.0538), so the midpoint form is kept.
    """

    limiter = True

    def __init__(self, Cl=1.0, Cq=1.0, linear_in_expansion=False, quadratic_in_expansion=False,
                 balsara=False, epsilon2=1.0e-2, eta_crit_frac=1.0, eta_fold_frac=0.2, kernel=None):
        super().__init__(Cl, Cq, linear_in_expansion, quadratic_in_expansion, balsara, epsilon2,
                         kernel)
        self.eta_crit_frac = _coefficient(type(self).__name__, "eta_crit_frac", eta_crit_frac)
        self.eta_fold_frac = _coefficient(type(self).__name__, "eta_fold_frac", eta_fold_frac)
        if self.eta_fold_frac == 0.0:
            raise ValidationError(f"{type(self).__name__}: parameter 'eta_fold_frac' must be > 0")
