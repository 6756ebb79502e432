"""Exact and analytic solutions that scenes and tests compare against.

- :class:`ExactRiemann`: the Riemann problem of the Euler equations, ideal gas (Toro).
- :class:`Noh`: planar, cylindrical and spherical implosion of cold gas (Noh 1987).
- :class:`Sedov`: the Sedov-Taylor point blast in a uniform medium (Kamm & Timmes 2007).
- :class:`AcousticWave`: linear sound waves, travelling or standing.
- :class:`GaussianDiffusion`: a Gaussian pulse spreading by linear heat conduction.

Every solution has ``sample(x, t)`` returning a dict of numpy arrays shaped like ``x``:
``rho``, a velocity (``u`` for the Riemann problem, ``v`` otherwise), ``p`` and ``eps``
(specific thermal energy); :class:`GaussianDiffusion` gives ``eps`` only.
"""

from .acoustic import AcousticWave
from .diffusion import GaussianDiffusion
from .noh import Noh
from .riemann import ExactRiemann
from .sedov import Sedov

__all__ = ["ExactRiemann", "Noh", "Sedov", "AcousticWave", "GaussianDiffusion"]
