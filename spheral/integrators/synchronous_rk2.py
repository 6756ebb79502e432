"""SynchronousRK2: the midpoint Runge-Kutta method over every package at once."""

from .base import Integrator

__all__ = ["SynchronousRK2"]


class SynchronousRK2(Integrator):
    """Second-order midpoint Runge-Kutta (Spheral's SynchronousRK2Integrator).

    1. derivatives at the beginning state; 2. restore point (owned snapshot);
    3. trial update of the live state by ``dt/2``; 4. derivatives at the midpoint;
    5. reject if the midpoint dt vote is below ``dt_check_frac * dt``; 6. restore;
    7. full update by ``dt`` with the midpoint derivatives.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`Integrator`.

    Notes
    -----
    .. math::

        y_{n+1/2} = y_n + \\tfrac{\\Delta t}{2} f(t_n, y_n), \\qquad
        y_{n+1} = y_n + \\Delta t\\, f(t_n + \\tfrac{\\Delta t}{2}, y_{n+1/2})

    Order 2; Spheral ``src/Integrator/SynchronousRK2.cc``. Replacement policies replace in
    both updates, as there: the trial half step takes the replacement values of the
    beginning derivatives (with the ideal H, the ideal H of the step's start), the full step
    those of the midpoint derivatives (the ideal H of the midpoint positions and H). An
    ideal-H update that alternates between two values at some node (see
    :mod:`spheral.physics.smoothing_scale`) is therefore met on the same value at every midpoint
    evaluation, where a method with one replacement per step alternates.

    Examples
    --------
    >>> integ = sph.integrators.SynchronousRK2(db, [hydro], dt_max=0.01)   # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                          # doctest: +SKIP
    True
    """

    order = 2
    derivative_evaluations_per_step = 2
    checks_dt = True

    def _step(self, max_time, state, derivs):
        t = self.current_time
        self.pre_step_initialize(state, derivs)
        dt = self.select_step_dt(max_time, state, derivs)
        hdt = 0.5 * dt
        self.compute_derivatives(t, hdt, state, derivs)
        state0 = self.stage_snapshot(state)

        self.update_state(state, derivs, hdt, t, hdt)
        self.current_time = t + hdt
        self.after_state_update(t + hdt, hdt, state, derivs)
        self.compute_derivatives(t + hdt, hdt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False

        self.restore_state(state, state0, before_update=True)
        return self.complete_full_update(state, derivs, t, dt)
