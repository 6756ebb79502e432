"""PredictorCorrector: Euler predictor, trapezoidal corrector (Monaghan 2000)."""

from ..field_names import HydroFieldNames as HFN
from .base import Integrator

__all__ = ["PredictorCorrector"]


class PredictorCorrector(Integrator):
    """Second-order predictor-corrector (Spheral's PredictorCorrectorIntegrator).

    1. derivatives at the beginning state, kept as an owned copy ``derivs0``;
    2. predictor: full Euler update to the end of the step;
    3. reject if the dt vote of the predicted state is below ``dt_check_frac * dt``;
    4. derivatives at the predicted end state;
    5. restore the beginning state, carrying the predicted ghost positions and H across
       (``copy_ghost_state``);
    6. half an update with ``derivs0``, then half with the end derivatives.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`Integrator`.

    Notes
    -----
    .. math::

        \\tilde y = y_n + \\Delta t\\, f(t_n, y_n), \\qquad
        y_{n+1} = y_n + \\tfrac{\\Delta t}{2}\\big(f(t_n, y_n) + f(t_{n+1}, \\tilde y)\\big)

    Order 2. Monaghan, J. J. (2000), "SPH without a tensile instability", J. Comput. Phys.
    159, 290; Spheral ``src/Integrator/PredictorCorrector.cc``.

    Examples
    --------
    >>> integ = sph.integrators.PredictorCorrector(db, [hydro], dt_max=0.01)   # doctest: +SKIP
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
        self.compute_derivatives(t, dt, state, derivs)
        state0 = self.stage_snapshot(state)
        derivs0 = self.owned_copy(derivs, slot="derivs0")

        # predictor to the end of the step
        self.update_state(state, derivs, dt, t, dt)
        t1 = self.step_end_time(t, dt)
        self.current_time = t1
        self.enforce_boundaries(state, derivs)
        self.after_state_update(t1, dt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False
        self.compute_derivatives(t1, dt, state, derivs)

        # corrector from the beginning state, keeping the predicted ghost positions and H
        ghosts = _ghost_position_and_h(state)
        self.restore_state(state, state0, before_update=True)
        for f, values in ghosts:
            f.ghost_values[...] = values
        self.update_state(state, derivs0, hdt, t, hdt)
        self.apply_ghost_boundaries(state, derivs)
        self.update_state(state, derivs, hdt, t + hdt, hdt)
        self.enforce_boundaries(state, derivs)
        self.after_state_update(t1, dt, state, derivs)
        self.post_step_finalize(t1, dt, state, derivs)
        self.finish_step(t, dt)
        return True


def _ghost_position_and_h(state):
    """(field, copy of its ghost values) for position and H fields that have ghosts."""
    out = []
    for name in (HFN.position, HFN.H):
        for f in state.fields(name):
            if f.node_list.n_ghost:
                out.append((f, f.ghost_values.copy()))
    return out
