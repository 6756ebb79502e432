"""ForwardEuler: first-order explicit Euler, the minimal integrator contract."""

from .base import Integrator

__all__ = ["ForwardEuler"]


class ForwardEuler(Integrator):
    """First-order explicit Euler step (Spheral's ForwardEulerIntegrator).

    One derivative evaluation at the beginning state, one full update. There is no trial
    stage, so no dt check and no rejection.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`Integrator`.

    Notes
    -----
    .. math:: y_{n+1} = y_n + \\Delta t\\, f(t_n, y_n)

    Order 1; Spheral ``src/Integrator/ForwardEuler.cc``.

    Examples
    --------
    >>> integ = sph.integrators.ForwardEuler(db, [hydro], dt_max=0.01)   # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                          # doctest: +SKIP
    True
    """

    order = 1
    derivative_evaluations_per_step = 1
    checks_dt = False

    def _step(self, max_time, state, derivs):
        t = self.current_time
        self.pre_step_initialize(state, derivs)
        dt = self.select_step_dt(max_time, state, derivs)
        self.compute_derivatives(t, dt, state, derivs)
        return self.complete_full_update(state, derivs, t, dt)
