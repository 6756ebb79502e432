"""A Gaussian pulse of specific thermal energy spreading by linear heat conduction."""

import numpy as np

__all__ = ["GaussianDiffusion"]


class GaussianDiffusion:
    r"""Exact solution of :math:`\partial_t\varepsilon = D\,\nabla^2\varepsilon` on an
    unbounded, uniform, static medium for a Gaussian start.

    .. math::

        \varepsilon(\mathbf{x}, t) = \varepsilon_0 + A\left(\frac{\sigma_0^2}{\sigma^2(t)}
            \right)^{d/2}\exp\!\left(-\frac{|\mathbf{x}-\mathbf{x}_0|^2}{2\sigma^2(t)}\right),
        \qquad \sigma^2(t) = \sigma_0^2 + 2Dt,

    with :math:`D = \kappa/(\rho c_v)` for a conductivity :math:`\kappa`, density
    :math:`\rho` and specific heat :math:`c_v`. The heat above the background,
    :math:`\int(\varepsilon - \varepsilon_0)\,dV = A(2\pi\sigma_0^2)^{d/2}`, is constant.

    Parameters
    ----------
    dim : int
        1, 2 or 3.
    diffusivity : float
        :math:`D > 0`.
    amplitude, width, background : float, optional
        :math:`A` (default 1), :math:`\sigma_0` (default 0.05), :math:`\varepsilon_0`
        (default 1).
    centre : sequence of float, optional
        :math:`\mathbf{x}_0` (default the origin).
    """

    def __init__(self, dim, diffusivity, amplitude=1.0, width=0.05, background=1.0,
                 centre=None):
        if dim not in (1, 2, 3):
            raise ValueError(f"GaussianDiffusion: dim must be 1, 2 or 3, got {dim!r}")
        if not diffusivity > 0.0 or not width > 0.0:
            raise ValueError("GaussianDiffusion: diffusivity and width must be > 0")
        self.dim = dim
        self.diffusivity = float(diffusivity)
        self.amplitude = float(amplitude)
        self.width = float(width)
        self.background = float(background)
        self.centre = np.zeros(dim) if centre is None else np.asarray(centre, dtype=float)

    def sigma2(self, t):
        return self.width ** 2 + 2.0 * self.diffusivity * t

    def sample(self, x, t):
        """``{"eps": ...}`` at positions ``x`` (shape (n,) in 1D or (n, dim))."""
        x = np.asarray(x, dtype=float)
        d2 = (x - self.centre[0]) ** 2 if x.ndim == 1 else np.sum((x - self.centre) ** 2, axis=1)
        s2 = self.sigma2(t)
        eps = self.background + self.amplitude * (self.width ** 2 / s2) ** (self.dim / 2) * np.exp(
            -d2 / (2.0 * s2))
        return {"eps": eps}
