"""The artificial viscosity checked independently of the pair-loop reference: two nodes
approaching head-on, whose rates SPH.evaluate_derivatives must give in closed form, and
the linear response of those rates to Cl and Cq (a coefficient scaled by the wiring, say
Cq x 0.5, fails here)."""

import numpy as np
import pytest

import spheral as sph
from spheral.physics.viscosity import MonaghanGingoldViscosity
from spheral.field_names import HydroFieldNames as HFN

H_LEN = 0.5      # smoothing length of both nodes
D = 0.5          # their separation
U = 0.3          # each moves towards the other at U
MASS = 0.7
RHO = 1.3


def _rates(Cl, Cq, eps, eps2=1e-2):
    """Hydro acceleration and energy rate of both nodes from the package itself."""
    kernel = sph.kernels.CubicSpline(1)
    nodes = sph.FluidNodeList("gas", n=2, dim=1, eos=sph.GammaLawGas(5.0 / 3.0),
                              kernel_extent=kernel.kernel_extent)
    nodes.position.values[:, 0] = (0.0, D)
    nodes.velocity.values[:, 0] = (U, -U)
    nodes.mass[:] = MASS
    nodes.mass_density[:] = RHO
    nodes.specific_thermal_energy[:] = eps
    nodes.H.values[...] = 1.0 / H_LEN
    db = sph.DataBase([nodes])
    Q = MonaghanGingoldViscosity(Cl=Cl, Cq=Cq, epsilon2=eps2)
    hydro = sph.SPH(db, kernel, Q=Q, gradh=False, compatible_energy=False,
                    density_update="integrate", h_update="fixed")
    packages = hydro.pre_subpackages() + [hydro] + hydro.post_subpackages()
    hydro.initialize_problem_startup(db)
    db.update_connectivity_map()
    state = sph.State(db, packages)
    derivs = sph.StateDerivatives(db, packages)
    derivs.zero()
    for p in packages:
        p.evaluate_derivatives(0.0, 1e-3, db, state, derivs)
    a = derivs[HFN.hydro_acceleration + "|gas"].values[:, 0].copy()
    e = derivs[HFN.delta_specific_thermal_energy + "|gas"].values.copy()
    return a, e, hydro.pressure(nodes).values.copy(), hydro.sound_speed(nodes).values.copy(), kernel


def _closed_form(Cl, Cq, eps, eps2=1e-2):
    """Monaghan & Gingold (1983) Pi in Spheral's form, for the pair by hand."""
    _, _, P, c, kernel = _rates(Cl, Cq, eps, eps2)
    eta = D / H_LEN                           # |H r| of both nodes
    dw = float(kernel.grad_w(np.array([eta]))[0])
    # node 0 at x = 0, node 1 at x = D: r = x0 - x1 = -D, grad_{x0} W = w'(eta) / h^2 sgn(r)
    gW0 = dw / H_LEN ** 2 * -1.0
    vij = 2.0 * U                             # v0 - v1
    mu = vij * (-eta) / (eta * eta + eps2)    # v_ij . H r / (|H r|^2 + eps^2) < 0
    Pi = (-Cl * c[0] * mu + Cq * mu * mu) / RHO
    Pt = P[0] / RHO ** 2
    a0 = -MASS * 2.0 * (Pt + 0.5 * Pi) * gW0  # both nodes' terms equal by symmetry
    e0 = MASS * (Pt + 0.5 * Pi) * vij * gW0
    return a0, e0, Pi


@pytest.mark.parametrize("Cl,Cq,eps", [(0.0, 2.0, 0.0), (1.5, 0.0, 0.8), (1.0, 1.0, 0.8)])
def test_head_on_pair_matches_the_closed_form(Cl, Cq, eps):
    a, e, *_ = _rates(Cl, Cq, eps)
    a0, e0, Pi = _closed_form(Cl, Cq, eps)
    assert Pi > 0.0                           # approaching: the viscosity acts
    assert a[0] == pytest.approx(a0, rel=1e-12)
    assert a[1] == pytest.approx(-a0, rel=1e-12)      # equal masses: equal and opposite
    assert a0 < 0.0                           # node 0 moves right and is slowed
    assert e[0] == pytest.approx(e0, rel=1e-12) and e[1] == pytest.approx(e0, rel=1e-12)
    assert e0 > 0.0                           # the viscosity heats


def test_rates_are_linear_in_Cq_and_Cl():
    """Cold gas (c = 0, P = 0): the acceleration is proportional to Cq. Hot gas with Cq = 0:
    the viscous part (rate minus its Cl = 0 value) is proportional to Cl."""
    a1, e1, *_ = _rates(0.0, 1.0, 0.0)
    a2, e2, *_ = _rates(0.0, 2.0, 0.0)
    assert np.all(a1 != 0.0)
    np.testing.assert_allclose(a2, 2.0 * a1, rtol=1e-13)
    np.testing.assert_allclose(e2, 2.0 * e1, rtol=1e-13)
    base, ebase, *_ = _rates(0.0, 0.0, 0.8)
    b1, f1, *_ = _rates(1.0, 0.0, 0.8)
    b3, f3, *_ = _rates(3.0, 0.0, 0.8)
    assert np.all(b1 != base)
    np.testing.assert_allclose(b3 - base, 3.0 * (b1 - base), rtol=1e-10)
    np.testing.assert_allclose(f3 - ebase, 3.0 * (f1 - ebase), rtol=1e-10)


def test_receding_pair_feels_no_viscosity():
    """Separating nodes (mu > 0): Monaghan-Gingold is off, only the pressure acts."""
    global U
    U, saved = -U, U
    try:
        a, _, *_ = _rates(2.0, 2.0, 0.8)
        b, _, *_ = _rates(0.0, 0.0, 0.8)
    finally:
        U = saved
    np.testing.assert_array_equal(a, b)
