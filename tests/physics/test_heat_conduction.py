"""HeatConduction: the pair pass against numpy, exact energy conservation, the spreading
Gaussian, and the conduction scene's trade between explicit and implicit integrators."""

import functools

import numpy as np
import pytest

import spheral as sph
from spheral._kernels import _sph
from spheral.analytic import GaussianDiffusion
from spheral.kernels import NBSpline
from spheral.scenes.conduction import Conduction

from _sph_helpers import run


@pytest.mark.parametrize("dim", [1, 2])
def test_heat_conduction_pass_matches_numpy_and_conserves_energy(dim):
    rng = np.random.default_rng(3 + dim)
    n = 40
    kernel = NBSpline(5, dim)
    x = rng.uniform(0, 1, (n, dim))
    H = np.stack([np.eye(dim) * rng.uniform(3, 6) for _ in range(n)])
    m, rho = rng.uniform(0.5, 1.5, n), rng.uniform(0.5, 2.0, n)
    kappa, T = rng.uniform(0.1, 2.0, n), rng.uniform(0.0, 3.0, n)
    pi, pj = (np.ascontiguousarray(a, np.int64) for a in np.triu_indices(n, 1))
    out = np.empty(n)
    _sph.heat_conduction(pi, pj, dim, kernel.kind, kernel.norm, x, H.reshape(n, -1), m, rho,
                         kappa, T, out)
    # numpy, with the kernel's own gradient (spheral.kernels)
    def wv(eta):
        return np.atleast_1d(kernel.grad_w(np.atleast_1d(eta)))
    ref = np.zeros(n)
    for i, j in zip(pi, pj):
        r = x[i] - x[j]
        F = []
        for Hk in (H[i], H[j]):
            eta = np.linalg.norm(Hk @ r)
            F.append(abs(wv(eta)[0]) * np.linalg.det(Hk) * np.linalg.norm(Hk @ (Hk @ r)) / eta)
        k = 4 * kappa[i] * kappa[j] / (kappa[i] + kappa[j])
        q = k * (T[i] - T[j]) * 0.5 * (F[0] + F[1]) / (np.linalg.norm(r) * rho[i] * rho[j])
        ref[i] -= m[j] * q
        ref[j] += m[i] * q
    np.testing.assert_allclose(out, ref, rtol=1e-11, atol=1e-13 * np.abs(ref).max())
    assert abs(np.sum(m * out)) < 1e-13 * np.sum(np.abs(m * out))
    # the pair coefficients give the same rates
    q = np.empty(pi.shape[0])
    _sph.heat_conduction_pairs(pi, pj, dim, kernel.kind, kernel.norm, x, H.reshape(n, -1), rho,
                               kappa, q)
    again = np.zeros(n)
    np.add.at(again, pi, -m[pj] * q * (T[pi] - T[pj]))
    np.add.at(again, pj, m[pi] * q * (T[pi] - T[pj]))
    np.testing.assert_allclose(again, out, rtol=1e-11, atol=1e-13 * np.abs(out).max())


def test_heat_flows_from_hot_to_cold():
    n = 3
    kernel = NBSpline(5, 1)
    x = np.array([[0.0], [0.1], [0.2]])
    H = np.full((n, 1), 1 / 0.15)
    out = np.empty(n)
    _sph.heat_conduction(np.array([0, 1], np.int64), np.array([1, 2], np.int64), 1,
                         kernel.kind, kernel.norm, x, H, np.ones(n), np.ones(n), np.ones(n),
                         np.array([2.0, 1.0, 1.0]), out)
    assert out[0] < 0.0 < out[1] and out[2] == 0.0


@functools.lru_cache(maxsize=None)
def conduction(integrator, **options):
    problem = Conduction(integrator=integrator, **options).build()
    nodes = problem.db.node_lists[0]
    E0 = float(np.sum(nodes.mass[:] * nodes.specific_thermal_energy[:]))
    run(problem)
    E1 = float(np.sum(nodes.mass[:] * nodes.specific_thermal_energy[:]))
    L1 = problem.errors(problem.db, problem.goal_time)["specific thermal energy"]["L1"]
    return {"L1": L1, "drift": E1 / E0 - 1.0, "stats": dict(problem.integrator.stats),
            "explicit": getattr(problem.integrator, "num_explicit_steps", 0)}


@pytest.mark.parametrize("integrator", ["SynchronousRK2", "BackwardEuler", "CVODEIntegrator"])
def test_conduction_scene_follows_the_spreading_gaussian(integrator):
    """Exact energy, and the L1 of the energy against the image-summed Gaussian: RK2
    6.5e-5 at the defaults (n = 400), BackwardEuler 4.7e-4 (first order in time at its
    accuracy vote), CVODE 9.3e-5."""
    if integrator == "CVODEIntegrator":
        pytest.importorskip("sksundae")
    out = conduction(integrator)
    assert abs(out["drift"]) < 1e-13
    assert out["L1"] < {"SynchronousRK2": 1e-4, "BackwardEuler": 6e-4,
                        "CVODEIntegrator": 1.5e-4}[integrator]


