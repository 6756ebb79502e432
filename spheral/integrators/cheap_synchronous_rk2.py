"""CheapSynchronousRK2: midpoint RK2 that predicts the midpoint with last step's derivatives."""

import numpy as np

from .._kernels._registry import load_internal, save_internal
from .. import parallel
from ..boundaries.base import division_epoch
from ..field import Field
from ..field_names import KEY_SEPARATOR
from .base import Integrator

__all__ = ["CheapSynchronousRK2"]


class CheapSynchronousRK2(Integrator):
    """Midpoint RK2 with one derivative evaluation per step (Spheral's CheapSynchronousRK2Integrator).

    The midpoint predictor reuses the previous step's midpoint derivatives instead of
    evaluating derivatives at the beginning of the step; it runs with
    ``state.time_advance_only`` set, so replacement policies advance by increments. The
    midpoint derivatives then advance the beginning state by the full dt.

    The previous midpoint derivatives are kept by the integrator as an owned copy across
    steps (the StateDerivatives is rebuilt every step). On the first step, after
    :meth:`forget_history`, or when the registered derivatives changed, the predictor uses
    derivatives evaluated at the beginning state instead (one extra evaluation).

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`Integrator`.

    Notes
    -----
    .. math::

        y^{*} = y_n + \\tfrac{\\Delta t}{2} f_{n-1/2}, \\qquad
        f_{n+1/2} = f(t_n + \\tfrac{\\Delta t}{2}, y^{*}), \\qquad
        y_{n+1} = y_n + \\Delta t\\, f_{n+1/2}

    The predictor error is :math:`O(\\Delta t^2)`, so the step is still second order.
    Deliberate change: the dt check uses ``dt_check_frac`` (Spheral hard-codes
    0.5) and a rejection resets the clock. Spheral ``src/Integrator/CheapSynchronousRK2.cc``.

    Examples
    --------
    >>> integ = sph.integrators.CheapSynchronousRK2(db, [hydro], dt_max=0.01)   # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                          # doctest: +SKIP
    True
    """

    order = 2
    derivative_evaluations_per_step = 1
    checks_dt = True

    def __init__(self, db, packages=(), **time_controls):
        super().__init__(db, packages, **time_controls)
        self._midpoint = None        # {key: owned value} of the last accepted step
        self._midpoint_cycle = None  # current_cycle after that step
        self._midpoint_epoch = 0     # the DataBase's division epoch then

    # -- history ---------------------------------------------------------------------------
    def forget_history(self):
        """Drop the stored midpoint derivatives; the next step predicts from fresh ones."""
        self._midpoint = None
        self._midpoint_cycle = None

    def _remember(self, derivs):
        # the internal values of every derivative field, array and number, refilling the
        # arrays of the previous step in place (one compiled pass)
        self._midpoint = save_internal(derivs, self._midpoint or {}, Field)
        self._midpoint_cycle = self.current_cycle
        self._midpoint_epoch = 0 if self._domain is None else division_epoch(self.db)

    def _recall(self, derivs):
        """Load the stored midpoint derivatives into ``derivs``; False if they do not fit."""
        saved = self._midpoint
        fits = (saved is not None and self._midpoint_cycle == self.current_cycle
                and self._midpoint_epoch == (0 if self._domain is None
                                             else division_epoch(self.db)))
        numbers_left = load_internal(derivs, saved, Field) if fits else None
        ok = numbers_left is not None
        if self._domain is not None:
            # the ranks of a divided problem all recall, or none does: a rank alone
            # evaluating fresh derivatives would make exchanges the others do not (what a
            # rank loaded is then overwritten by that evaluation)
            ok = bool(parallel.allreduce_min(int(ok)))
        if not ok:
            return False
        for key in numbers_left:
            derivs.enroll(key, saved[key])
        return True

    def _node_arrays(self):
        # the stored midpoint derivatives over each node list, moved with the nodes when a
        # divided problem is divided again (numbers stay as they are)
        out = {}
        for key, v in (self._midpoint or {}).items():
            if isinstance(v, np.ndarray):
                out.setdefault(key.rpartition(KEY_SEPARATOR)[2], {})[key] = v
        return out

    def _set_node_arrays(self, carried):
        if self._midpoint is None:
            return
        for arrays in carried.values():
            self._midpoint.update(arrays)
        self._midpoint_epoch = division_epoch(self.db)      # they moved with the nodes

    def restart_state(self):
        """The stored midpoint derivatives, for restart files (bit-for-bit continuation)."""
        if self._midpoint is None:
            return {"has_midpoint": False}
        return {"has_midpoint": True, "midpoint_cycle": int(self._midpoint_cycle),
                # copies: the stored arrays are refilled in place by the next step
                "midpoint": {k: np.array(v, copy=True) for k, v in self._midpoint.items()}}

    def restore_restart_state(self, values):
        """Inverse of :meth:`restart_state`."""
        if not values.get("has_midpoint", False):
            self.forget_history()
            return
        self._midpoint = {k: (np.array(v, dtype=np.float64) if np.ndim(v) else float(v))
                          for k, v in values["midpoint"].items()}
        self._midpoint_cycle = int(values["midpoint_cycle"])
        # the restore gave this rank the nodes of its file (a divided problem): they are
        # the nodes the stored derivatives belong to
        self._midpoint_epoch = division_epoch(self.db)

    # -- the step ---------------------------------------------------------------------------
    def _step(self, max_time, state, derivs):
        t = self.current_time
        self.pre_step_initialize(state, derivs)
        if self._recall(derivs):
            self.initialize_derivatives(t, 0.0, state, derivs)
        else:
            self.compute_derivatives(t, 0.0, state, derivs)
        dt = self.select_step_dt(max_time, state, derivs)
        hdt = 0.5 * dt
        state0 = self.stage_snapshot(state)

        state.time_advance_only = True
        self.update_state(state, derivs, hdt, t, hdt)
        self.current_time = t + hdt
        self.after_state_update(t + hdt, hdt, state, derivs)
        self.compute_derivatives(t + hdt, hdt, state, derivs)
        if self.dt_check_rejects(max_time, state, derivs, dt):
            return False

        state.time_advance_only = False
        self.restore_state(state, state0, before_update=True)
        self.complete_full_update(state, derivs, t, dt)
        self._remember(derivs)
        return True
