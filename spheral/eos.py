r"""Equations of state: the interface and the two gases the built-in scenes use.

An :class:`EquationOfState` maps mass density :math:`\rho` and specific thermal energy
:math:`\varepsilon` to pressure, sound speed, temperature and the partial derivatives a
hydro package needs. Every method is vectorised over numpy arrays (any broadcastable
shapes) and accepts ``out=`` to write into a preallocated float64 array instead of
allocating, which is how the physics packages call them once per step per node list.

Plugins add an EOS by subclassing :class:`EquationOfState` and implementing its abstract
methods; a :class:`spheral.FluidNodeList` only calls this interface.

Physical constants follow Spheral's ``GammaLawGas`` (src/Material/GammaLawGas.cc): the
temperature uses Boltzmann's constant and the proton mass, :math:`T = (\gamma - 1)\mu m_p
\varepsilon / k_B`, by default in CGS units (CODATA 2018: :math:`k_B =
1.380649\times10^{-16}` erg/K, exact since the 2019 SI; :math:`m_p =
1.67262192369\times10^{-24}` g). Pass ``k_boltzmann`` and ``proton_mass`` in other units
to change the unit system; no other method depends on them.
"""

from abc import ABC, abstractmethod

import numpy as np

from ._kernels import _eos
from .errors import ValidationError

__all__ = [
    "EquationOfState",
    "GammaLawGas",
    "IsothermalGas",
    "fused_form_of",
    "K_BOLTZMANN_CGS",
    "PROTON_MASS_CGS",
]

#: Boltzmann constant, erg/K (exact in the 2019 SI; CODATA 2018).
K_BOLTZMANN_CGS = 1.380649e-16
#: Proton mass, g (CODATA 2018).
PROTON_MASS_CGS = 1.67262192369e-24


def _number(owner, name, value, *, positive=False, gt=None, allow_inf=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"{owner}: {name} must be a number, got {value!r}") from None
    if np.isnan(v) or (not allow_inf and not np.isfinite(v)):
        raise ValidationError(f"{owner}: {name} must be finite, got {value!r}")
    if positive and not v > 0.0:
        raise ValidationError(f"{owner}: {name} must be > 0, got {value!r}")
    if gt is not None and not v > gt:
        raise ValidationError(f"{owner}: {name} must be > {gt}, got {value!r}")
    return v


def _result(owner, method, out, *arrays):
    """Broadcast inputs to float64; check ``out`` (float64 ndarray of the broadcast shape)."""
    arrays = [np.asarray(a, dtype=np.float64) for a in arrays]
    shape = np.broadcast_shapes(*(a.shape for a in arrays))
    if out is None:
        out = np.empty(shape, dtype=np.float64)
    elif not (isinstance(out, np.ndarray) and out.dtype == np.float64
              and out.shape == shape and out.flags.writeable):
        got = (f"{type(out).__name__} dtype={getattr(out, 'dtype', None)} "
               f"shape={getattr(out, 'shape', None)}")
        raise ValidationError(
            f"{owner}.{method}: out must be a writable float64 ndarray of shape {shape}, "
            f"got {got}"
        )
    return (out, *arrays)


def fused_form_of(eos):
    """The compiled form of ``eos`` (:meth:`EquationOfState.fused_form`), for a physics
    package that may evaluate it in its own node pass.

    Parameters
    ----------
    eos : object
        A node list's equation of state; it need not subclass :class:`EquationOfState`.

    Returns
    -------
    tuple or None
        ``eos.fused_form()``, or None when ``eos`` has no such method.
    """
    method = getattr(eos, "fused_form", None)
    return None if method is None else method()


def _flat_same(out, *arrays):
    """True when ``out`` and ``arrays`` are 1-d C-contiguous float64 arrays of one length
    (the per-node case the compiled passes of ``spheral._kernels._eos`` handle)."""
    n = out.shape
    return (out.ndim == 1 and out.flags.c_contiguous
            and all(a.shape == n and a.flags.c_contiguous for a in arrays))


