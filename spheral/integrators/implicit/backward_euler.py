"""BackwardEuler: the implicit theta method, solved Jacobian-free by Newton-Krylov."""

import time

import numpy as np

from ... import parallel
from ...boundaries.distributed import agreed
from ...errors import DomainError, NonFiniteError, PhysicsError, ValidationError
from .._params import Integer, Real, check
from .base import ImplicitIntegrator, RankVectors, Unevaluable

__all__ = ["BackwardEuler"]

_PARAMS = {
    "beta": Real(low=0.0, high=1.0, low_open=True),
    "max_iterations": Integer(low=1),
}
_PREDICTORS = ("crank-nicolson", "forward-euler", "none")
_PRECONDITIONERS = ("jacobian", "none")
# finite stand-in for "no relative step tolerance": scipy divides the first (infinite)
# Newton step by it, and inf/inf would warn
_BIG = float(np.finfo(np.float64).max)


# the fill-reducing ordering of the preconditioner's LU: minimum degree on A^T + A, for the
# structurally symmetric matrices of pair physics (on the 2D conduction scene at 10^4 nodes
# the factorization takes 0.49 s against COLAMD's 2.7 s, with 5.2e6 factor entries against
# 6.7e6)
_ORDERING = "MMD_AT_PLUS_A"