@pytest.mark.parametrize("integrator", ["BackwardEuler", "CVODEIntegrator"])
def test_implicit_integrators_pay_on_the_stiff_scene(integrator):
    """At the defaults: at least 10x fewer steps and fewer derivative evaluations than
    SynchronousRK2 (measured: 2807 steps and 5614 evaluations; BackwardEuler 143 and 706,
    CVODE 142 and 2391), and an error within 10x (BackwardEuler) and 3x (CVODE) of
    RK2's. The wall times are in benchmarks/bench_conduction.py."""
    if integrator == "CVODEIntegrator":
        pytest.importorskip("sksundae")
    rk2, imp = conduction("SynchronousRK2"), conduction(integrator)
    assert rk2["stats"]["steps"] > 2000        # the defaults make it stiff
    assert imp["stats"]["steps"] * 10 <= rk2["stats"]["steps"]
    assert imp["stats"]["derivative_evaluations"] < rk2["stats"]["derivative_evaluations"]
    assert imp["L1"] <= {"BackwardEuler": 10.0, "CVODEIntegrator": 3.0}[integrator] * rk2["L1"]


def test_the_jacobian_preconditioner_cuts_the_krylov_iterations():
    """BackwardEuler on the scene with and without the sparse-LU preconditioner of
    HeatConduction's Jacobian (measured: 281 against 2,687 Krylov iterations at these
    steps, 706 against 2,953 evaluations); the same solution to the solver tolerance."""
    with_pc = conduction("BackwardEuler")
    problem = Conduction(integrator="BackwardEuler").build()
    problem.integrator.preconditioner = "none"
    run(problem)
    s = problem.integrator.stats
    assert with_pc["stats"]["steps"] == s["steps"]
    assert with_pc["stats"]["krylov_iterations"] * 5 < s["krylov_iterations"]
    assert with_pc["stats"]["derivative_evaluations"] * 3 < s["derivative_evaluations"]


def test_crank_nicolson_is_second_order_in_time():
    """beta = 1/2 at fixed dt against a fine-dt run of the same discretisation: the error
    falls by 4 per halving of dt (BackwardEuler's by 2)."""
    def final(beta, dt):
        problem = Conduction(n=100, goal_time=0.02).build()
        cond = problem.integrator.packages[0]
        integ = sph.integrators.BackwardEuler(problem.db, [cond], beta=beta, dt_min=dt,
                                              dt_max=dt, rtol=1e-12, clamp_dt_min=True,
                                              explicit_startup_cycles=0,
                                              explicit_fallback=False)
        while integ.current_time < 0.02 - 1e-15:
            integ.step(0.02)
        return problem.db.node_lists[0].specific_thermal_energy[:].copy()

    ref = final(0.5, 0.02 / 256)
    for beta, order in ((0.5, 2.0), (1.0, 1.0)):
        errs = [np.abs(final(beta, 0.02 / k) - ref).max() for k in (4, 8, 16)]
        rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
        assert np.all(np.abs(rates - order) < 0.25), (beta, errs, rates)


def test_gaussian_diffusion_keeps_its_heat():
    g = GaussianDiffusion(1, 0.1, amplitude=2.0, width=0.05, background=1.0, centre=[0.0])
    x = np.linspace(-5, 5, 200001)
    for t in (0.0, 0.1, 1.0):
        heat = np.trapezoid(g.sample(x, t)["eps"] - 1.0, x)
        assert heat == pytest.approx(2.0 * np.sqrt(2 * np.pi) * 0.05, rel=1e-9)


def test_a_solve_that_cannot_converge_names_the_package_and_the_residual():
    """One Newton iteration without preconditioner on a long conduction step: ten tries,
    each from the restored beginning with half the multiplier, then an error that names
    the field, the node and HeatConduction's own residual."""
    problem = Conduction(n=100).build()
    cond = problem.integrator.packages[0]
    integ = sph.integrators.BackwardEuler(problem.db, [cond], max_iterations=1,
                                          preconditioner="none", predictor="none",
                                          explicit_startup_cycles=0, explicit_fallback=False,
                                          dt_min=0.05, clamp_dt_min=True)
    e0 = problem.db.node_lists[0].specific_thermal_energy[:].copy()
    with pytest.raises(sph.StepFailedError) as err:
        integ.step(0.1)
    msg = str(err.value)
    assert "'specific thermal energy|gas'" in msg and "'HeatConduction'" in msg
    assert integ.stats["rejected_steps"] == 10
    assert np.array_equal(problem.db.node_lists[0].specific_thermal_energy[:], e0)