class EquationOfState(ABC):
    r"""Interface every equation of state implements.

    Arguments ``rho`` (mass density) and ``eps`` (specific thermal energy) are scalars or
    arrays broadcast against each other; results have the broadcast shape. ``out``, when
    given, must be a writable float64 ndarray of that shape and is returned.

    Notes
    -----
    Subclasses implement :meth:`pressure`, :meth:`sound_speed`,
    :meth:`specific_thermal_energy`, :meth:`temperature`, :meth:`gamma_of`,
    :meth:`dp_deps` and :meth:`dp_drho`. ``min_pressure`` and ``max_pressure`` are
    Spheral's pressure limits (``EquationOfState::applyPressureLimits``, "clamp" mode).
    """

    def __init__(self, min_pressure=-np.inf, max_pressure=np.inf):
        owner = type(self).__name__
        self.min_pressure = _number(owner, "min_pressure", min_pressure, allow_inf=True)
        self.max_pressure = _number(owner, "max_pressure", max_pressure, allow_inf=True)
        if self.min_pressure > self.max_pressure:
            raise ValidationError(
                f"{owner}: min_pressure ({min_pressure}) exceeds max_pressure ({max_pressure})"
            )

    def specific_thermal_energy_domain(self):
        """``(lowest, highest)`` specific thermal energy the equation of state is defined
        for; the default is every finite value. An integrator refuses an initial state
        outside it (:class:`~spheral.errors.InitialStateError`)."""
        return (-np.inf, np.inf)

    def specific_thermal_energy_floor(self):
        """A floor the integrators raise every lower specific thermal energy to after an
        update (counted in ``stats["domain_clamps"]``), or None (the default): values
        below the domain by more than round-off then fail the try instead."""
        return None

    @abstractmethod
    def pressure(self, rho, eps, out=None):
        """Pressure :math:`P(\\rho, \\varepsilon)`, limited to [min_pressure, max_pressure]."""

    @abstractmethod
    def sound_speed(self, rho, eps, out=None):
        """Adiabatic sound speed :math:`c_s(\\rho, \\varepsilon)`."""

    @abstractmethod
    def specific_thermal_energy(self, rho, pressure, out=None):
        """Inverse of :meth:`pressure`: :math:`\\varepsilon(\\rho, P)`."""

    @abstractmethod
    def temperature(self, rho, eps, out=None):
        """Temperature :math:`T(\\rho, \\varepsilon)`."""

    @abstractmethod
    def gamma_of(self, rho, eps, out=None):
        """Effective ratio of specific heats at each state."""

    @abstractmethod
    def dp_deps(self, rho, eps, out=None):
        """:math:`(\\partial P/\\partial \\varepsilon)_\\rho`."""

    @abstractmethod
    def dp_drho(self, rho, eps, out=None):
        """:math:`(\\partial P/\\partial \\rho)_\\varepsilon`."""

    def fused_form(self):
        r"""The compiled per-node form of :meth:`pressure` and :meth:`sound_speed`, or None.

        Physics packages that evaluate the EOS inside one of their own node passes (the SPH
        density pass forms P and c where it forms rho) ask for it. ``None`` (the default,
        and what a plugin EOS returns unless it is one of the forms) means "call
        :meth:`pressure` and :meth:`sound_speed`".

        Returns
        -------
        tuple or None
            ``(kind, a, b, min_pressure, max_pressure)`` with ``kind`` 1: :math:`P =
            \mathrm{clip}((\rho\varepsilon) a)`, :math:`c = \sqrt{\max(\varepsilon,
            0)\,b}`; ``kind`` 2: :math:`P = \mathrm{clip}(\rho a)`, :math:`c = b` -- the
            same operations, in the same order, as the methods, so the results agree bit
            for bit.
        """
        return None

    def _own_methods(self, cls):
        # a subclass that redefines pressure or sound speed is not the compiled form
        t = type(self)
        return t.pressure is cls.pressure and t.sound_speed is cls.sound_speed

    def _limit(self, p):
        if self.min_pressure > -np.inf or self.max_pressure < np.inf:
            np.clip(p, self.min_pressure, self.max_pressure, out=p)
        return p

    def _clamped(self, raw):
        """Mask of states whose unlimited pressure ``raw`` is clamped, or None if no limits."""
        if self.min_pressure == -np.inf and self.max_pressure == np.inf:
            return None
        return np.broadcast_to((raw < self.min_pressure) | (raw > self.max_pressure),
                               np.shape(raw))