class BackwardEuler(ImplicitIntegrator):
    """Implicit theta method for the independent state (Spheral's BackwardEulerIntegrator).

    Solves for the end-of-step independent state :math:`x` (the fields of independent
    policies, serialized) such that

    .. math::

        F(x) = x - x_0 - \\Delta t\\,\\big((1-\\beta) f_0 + \\beta f(x)\\big) = 0,

    with :math:`f_0` the derivatives at the beginning state. A residual evaluation
    deserializes :math:`x` into the state, updates the dependent state with
    ``State.update(..., dependent_only=True)``, refreshes ghosts, runs the post-update
    hooks and evaluates the derivatives at :math:`t + \\Delta t`. The beginning state is
    then restored and advanced with the solved derivatives (:math:`\\beta \\Delta t`) and
    :math:`f_0` (:math:`(1-\\beta)\\Delta t`) through the policies.

    Parameters
    ----------
    db, packages, **time_controls
        As for :class:`~spheral.integrators.Integrator`.
    beta : float, optional
        Implicitness in (0, 1]: 1 is backward Euler (default), 0.5 Crank-Nicolson.
    rtol, atol : float, optional
        Convergence when :math:`|F_i| \\le \\mathrm{atol} + \\mathrm{rtol}\\, m_i` for
        every component, :math:`m_i` the largest magnitude of component :math:`i`'s field
        at the beginning of the step (of its explicit increment if the field is all zero);
        ``rtol > 0``. Defaults 1e-10 and 0.
    max_iterations : int, optional
        Newton iterations per solve (default 10, as Spheral's BackwardEuler before it
        took KINSOL); more is a failed solve, retried with a smaller dt: on the Sod tube
        (100 nodes) 10 against 50 takes the evaluations from 82k to 15k.
    predictor : {"crank-nicolson", "forward-euler", "none"}, optional
        Initial guess: Spheral's forward-Euler-then-Crank-Nicolson estimate (default), the
        forward-Euler estimate, or the beginning state.
    preconditioner : {"jacobian", "none"}, optional
        Preconditioner of the Krylov solves: the sparse LU of :math:`I - \\beta\\Delta t J`,
        :math:`J` the packages' ``Physics.implicit_jacobian`` (default; the identity where
        no package offers one), or none. ``stats["newton_iterations"]`` and
        ``stats["krylov_iterations"]`` count the iterations.
    max_allowed_dt_multiplier : float, optional
        As for :class:`ImplicitIntegrator`.

    Notes
    -----
    First order for :math:`\\beta = 1` and L-stable: on :math:`\\dot y = -\\lambda y` a step
    multiplies :math:`y` by :math:`1/(1 + \\lambda\\Delta t)`, whatever :math:`\\lambda
    \\Delta t`. Deliberate change: Spheral solves :math:`F = 0` with SUNDIALS'
    KINSOL, which scikit-sundae does not offer; here it is
    :func:`scipy.optimize.newton_krylov` (Jacobian-free Newton-Krylov, LGMRES inner
    solver; Knoll & Keyes 2004, J. Comput. Phys. 193, 357). The explicit start-up
    cycles and the multiplier's law are those of :class:`ImplicitIntegrator`. Spheral
    ``src/Integrator/BackwardEuler.cc``,
    ``ImplicitIntegrationVectorOperator.cc``.

    Examples
    --------
    >>> integ = sph.integrators.BackwardEuler(db, [diffusion], beta=1.0)  # doctest: +SKIP
    >>> integ.step(max_time=1.0)                                          # doctest: +SKIP
    True
    """

    order = 1
    derivative_evaluations_per_step = None

    def __init__(self, db, packages=(), *, beta=1.0, rtol=1e-10, atol=0.0,
                 max_iterations=10, predictor="crank-nicolson", preconditioner="jacobian",
                 **kwargs):
        super().__init__(db, packages, rtol=rtol, atol=atol, **kwargs)
        owner = type(self).__name__
        self.beta = check(owner, "beta", beta, _PARAMS)
        self.max_iterations = check(owner, "max_iterations", max_iterations, _PARAMS)
        if predictor not in _PREDICTORS:
            raise ValidationError(
                f"{owner}: parameter 'predictor' must be one of {_PREDICTORS}, got {predictor!r}")
        self.predictor = predictor
        if preconditioner not in _PRECONDITIONERS:
            raise ValidationError(
                f"{owner}: parameter 'preconditioner' must be one of {_PRECONDITIONERS}, got "
                f"{preconditioner!r}")
        self.preconditioner = preconditioner

    def _implicit_step(self, max_time, state, derivs):
        t = self.current_time
        beta = self.beta
        self.pre_step_initialize(state, derivs)
        dt = self.select_step_dt(max_time, state, derivs)
        t1 = self.step_end_time(t, dt)

        self.compute_derivatives(t, dt, state, derivs)
        state0 = self.stage_snapshot(state)
        derivs0 = self.owned_copy(derivs)
        pairs = self.independent_policies(state)
        x0 = self.serialize_independent(state, pairs)
        f0 = self.serialize_derivatives(state, derivs0, pairs)
        domain = self._domain
        with agreed(None if domain is None else domain.comm, lambda r, what: NonFiniteError(
                f"{self.name}: the derivatives on MPI rank {r} are not finite: {what}")):
            self._check_finite(state, pairs, f0)
        # a divided problem solves for the unknowns of every rank together
        ranks = None if domain is None else RankVectors(domain.comm, state, pairs)
        unknowns = x0.size if ranks is None else ranks.size
        self.current_time = t1

        # the Spheral predictor (forward Euler, then Crank-Nicolson) as initial guess
        guess = x0
        if self.predictor != "none" and unknowns:
            try:
                self.update_state(state, derivs0, dt, t, dt)
                self.after_state_update(t1, dt, state, derivs)
                if self.predictor == "crank-nicolson":
                    self.compute_derivatives(t1, dt, state, derivs)
                    self.restore_state(state, state0)
                    self.update_state(state, derivs0, 0.5 * dt, t, 0.5 * dt)
                    self.update_state(state, derivs, 0.5 * dt, t + 0.5 * dt, 0.5 * dt)
                    self.after_state_update(t1, dt, state, derivs)
                guess = self.serialize_independent(state, pairs)
            except (NonFiniteError, DomainError):  # a bad explicit estimate: start from x0
                self.restore_state(state, state0)

        if unknowns:
            if not self._solve(t, dt, state, derivs, pairs, x0, f0, guess, ranks):
                return False
        else:  # nothing implicit: the derivatives at the end state close the step
            self.compute_derivatives(t1, dt, state, derivs)

        # advance the beginning state with the solved derivatives, through the step's own
        # policies (the compatible energy, where the solve used its implicit form)
        self.restore_state(state, state0)
        self._explicit_policies(state)
        self.update_state(state, derivs, beta * dt, t, dt)
        if beta < 1.0:
            self.update_state(state, derivs0, (1.0 - beta) * dt, t, dt)
        self.after_state_update(t1, dt, state, derivs)
        self.post_step_finalize(t1, dt, state, derivs)
        self.enforce_boundaries(state, derivs)
        self.num_implicit_steps += 1
        self.finish_step(t, dt)
        return True

    def _solve(self, t, dt, state, derivs, pairs, x0, f0, guess, ranks=None):
        """Solve F(x) = 0; on success the state is at the solution and ``derivs`` holds
        the derivatives there. Returns False if the solve failed.

        On a divided problem (``ranks``, a :class:`RankVectors`) the solver runs on every
        rank over the unknowns of all ranks, and each residual is evaluated on every rank's
        own nodes and gathered: the same iterates on every rank, the ranks' residual
        evaluations together."""
        beta = self.beta
        t1 = self.current_time
        whole = (lambda v: v) if ranks is None else ranks.whole
        # Newton-Krylov on u = (x - x0) / w and G = F / w, both O(1) whatever the units:
        # w = m + atol / rtol per field, so |G_i| <= rtol  <=>  |F_i| <= atol + rtol m
        w = self._weights(state, pairs, x0, dt * f0)
        base = x0 + dt * (1.0 - beta) * f0
        at = {"u": None}       # where the state and derivs currently are
        known = {}             # residuals known without evaluation: start point only
        spent = [0.0]

        def evaluate(u):
            r0 = time.perf_counter()
            x = x0 + w * (u if ranks is None else ranks.mine(u))
            try:
                f = self.evaluate_candidate(x, t, t1, dt, state, derivs, pairs)
            except Unevaluable:
                if ranks is None:
                    raise
                f = np.full(x0.size, np.nan)   # every rank learns of it from the residual
            g = whole((x - base - dt * beta * f) / w)
            self._last_residual = (g, pairs, state, ranks)
            spent[0] += time.perf_counter() - r0
            if not np.all(np.isfinite(g)):
                raise Unevaluable("the residual is not finite")
            at["u"] = np.array(u, copy=True)
            return g

        def residual(u):
            g = known.pop(u.tobytes(), None)
            return evaluate(u) if g is None else g

        # start from the predictor if its residual beats the beginning state's, which is
        # known exactly (f(x0) = f0): a poor explicit estimate of a stiff step would
        # otherwise send Newton far away
        g0 = whole((x0 - base - dt * beta * f0) / w)
        u0 = np.zeros_like(g0)
        start, g_start = u0, g0
        has_guess = guess is not x0
        if ranks is not None:           # a guess on every rank, or none
            has_guess = bool(parallel.allreduce_min(int(has_guess or x0.size == 0)))
        if has_guess:
            u_guess = whole((guess - x0) / w)
            try:
                g_guess = evaluate(u_guess)
            except Unevaluable:
                g_guess = None
            if g_guess is not None and np.max(np.abs(g_guess)) <= np.max(np.abs(g0)):
                start, g_start = u_guess, g_guess
        known[start.tobytes()] = g_start

        # scipy.optimize costs ~0.3 s to import: pay it only when an implicit solve runs
        from scipy.optimize import NoConvergence, newton_krylov

        s0 = time.perf_counter()
        spent[0] = 0.0
        stats = self.stats
        self._solver_error = None
        self._last_residual = None
        self._package_residuals = None

        def newton(x, f):
            stats["newton_iterations"] += 1

        # the preconditioner of the Krylov solves, applied once per Krylov iteration (which
        # it counts): a solve with I - beta dt J of the packages' implicit_jacobian, or 1
        # (a divided problem: the matrix of the whole problem on every rank, over the
        # whole vectors)
        solve = (self._preconditioner(state, derivs, pairs, beta * dt, ranks)
                 if self.preconditioner == "jacobian" else None)

        def precondition(v):
            stats["krylov_iterations"] += 1
            return v if solve is None else solve(np.asarray(v, dtype=np.float64).reshape(-1))

        from scipy.sparse.linalg import LinearOperator
        M = LinearOperator((u0.size, u0.size), matvec=precondition, dtype=np.float64)

        try:
            with np.errstate(all="ignore"):
                u = newton_krylov(residual, start, f_tol=self.rtol, x_rtol=_BIG,
                                  maxiter=self.max_iterations, method="lgmres",
                                  line_search="armijo", callback=newton, inner_M=M)
        except (NoConvergence, Unevaluable, OverflowError, FloatingPointError, ValueError,
                np.linalg.LinAlgError) as exc:
            # every way the solve can fail (OverflowError in the line search, say) is a
            # failed try: the base restores the state and retries with a smaller dt
            if not isinstance(exc, (NoConvergence, Unevaluable)):
                self._solver_error = f"{type(exc).__name__}: {exc}"
            self._package_residuals = self._package_report(state)
            return False
        finally:
            self.stats["phase_seconds"]["solver"] += time.perf_counter() - s0 - spent[0]
        u = np.asarray(u, dtype=np.float64).reshape(u0.shape)
        if at["u"] is None or not np.array_equal(at["u"], u):
            try:
                evaluate(u)  # the state and derivatives at the solution itself
            except Unevaluable:
                return False
        return True

    def _preconditioner(self, state, derivs, pairs, bdt, ranks=None):
        """A solve with ``I - bdt J`` over the serialized unknowns (sparse LU), ``J`` the
        sum of the packages' ``implicit_jacobian`` blocks (the identity for the fields no
        package offers one for), or None when none is offered. The unknowns and the
        residual share the scaling w of one field, which a block within it leaves as is.

        On a divided problem (``ranks``) every rank gives its rows, with the columns of
        other ranks' nodes where a block has them (ghost columns, by
        ``DistributedBoundary.ghost_sources``), and factors the whole problem's matrix: the
        solve is over whole vectors, the serial one but for round-off."""
        from scipy import sparse
        from scipy.sparse.linalg import splu

        # the columns a block may have: the internal nodes' (n), or every row's (wide)
        widths = {}
        for key, pol in pairs:
            n = pol.serial_size(key, state)
            nl = getattr(state[key], "node_list", None)
            comps = n // nl.n_internal if nl is not None and nl.n_internal else 1
            widths[key] = (n, n if nl is None else nl.num_nodes * comps)
        blocks = {}
        for p in self._packages:
            jac = p.implicit_jacobian(self.db, state, derivs, self._boundaries)
            for key, Jk in (jac or {}).items():
                n, wide = widths.get(key, (None, None))
                if n is not None and Jk.shape[0] == n:
                    # one form per field: the internal columns alone on an undivided
                    # problem (the others stand for nothing else), every row's divided
                    if ranks is None and Jk.shape[1] == wide:
                        Jk = Jk.tocsr()[:, :n]
                    elif ranks is not None and Jk.shape[1] == n and wide > n:
                        Jk = Jk.tocsr(copy=True)
                        Jk.resize((n, wide))
                blocks[key] = Jk if key not in blocks else blocks[key] + Jk
        if ranks is not None:
            return self._whole_preconditioner(state, pairs, bdt, ranks, blocks)
        if not blocks:
            return None
        parts = []
        for key, pol in pairs:
            n = pol.serial_size(key, state)
            Jk = blocks.get(key)
            eye = sparse.identity(n, format="csc")
            parts.append(eye if Jk is None or Jk.shape != (n, n) else eye - bdt * Jk)
        A = sparse.block_diag(parts, format="csc")
        try:
            return splu(A, permc_spec=_ORDERING).solve
        except RuntimeError:         # singular: no preconditioner for this solve
            return None

    def _whole_preconditioner(self, state, pairs, bdt, ranks, blocks):
        from scipy import sparse
        from scipy.sparse.linalg import splu

        if not parallel.allreduce_max(int(bool(blocks))):
            return None
        domain = self._domain
        rows, cols, vals = [], [], []
        at = 0
        for k, (key, pol) in enumerate(pairs):
            n = pol.serial_size(key, state)
            mine = ranks.index[at:at + n]
            at += n
            rows.append(mine)
            cols.append(mine)
            vals.append(np.ones(n))
            Jk = blocks.get(key)
            if Jk is None or Jk.shape[0] != n:
                continue
            # the place of every row's values (_preconditioner gave each block every
            # row's columns): this rank's nodes, and the nodes other ranks' ghosts stand
            # for; -1 for the ghosts of walls, whose columns stand for nothing else
            nl = state[key].node_list
            gids = np.full(nl.num_nodes, -1, dtype=np.int64)
            gids[:nl.n_internal] = nl.global_ids
            gids[domain.ghost_nodes(nl)] = domain.ghost_sources(nl)
            known = gids >= 0
            place = np.where(known[:, None], ranks.column_of(k, np.where(known, gids, 0)),
                             -1).reshape(-1)
            if Jk.shape[1] != place.size:
                continue
            J = Jk.tocoo()
            c = place[J.col]
            keep = c >= 0
            rows.append(mine[J.row[keep]])
            cols.append(c[keep])
            vals.append(-bdt * J.data[keep])
        mine = (np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))
        every = ranks.comm.allgather(mine)
        A = sparse.csc_matrix((np.concatenate([e[2] for e in every]),
                               (np.concatenate([e[0] for e in every]),
                                np.concatenate([e[1] for e in every]))),
                              shape=(ranks.size, ranks.size))
        try:
            return splu(A, permc_spec=_ORDERING).solve
        except RuntimeError:         # singular (on every rank alike)
            return None

    def _residual_report(self):
        """Where the last residual of a failed solve was largest: its size (in units of
        the field's scale, the convergence measure), field, node list and node."""
        last = getattr(self, "_last_residual", None)
        if last is None:
            return ""
        g, pairs, state, ranks = last
        if g.size == 0:
            return ""
        k = int(np.argmax(np.abs(g)))
        where = None
        if ranks is not None:                   # the whole problem's, in global ids
            seg, gid = ranks.locate(k)
            where = f"{pairs[seg][0]!r} at the node of global id {gid}"
        else:
            k0 = 0
            for key, p in pairs:
                n = p.serial_size(key, state)
                if k < k0 + n:
                    per_node = max(1, n // max(1, state[key].node_list.n_internal))
                    where = f"{key!r} at node {(k - k0) // per_node}"
                    break
                k0 += n
        out = "" if where is None else (
            f"; the largest residual, {float(np.abs(g[k])):.3g} of the field's scale "
            f"(rtol={self.rtol!r}), is in {where}")
        return out + (getattr(self, "_package_residuals", None) or "")

    def _package_report(self, state):
        """The packages' own measure of the last iterate against the beginning of the step
        (``Physics.max_residual``), the largest: taken when a solve fails, while the state
        is at that iterate."""
        worst = None
        for pkg in self._packages:
            try:
                r = pkg.max_residual(self.db, state, self._state0, self.rtol)
            except PhysicsError:        # a package without implicit support
                continue
            r, why = r if isinstance(r, tuple) else (r, "")
            if worst is None or float(r) > worst[0]:
                worst = (float(r), pkg.label(), why)
        if self._domain is not None:
            # every rank's failed solve reports the largest over the ranks (a collective
            # call: the solve fails on every rank alike)
            said = [w for w in self._domain.comm.allgather(worst) if w is not None]
            worst = max(said, key=lambda w: w[0]) if said else None
        if worst is None:
            return ""
        return f"; largest package residual {worst[0]:.3g} from {worst[1]!r} ({worst[2]})"

    def _failure_reason(self):
        solve = (f"the nonlinear solve did not reach rtol={self.rtol!r}, atol={self.atol!r} "
                 f"within {self.max_iterations} iterations")
        err = getattr(self, "_solver_error", None)
        if err:
            solve += f" (the solver raised {err})"
        solve += self._residual_report()
        if self._failure_cause is None:
            return solve
        # a candidate the solve tried was not finite: name the field that was
        return f"{solve}; {super()._failure_reason()}"


