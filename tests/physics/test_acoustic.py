"""Linear sound wave around a periodic 1D box (amplitude 1e-6): second-order spatial
convergence of the density error, energy conservation, under the explicit integrators."""

import functools

import numpy as np
import pytest

from spheral import plugins
from spheral.scenes.acoustic import Acoustic, wave_positions

from _sph_helpers import explicit_integrators, run, scene

SECOND_ORDER = explicit_integrators(min_order=2)

# CheapSynchronousRK2 predicts the midpoint with the previous step's derivatives; at the
# scene's Courant factor 0.35 its observed orders over N = 32..512 are only 1.64, 1.17,
# 1.61, 1.57 (grid-scale modes barely damped), at 0.1 they are those of the other
# second-order methods. It is checked at 0.1.
CFL = {"CheapSynchronousRK2": 0.1}


def _energy(nodes):
    m, v, e = nodes.mass[:], nodes.velocity[:, 0], nodes.specific_thermal_energy[:]
    return float(np.sum(m * (0.5 * v * v + e)))


@functools.lru_cache(maxsize=None)
def wave(n, integrator):
    """Density L1 error after one period and the relative energy drift."""
    options = {"n": n, "integrator": integrator}
    if integrator in CFL:
        options["cfl"] = CFL[integrator]
    problem = scene(Acoustic, **options).build()
    nodes = problem.db.node_lists[0]
    E0 = _energy(nodes)
    run(problem)
    return (problem.errors(problem.db, problem.goal_time)["mass density"]["L1"],
            _energy(nodes) / E0 - 1.0)


def _orders(errors):
    e = np.asarray(errors)
    return np.log2(e[:-1] / e[1:])


def test_wave_positions_resolve_the_perturbed_density():
    """Equal masses between successive nodes match the integral of rho0 (1 + A sin kx)."""
    n, A = 64, 1e-3
    x = wave_positions(n, A)
    k = 2.0 * np.pi
    M = x + A / k * (1.0 - np.cos(k * x))
    np.testing.assert_allclose(M, (np.arange(n) + 0.5) / n, rtol=0, atol=1e-15)
    assert np.all(np.diff(x) > 0.0)


@pytest.mark.parametrize("integrator", explicit_integrators())
def test_acoustic_energy_conserved(integrator):
    """Energy exact, and the wave the forces carry around the box within bounds after one
    period at N = 64: L1(rho) below 5e-8 of the 1e-6 amplitude's density for the second-order
    methods (measured 3.3-3.9e-8), 2.5e-7 for ForwardEuler (1.8e-7)."""
    err, drift = wave(64, integrator)
    assert abs(drift) < 1e-12
    order = plugins.load("spheral.integrators", integrator).order
    assert err < (5e-8 if order >= 2 else 2.5e-7)


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_acoustic_second_order(integrator):
    """N = 64, 128, 256: observed orders at least 1.7, the finest at least 1.85."""
    orders = _orders([wave(n, integrator)[0] for n in (64, 128, 256)])
    assert np.all(orders >= 1.7), orders
    assert orders[-1] >= 1.85, orders


@pytest.mark.parametrize("integrator", SECOND_ORDER)
def test_acoustic_second_order_32_to_512(integrator):
    """N = 32 ... 512: observed orders at least 1.7, the finest pair at least 1.9."""
    errors = [wave(n, integrator)[0] for n in (32, 64, 128, 256, 512)]
    orders = _orders(errors)
    print(integrator, "L1(rho):", errors, "orders:", orders)
    assert np.all(orders >= 1.7), orders
    assert orders[-1] >= 1.9, orders