class GammaLawGas(EquationOfState):
    r"""Ideal gas with constant ratio of specific heats: :math:`P = (\gamma - 1)\rho\varepsilon`.

    Parameters
    ----------
    gamma : float
        Ratio of specific heats (> 1).
    mu : float, optional
        Mean molecular weight in proton masses (> 0, default 1). Only enters
        :meth:`temperature` and :meth:`specific_heat`.
    min_pressure, max_pressure : float, optional
        Pressure limits (defaults -inf, inf): :meth:`pressure` clamps to them.
    k_boltzmann, proton_mass : float, optional
        Constants for :meth:`temperature` (defaults: CGS, see module notes).
    eps_floor : float, optional
        A floor (>= 0) for the specific thermal energy: after every update the integrators
        raise lower values to it and count them (``stats["domain_clamps"]``). Off (None)
        by default: a value below 0 by more than round-off then fails the try
        (``Integrator.domain_tolerance``).

    Raises
    ------
    ValidationError
        If ``gamma <= 1``, ``mu <= 0``, a constant is not positive,
        ``min_pressure > max_pressure`` or ``eps_floor < 0``.

    Notes
    -----
    .. math::

        P = (\gamma-1)\rho\varepsilon,\quad c_s = \sqrt{\gamma(\gamma-1)\varepsilon},\quad
        T = \frac{(\gamma-1)\mu m_p}{k_B}\varepsilon,\quad
        \frac{\partial P}{\partial\varepsilon} = (\gamma-1)\rho,\quad
        \frac{\partial P}{\partial\rho} = (\gamma-1)\varepsilon .

    As in Spheral (src/Material/GammaLawGas.cc), the sound speed uses
    :math:`\max(\varepsilon, 0)` and ignores the pressure limits. Where the limits clamp
    the pressure, both partial derivatives are zero (they are those of the clamped
    function).

    Examples
    --------
    >>> from spheral.eos import GammaLawGas
    >>> eos = GammaLawGas(gamma=5/3)
    >>> float(eos.pressure(1.0, 1.5))
    1.0
    """

    def __init__(self, gamma, mu=1.0, min_pressure=-np.inf, max_pressure=np.inf,
                 k_boltzmann=K_BOLTZMANN_CGS, proton_mass=PROTON_MASS_CGS, eps_floor=None):
        owner = "GammaLawGas"
        self.gamma = _number(owner, "gamma", gamma, gt=1.0)
        self.eps_floor = (None if eps_floor is None
                          else _number(owner, "eps_floor", eps_floor, allow_inf=False))
        if self.eps_floor is not None and self.eps_floor < 0.0:
            raise ValidationError(f"{owner}: eps_floor must be >= 0, got {eps_floor!r}")
        self.mu = _number(owner, "mu", mu, positive=True)
        self.k_boltzmann = _number(owner, "k_boltzmann", k_boltzmann, positive=True)
        self.proton_mass = _number(owner, "proton_mass", proton_mass, positive=True)
        super().__init__(min_pressure, max_pressure)

    def specific_thermal_energy_domain(self):
        """``(0, inf)``: a gamma-law gas has no negative thermal energy."""
        return (0.0, np.inf)

    def specific_thermal_energy_floor(self):
        """``eps_floor`` (off, None, by default): see
        :meth:`EquationOfState.specific_thermal_energy_floor`."""
        return self.eps_floor

    def __repr__(self):
        return f"GammaLawGas(gamma={self.gamma!r}, mu={self.mu!r})"

    def fused_form(self):
        """``(1, gamma - 1, gamma (gamma - 1), min_pressure, max_pressure)``; see
        :meth:`EquationOfState.fused_form` (None for a subclass that redefines
        :meth:`pressure` or :meth:`sound_speed`)."""
        if not self._own_methods(GammaLawGas):
            return None
        return (_eos.GAMMA_LAW, self.gamma - 1.0, self.gamma * (self.gamma - 1.0),
                self.min_pressure, self.max_pressure)

    def pressure(self, rho, eps, out=None):
        """Pressure :math:`(\\gamma-1)\\rho\\varepsilon`, clamped to the pressure limits.

        Parameters
        ----------
        rho, eps : array_like of float
            Mass density and specific thermal energy (broadcast together).
        out : ndarray, optional
            Float64 array of the broadcast shape to receive the result.

        Returns
        -------
        ndarray
        """
        out, rho, eps = _result("GammaLawGas", "pressure", out, rho, eps)
        if _flat_same(out, rho, eps):
            _eos.gamma_law_pressure(rho, eps, self.gamma - 1.0, self.min_pressure,
                                    self.max_pressure, out)
            return out
        np.multiply(rho, eps, out=out)
        out *= self.gamma - 1.0
        return self._limit(out)

    def sound_speed(self, rho, eps, out=None):
        """Sound speed :math:`\\sqrt{\\gamma(\\gamma-1)\\max(\\varepsilon, 0)}`.

        Parameters
        ----------
        rho, eps : array_like of float
            Mass density (unused but broadcast) and specific thermal energy.
        out : ndarray, optional
            Float64 array of the broadcast shape to receive the result.

        Returns
        -------
        ndarray
        """
        out, rho, eps = _result("GammaLawGas", "sound_speed", out, rho, eps)
        if _flat_same(out, eps):
            _eos.gamma_law_sound_speed(eps, self.gamma * (self.gamma - 1.0), out)
            return out
        np.maximum(eps, 0.0, out=out)
        out *= self.gamma * (self.gamma - 1.0)
        return np.sqrt(out, out=out)

    def specific_thermal_energy(self, rho, pressure, out=None):
        """Specific thermal energy :math:`P / ((\\gamma-1)\\rho)`.

        Parameters
        ----------
        rho, pressure : array_like of float
            Mass density (non-zero) and pressure.
        out : ndarray, optional
            Float64 array of the broadcast shape to receive the result.

        Returns
        -------
        ndarray
        """
        out, rho, pressure = _result("GammaLawGas", "specific_thermal_energy", out, rho,
                                     pressure)
        np.divide(pressure, rho, out=out)
        out /= self.gamma - 1.0
        return out

    def temperature(self, rho, eps, out=None):
        """Temperature :math:`(\\gamma-1)\\mu m_p\\varepsilon/k_B`.

        Parameters
        ----------
        rho, eps : array_like of float
            Mass density (unused but broadcast) and specific thermal energy.
        out : ndarray, optional
            Float64 array of the broadcast shape to receive the result.

        Returns
        -------
        ndarray
        """
        out, rho, eps = _result("GammaLawGas", "temperature", out, rho, eps)
        np.multiply(eps, (self.gamma - 1.0) * self.mu * self.proton_mass / self.k_boltzmann,
                    out=out)
        return out

    def specific_heat(self):
        """Specific heat at constant volume :math:`c_v = k_B/((\\gamma-1)\\mu m_p)`."""
        return self.k_boltzmann / ((self.gamma - 1.0) * self.mu * self.proton_mass)

    def gamma_of(self, rho, eps, out=None):
        """The constant ``gamma`` at every state (broadcast shape of the inputs)."""
        out, rho, eps = _result("GammaLawGas", "gamma_of", out, rho, eps)
        out.fill(self.gamma)
        return out

    def dp_deps(self, rho, eps, out=None):
        """:math:`(\\partial P/\\partial\\varepsilon)_\\rho = (\\gamma-1)\\rho`.

        Zero where the pressure limits clamp.
        """
        out, rho, eps = _result("GammaLawGas", "dp_deps", out, rho, eps)
        clamped = self._clamped((self.gamma - 1.0) * rho * eps)
        np.multiply(rho, self.gamma - 1.0, out=out)
        if clamped is not None:
            out[clamped] = 0.0
        return out

    def dp_drho(self, rho, eps, out=None):
        """:math:`(\\partial P/\\partial\\rho)_\\varepsilon = (\\gamma-1)\\varepsilon`.

        Zero where the pressure limits clamp.
        """
        out, rho, eps = _result("GammaLawGas", "dp_drho", out, rho, eps)
        clamped = self._clamped((self.gamma - 1.0) * rho * eps)
        np.multiply(eps, self.gamma - 1.0, out=out)
        if clamped is not None:
            out[clamped] = 0.0
        return out


