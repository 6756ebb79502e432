"""CVODEIntegrator: SUNDIALS' variable-order BDF with error control over the serialized state."""

import time

import numpy as np

from ... import parallel
from ...errors import IntegratorError, ValidationError
from .._params import Integer, check
from .base import ImplicitIntegrator, Unevaluable

__all__ = ["CVODEIntegrator"]

_PARAMS = {
    "max_num_steps": Integer(low=1),
    "krylov_dim": Integer(low=1),
    "max_order": Integer(low=1),
}
_METHODS = {"BDF": 5, "Adams": 12}          # CVODE's largest order of each method
_LINSOLVERS = ("gmres", "bicgstab", "tfqmr", "dense")
# CVODE refuses an output time closer to the start than a few units of round-off
_ROUNDOFF_SPAN = 64.0 * np.finfo(np.float64).eps


def _cvode_class():
    try:
        from sksundae.cvode import CVODE
    except ImportError as exc:
        raise IntegratorError(
            "CVODEIntegrator needs scikit-sundae (SUNDIALS' CVODE): install it with "
            "pip install 'pyspheral[implicit]'") from exc
    return CVODE


class CVODEIntegrator(ImplicitIntegrator):
    r"""SUNDIALS' CVODE (through scikit-sundae) over the independent state.

    Each step integrates :math:`\dot x = f(t, x)` for the independent state :math:`x` (the
    fields of independent policies, serialized as for
    :class:`~spheral.integrators.BackwardEuler`) from :math:`t` to :math:`t + \Delta t`
    with CVODE's variable-order, variable-step BDF (or Adams) method and its own local
    error control. One evaluation of :math:`f` deserializes the candidate :math:`x` into
    the state, updates the dependent state (``State.update(..., dependent_only=True)``),
    refreshes ghosts, runs the post-update hooks and evaluates the derivatives at CVODE's
    time. The step's :math:`\Delta t` is the implicit one of
    :class:`~spheral.integrators.ImplicitIntegrator` (explicit votes times a growing
    multiplier, bounded by the implicit votes); inside it CVODE takes as many internal
    steps as its tolerances need, and never passes the end of the step (``tstop``).

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`~spheral.integrators.Integrator`.
    method : {"BDF", "Adams"}, optional
        BDF (default; stiff problems) or Adams-Moulton (non-stiff).
    rtol : float, optional
        CVODE's relative tolerance (default 1e-6; CVODE advises 1e-15 to 1e-3).
    atol : float, optional
        Absolute tolerance added to the field scale (default 0), see Notes.
    linsolver : {"gmres", "bicgstab", "tfqmr", "dense"}, optional
        Linear solver of the Newton iteration. The Krylov solvers (default GMRES) are
        Jacobian-free: CVODE approximates Jacobian-vector products by difference
        quotients of :math:`f`; "dense" builds the Jacobian by finite differences (one
        evaluation per unknown, for small systems only).
    krylov_dim : int, optional
        Krylov basis size of the iterative solvers (default 5, CVODE's).
    max_order : int, optional
        Largest order (default: the method's largest, 5 for BDF, 12 for Adams).
    max_num_steps : int, optional
        Internal steps allowed within one step (default 500); more fails the try, which
        is retried with a smaller dt.
    max_allowed_dt_multiplier : float, optional
        As for :class:`ImplicitIntegrator`.

    Notes on the counters: ``stats["solver_rhs_evaluations"]`` counts every call CVODE
    makes of the right-hand side, ``stats["solver_steps"]`` its internal steps, counted
    as the calls at a time later than any before in the step (scikit-sundae does not
    report CVODE's own step count; an internal step whose error test fails and is
    retried shorter is not counted again).

    Raises
    ------
    ValidationError
        An option outside its allowed values.
    IntegratorError
        Stepping without scikit-sundae installed (``pip install 'pyspheral[implicit]'``),
        or under MPI with more than one rank: scikit-sundae's CVODE has serial vectors
        only (:class:`~spheral.integrators.BackwardEuler` runs divided).

    Notes
    -----
    The absolute tolerance of component :math:`i` is
    :math:`\mathrm{atol} + \mathrm{rtol}\, m_i`, :math:`m_i` the largest magnitude of the
    component's field at the start of the step (of its explicit increment where the field
    is all zero): CVODE's weighted RMS error norm then measures every field in its own
    units, and a field that passes through zero (a velocity) is not asked for an absolute
    zero. The accuracy is set by the tolerances, not by :math:`\Delta t`; the class
    attribute ``adaptive`` says so, and ``order`` (1) is only the lowest order CVODE's BDF
    starts with. Dependent state that replaces itself from derivatives (an ideal H, say) is
    updated at the end from the last evaluation CVODE made, which lies within its final
    internal step. SUNDIALS writes a line to standard error when a try fails. Hindmarsh et
    al. (2005), ACM Trans. Math. Softw. 31, 363 (SUNDIALS); Kidger et al., scikit-sundae.

    Examples
    --------
    >>> integ = sph.integrators.CVODEIntegrator(db, [diffusion], rtol=1e-8)  # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                             # doctest: +SKIP
    True
    """

    order = 1
    adaptive = True
    derivative_evaluations_per_step = None

    def __init__(self, db, packages=(), *, method="BDF", rtol=1e-6, atol=0.0,
                 linsolver="gmres", krylov_dim=5, max_order=None, max_num_steps=500,
                 **kwargs):
        _cvode_class()       # a missing scikit-sundae is an error here, before any set-up
        super().__init__(db, packages, rtol=rtol, atol=atol, **kwargs)
        owner = type(self).__name__
        if method not in _METHODS:
            raise ValidationError(
                f"{owner}: parameter 'method' must be one of {list(_METHODS)}, got {method!r}")
        if linsolver not in _LINSOLVERS:
            raise ValidationError(
                f"{owner}: parameter 'linsolver' must be one of {list(_LINSOLVERS)}, got "
                f"{linsolver!r}")
        self.method = method
        self.linsolver = linsolver
        self.krylov_dim = check(owner, "krylov_dim", krylov_dim, _PARAMS)
        top = _METHODS[method]
        self.max_order = top if max_order is None else check(owner, "max_order", max_order,
                                                             _PARAMS)
        if self.max_order > top:
            raise ValidationError(
                f"{owner}: parameter 'max_order' must be at most {top} for {method}, got "
                f"{self.max_order}")
        self.max_num_steps = check(owner, "max_num_steps", max_num_steps, _PARAMS)
        self.rhs_evaluations = 0     # CVODE's right-hand-side calls over accepted steps
        self._cvode_message = None

    def step(self, max_time):
        if parallel.size > 1:
            raise IntegratorError(
                f"{self.name} does not run under MPI with {parallel.size} ranks: "
                "scikit-sundae's CVODE has serial vectors only; BackwardEuler runs divided")
        return super().step(max_time)

    step.__doc__ = ImplicitIntegrator.step.__doc__

    def _implicit_step(self, max_time, state, derivs):
        CVODE = _cvode_class()
        t = self.current_time
        self.pre_step_initialize(state, derivs)
        dt = self.select_step_dt(max_time, state, derivs)
        t1 = self.step_end_time(t, dt)

        self.compute_derivatives(t, dt, state, derivs)
        pairs = self.independent_policies(state)
        x0 = self.serialize_independent(state, pairs)
        f0 = self.serialize_derivatives(state, derivs, pairs)
        self._check_finite(state, pairs, f0)
        self.current_time = t1

        if x0.size == 0:  # nothing to integrate: the derivatives at the end close the step
            self.compute_derivatives(t1, dt, state, derivs)
        elif t1 - t <= _ROUNDOFF_SPAN * max(abs(t), abs(t1)):
            # a step of round-off length (the rest of an interval the previous step did
            # not quite reach) is below what CVODE resolves; dt f0 is exact to round-off
            self.deserialize_independent(state, x0 + (t1 - t) * f0, pairs)
            self._explicit_policies(state, held_only=True)
            self.update_state(state, derivs, dt, t, dt, dependent_only=True)
        else:
            x1 = self._solve(CVODE, t, t1, dt, state, derivs, pairs, x0, f0)
            if x1 is None:
                return False
            self.deserialize_independent(state, x1, pairs)
            # the replacements held during the solve, from CVODE's last evaluation
            self._explicit_policies(state, held_only=True)
            self.update_state(state, derivs, dt, t, dt, dependent_only=True)
        self.after_state_update(t1, dt, state, derivs)
        self.post_step_finalize(t1, dt, state, derivs)
        self.enforce_boundaries(state, derivs)
        self.num_implicit_steps += 1
        self.finish_step(t, dt)
        return True

    def _solve(self, CVODE, t, t1, dt, state, derivs, pairs, x0, f0):
        """x(t1) from CVODE, or None when the try failed (the base restores the state)."""
        spent = [0.0]
        atol = self.rtol * self._weights(state, pairs, x0, dt * f0)

        stats = self.stats
        front = [t]            # the latest time CVODE evaluated: a new one is a new step

        def rhs(tt, y, yp):
            stats["solver_rhs_evaluations"] += 1
            if tt > front[0]:
                front[0] = tt
                stats["solver_steps"] += 1
            if tt == t and np.array_equal(y, x0):   # CVODE starts where f is known
                yp[:] = f0
                return
            r0 = time.perf_counter()
            f = self.evaluate_candidate(y, t, tt, dt, state, derivs, pairs)
            yp[:] = f
            spent[0] += time.perf_counter() - r0

        options = {"krylov_dim": self.krylov_dim} if self.linsolver != "dense" else {}
        solver = CVODE(rhs, method=self.method, rtol=self.rtol, atol=atol,
                       linsolver=self.linsolver, max_order=self.max_order,
                       max_num_steps=self.max_num_steps, **options)
        s0 = time.perf_counter()
        self._cvode_message = None
        try:
            with np.errstate(all="ignore"):
                solver.init_step(t, x0)
                result = solver.step(t1, tstop=t1)
        except Unevaluable:
            return None
        finally:
            self.stats["phase_seconds"]["solver"] += time.perf_counter() - s0 - spent[0]
        if not result.success:
            self._cvode_message = f"CVODE status {result.status}: {result.message}"
            return None
        y = np.asarray(result.y, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(y)):
            self._cvode_message = "CVODE returned a non-finite state"
            return None
        self.rhs_evaluations += int(result.nfev)
        return y

    def _failure_reason(self):
        why = self._cvode_message or "a state it evaluated was not finite"
        reason = f"CVODE did not reach the end of the step with rtol={self.rtol!r} ({why})"
        if self._failure_cause is None:
            return reason
        return f"{reason}; {super()._failure_reason()}"
