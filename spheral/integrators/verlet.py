"""Verlet: velocity Verlet with time-centred positions (Monaghan 2005)."""

from ..field import Field
from ..field_names import HydroFieldNames as HFN
from .base import Integrator

__all__ = ["Verlet"]


class Verlet(Integrator):
    """Second-order, symplectic velocity Verlet (Spheral's VerletIntegrator).

    1. keep the beginning positions; 2. derivatives at the beginning state; 3. predict the
    midpoint by a half-step update; 4. keep an owned copy of the midpoint state; 5. centred
    end positions from the beginning positions and the midpoint velocity; 6. predict the
    end state by a further half step and override its positions with the centred ones;
    7. derivatives at the end state; 8. restore the midpoint state; 9. correct by a half
    step with the end derivatives, keeping the centred end positions.

    Positions are centred on every node list whose ``position`` is evolved by a policy
    and which registers a ``velocity``; other fields follow their policies.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`Integrator`.

    Notes
    -----
    For :math:`\\dot x = v,\\ \\dot v = a(x)` this is kick-drift-kick:

    .. math::

        v_{n+1/2} = v_n + \\tfrac{\\Delta t}{2} a(x_n), \\quad
        x_{n+1} = x_n + \\Delta t\\, v_{n+1/2}, \\quad
        v_{n+1} = v_{n+1/2} + \\tfrac{\\Delta t}{2} a(x_{n+1})

    symplectic in the absence of dissipation, so the energy error stays bounded. Fields
    other than positions get Heun's method (order 2). Monaghan, J. J. (2005), "Smoothed
    particle hydrodynamics", Rep. Prog. Phys. 68, 1703; Spheral ``src/Integrator/Verlet.cc``.

    Examples
    --------
    >>> integ = sph.integrators.Verlet(db, [hydro], dt_max=0.01)   # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                          # doctest: +SKIP
    True
    """

    order = 2
    derivative_evaluations_per_step = 2
    checks_dt = True

    @staticmethod
    def _centred_pairs(state):
        pairs = []
        for pos in state.fields(HFN.position):
            key = state.key(pos)
            vel = state.get(HFN.velocity + key[len(HFN.position):])
            if state.policy(key) is not None and isinstance(vel, Field):
                pairs.append((pos, vel))
        return pairs

    def _step(self, max_time, state, derivs):
        t = self.current_time
        self.pre_step_initialize(state, derivs)
        pairs = self._centred_pairs(state)
        x0 = [pos.values.copy() for pos, _ in pairs]
        dt = self.select_step_dt(max_time, state, derivs)
        hdt = 0.5 * dt
        t1 = self.step_end_time(t, dt)

        self.compute_derivatives(t, dt, state, derivs)
        # midpoint prediction
        self.update_state(state, derivs, hdt, t, dt)
        self.current_time = t + hdt
        self.enforce_boundaries(state, derivs)
        self.after_state_update(t + hdt, hdt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False
        state12 = self.owned_copy(state, slot="midpoint")

        # centred end positions from the midpoint velocity
        x1 = [x + dt * vel.values for x, (_, vel) in zip(x0, pairs)]
        self.update_state(state, derivs, hdt, t, dt)
        for (pos, _), x in zip(pairs, x1):
            pos.values[...] = x
        self.current_time = t1
        self.enforce_boundaries(state, derivs)
        self.after_state_update(t1, dt, state, derivs)
        self.compute_derivatives(t1, dt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False

        # correct the midpoint state with the end derivatives
        self.restore_state(state, state12)
        self.update_state(state, derivs, hdt, t + hdt, dt)
        for (pos, _), x in zip(pairs, x1):
            pos.values[...] = x
        self.enforce_boundaries(state, derivs)
        self.after_state_update(t1, dt, state, derivs)
        self.post_step_finalize(t1, dt, state, derivs)
        self.finish_step(t, dt)
        return True