class IsothermalGas(EquationOfState):
    r"""Isothermal gas: :math:`P = c_s^2\rho`, independent of the thermal energy.

    Parameters
    ----------
    cs : float
        Constant sound speed (> 0).
    mu : float, optional
        Mean molecular weight in proton masses (> 0, default 1), for :meth:`temperature`.
    min_pressure, max_pressure : float, optional
        Pressure limits (defaults -inf, inf).
    k_boltzmann, proton_mass : float, optional
        Constants for :meth:`temperature` (defaults: CGS).

    Raises
    ------
    ValidationError
        If ``cs <= 0`` or ``mu <= 0``, a constant is not positive, or
        ``min_pressure > max_pressure``.

    Notes
    -----
    Spheral's ``IsothermalEquationOfState(K)`` with :math:`K = c_s^2`
    (src/Material/IsothermalEquationOfState.cc): :math:`P = K\rho`, :math:`\gamma = 1`,
    :math:`\partial P/\partial\varepsilon = 0`, and the specific thermal energy is not a
    state variable, so :meth:`specific_thermal_energy` returns 0 as Spheral does.
    Deliberate change: :meth:`temperature` returns the isothermal temperature
    :math:`T = \mu m_p c_s^2/k_B` (from :math:`P = \rho k_B T/(\mu m_p)`) where Spheral
    returns 0.

    Examples
    --------
    >>> from spheral.eos import IsothermalGas
    >>> float(IsothermalGas(cs=2.0).pressure(3.0, 0.0))
    12.0
    """

    def __init__(self, cs, mu=1.0, min_pressure=-np.inf, max_pressure=np.inf,
                 k_boltzmann=K_BOLTZMANN_CGS, proton_mass=PROTON_MASS_CGS):
        owner = "IsothermalGas"
        self.cs = _number(owner, "cs", cs, positive=True)
        self.mu = _number(owner, "mu", mu, positive=True)
        self.k_boltzmann = _number(owner, "k_boltzmann", k_boltzmann, positive=True)
        self.proton_mass = _number(owner, "proton_mass", proton_mass, positive=True)
        super().__init__(min_pressure, max_pressure)

    def __repr__(self):
        return f"IsothermalGas(cs={self.cs!r})"

    def fused_form(self):
        """``(2, cs^2, cs, min_pressure, max_pressure)``; see
        :meth:`EquationOfState.fused_form` (None for a subclass that redefines
        :meth:`pressure` or :meth:`sound_speed`)."""
        if not self._own_methods(IsothermalGas):
            return None
        return (_eos.ISOTHERMAL, self.cs * self.cs, self.cs, self.min_pressure,
                self.max_pressure)

    def pressure(self, rho, eps, out=None):
        """Pressure :math:`c_s^2\\rho`, clamped to the pressure limits (``eps`` unused)."""
        out, rho, eps = _result("IsothermalGas", "pressure", out, rho, eps)
        np.multiply(rho, self.cs * self.cs, out=out)
        return self._limit(out)

    def sound_speed(self, rho, eps, out=None):
        """The constant ``cs`` at every state."""
        out, rho, eps = _result("IsothermalGas", "sound_speed", out, rho, eps)
        out.fill(self.cs)
        return out

    def specific_thermal_energy(self, rho, pressure, out=None):
        """Zero: the thermal energy is not a state variable of an isothermal gas."""
        out, rho, pressure = _result("IsothermalGas", "specific_thermal_energy", out, rho,
                                     pressure)
        out.fill(0.0)
        return out

    def temperature(self, rho, eps, out=None):
        """The isothermal temperature :math:`\\mu m_p c_s^2/k_B` at every state."""
        out, rho, eps = _result("IsothermalGas", "temperature", out, rho, eps)
        out.fill(self.mu * self.proton_mass * self.cs * self.cs / self.k_boltzmann)
        return out

    def gamma_of(self, rho, eps, out=None):
        """One at every state."""
        out, rho, eps = _result("IsothermalGas", "gamma_of", out, rho, eps)
        out.fill(1.0)
        return out

    def dp_deps(self, rho, eps, out=None):
        """Zero: the pressure does not depend on the thermal energy."""
        out, rho, eps = _result("IsothermalGas", "dp_deps", out, rho, eps)
        out.fill(0.0)
        return out

    def dp_drho(self, rho, eps, out=None):
        """:math:`c_s^2`, or 0 where the pressure limits clamp."""
        out, rho, eps = _result("IsothermalGas", "dp_drho", out, rho, eps)
        clamped = self._clamped(self.cs * self.cs * np.broadcast_to(rho, out.shape))
        out.fill(self.cs * self.cs)
        if clamped is not None:
            out[clamped] = 0.0
        return out