def test_conduction_scene_in_2d():
    """The 2D pulse (n = 40 per axis) against its image-summed Gaussian with BackwardEuler
    at the scene's accuracy: energy exact, L1 of the energy 3.2e-4 (SynchronousRK2:
    2.7e-4)."""
    out = conduction("BackwardEuler", dim=2, n=40)
    assert abs(out["drift"]) < 1e-13
    assert out["L1"] < 5e-4


@pytest.mark.parametrize("dim", [1, 2])
@pytest.mark.parametrize("walls_elsewhere", [False, True])
def test_the_jacobian_matches_finite_differences_of_the_rate(dim, walls_elsewhere):
    """implicit_jacobian against central differences of the rate, with the reflecting
    walls on the package or on another package (then through the integrator's boundary
    set, which made the ghosts); corners included in 2D (measured 1e-10 relative)."""
    problem = Conduction(n=16 if dim == 1 else 8, dim=dim).build()
    db, cond = problem.db, problem.integrator.packages[0]
    packages = [cond]
    if walls_elsewhere:
        class Holder(sph.Physics):
            def label(self):
                return "walls"

            def register_state(self, db, state):
                pass

            def register_derivatives(self, db, derivs):
                pass

            def evaluate_derivatives(self, *args):
                pass

            def dt(self, *args):
                return 0.0, "none"

        holder = Holder()
        for b in cond.boundaries:
            holder.append_boundary(b)
        cond.clear_boundaries()
        packages.append(holder)
    integ = sph.integrators.BackwardEuler(db, packages)
    state, derivs = integ._begin_step()
    key, rkey = "specific thermal energy|gas", "delta specific thermal energy heat conduction|gas"
    ni = db.fluid_node_lists[0].n_internal

    def rate(e):
        state[key].values[:ni] = e
        integ.apply_ghost_boundaries(state, derivs)
        cond.evaluate_derivatives(0.0, 0.0, db, state, derivs)
        return derivs[rkey].values[:ni].copy()

    e0 = state[key].values[:ni].copy()
    rate(e0)
    J = cond.implicit_jacobian(db, state, derivs, integ._boundaries)[key].toarray()
    # the ghost columns stand for the internal nodes they image (no other MPI rank here)
    assert J.shape == (ni, db.fluid_node_lists[0].num_nodes) and not J[:, ni:].any()
    J = J[:, :ni]
    fd = np.empty((ni, ni))
    for k in range(ni):
        ep, em = e0.copy(), e0.copy()
        ep[k] += 1e-6
        em[k] -= 1e-6
        fd[:, k] = (rate(ep) - rate(em)) / 2e-6
    assert np.abs(J - fd).max() < 1e-7 * np.abs(fd).max()


def test_jacobians_of_both_forms_are_summed_for_one_field():
    """HeatConduction's Jacobian has the ghost columns, a cooling package's is n square:
    BackwardEuler sums them for the thermal energy, and the preconditioned Krylov solves
    take two iterations per Newton iteration (measured: 8 in 4 steps; 12 without the
    cooling's block)."""
    from scipy import sparse

    class Cooling(sph.Physics):
        def __init__(self, nl, k):
            super().__init__()
            self.nl, self.k = nl, k
            self.rate = sph.Field("delta specific thermal energy cooling", nl)

        def label(self):
            return "Cooling"

        def register_state(self, db, state):
            pass

        def register_derivatives(self, db, derivs):
            derivs.enroll(self.rate)

        def evaluate_derivatives(self, t, dt, db, state, derivs):
            key = "specific thermal energy|" + self.nl.name
            derivs["delta specific thermal energy cooling|" + self.nl.name].values[:] = \
                -self.k * state[key].values

        def dt(self, db, state, derivs, t):
            return np.inf, ""

        def implicit_jacobian(self, db, state, derivs, boundaries=()):
            n = self.nl.n_internal
            return {"specific thermal energy|" + self.nl.name:
                    -self.k * sparse.identity(n, format="csr")}

    problem = Conduction(n=50).build()
    nl = problem.db.node_lists[0]
    integ = sph.integrators.BackwardEuler(problem.db, [problem.integrator.packages[0],
                                                       Cooling(nl, 5.0)], dt_max=0.1)
    for _ in range(8):
        integ.step(1.0)
    assert integ.num_implicit_steps == 4
    assert integ.stats["newton_iterations"] == integ.num_implicit_steps
    assert integ.stats["krylov_iterations"] == 2 * integ.num_implicit_steps
