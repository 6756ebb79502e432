"""SynchronousRK4: the classic fourth-order Runge-Kutta method over every package at once."""

from .base import Integrator

__all__ = ["SynchronousRK4"]


class SynchronousRK4(Integrator):
    """Classic fourth-order Runge-Kutta (Spheral ``src/Integrator/SynchronousRK4.cc``).

    Four derivative evaluations: at the beginning state (:math:`k_1`), at two midpoint
    trial states (:math:`k_2`, :math:`k_3`) and at an end trial state (:math:`k_4`), each
    trial built from the beginning state (restored from an owned snapshot); the first
    three are kept as owned copies. The dt is re-voted at every trial state. The step is
    four sequential updates of the beginning state.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`Integrator`.

    Notes
    -----
    .. math::

        k_1 = f(t_n, y_n),\\quad
        k_2 = f(t_n + \\tfrac{h}{2}, y_n + \\tfrac{h}{2} k_1),\\quad
        k_3 = f(t_n + \\tfrac{h}{2}, y_n + \\tfrac{h}{2} k_2),\\quad
        k_4 = f(t_n + h, y_n + h k_3),

    .. math:: y_{n+1} = y_n + \\tfrac{h}{6}\\,(k_1 + 2 k_2 + 2 k_3 + k_4)

    Order 4 (Kutta 1901; Hairer, Nørsett & Wanner, *Solving ODEs I*, Table 1.2).

    Examples
    --------
    >>> integ = sph.integrators.SynchronousRK4(db, [hydro], dt_max=0.01)   # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                          # doctest: +SKIP
    True
    """

    order = 4
    derivative_evaluations_per_step = 4
    checks_dt = True

    def _step(self, max_time, state, derivs):
        t = self.current_time
        self.pre_step_initialize(state, derivs)
        dt = self.select_step_dt(max_time, state, derivs)
        hdt = 0.5 * dt
        t1 = self.step_end_time(t, dt)

        self.compute_derivatives(t, dt, state, derivs)
        state0 = self.stage_snapshot(state)
        k1 = self.owned_copy(derivs, slot="k1")

        self.update_state(state, k1, hdt, t, hdt)
        self.current_time = t + hdt
        self.after_state_update(t + hdt, hdt, state, derivs)
        self.compute_derivatives(t + hdt, hdt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False
        k2 = self.owned_copy(derivs, slot="k2")

        self.restore_state(state, state0, before_update=True)
        self.update_state(state, k2, hdt, t, hdt)
        self.after_state_update(t + hdt, hdt, state, derivs)
        self.compute_derivatives(t + hdt, hdt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False
        k3 = self.owned_copy(derivs, slot="k3")

        self.restore_state(state, state0, before_update=True)
        self.update_state(state, k3, dt, t, dt)
        self.current_time = t1
        self.after_state_update(t1, dt, state, derivs)
        self.compute_derivatives(t1, dt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False

        self.restore_state(state, state0, before_update=True)
        self.update_state(state, k1, dt / 6.0, t, dt)
        self.update_state(state, k2, dt / 3.0, t, dt)
        self.update_state(state, k3, dt / 3.0, t, dt)
        self.update_state(state, derivs, dt / 6.0, t, dt)
        self.after_state_update(t1, dt, state, derivs)
        self.post_step_finalize(t1, dt, state, derivs)
        self.enforce_boundaries(state, derivs)
        self.finish_step(t, dt)
        return True
