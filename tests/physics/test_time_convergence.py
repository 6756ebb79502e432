"""Temporal self-convergence of every explicit integrator on an SPH problem.

A smooth pressure pulse with a standing velocity wave between two reflecting walls (ghost
refreshes every stage), 48 nodes, the density summed before every evaluation (the hooks
and their restore points), run to t = 0.12 at fixed dt = dt0, dt0/2, dt0/4 from the default
Courant step dt0, against a run at dt0/16. The error is the largest difference of position,
velocity and specific thermal energy; its observed order must be the method's.

What is measured here and why the smooth case has no viscosity and integrated H: the
ideal-H replacement relaxes H once per step, which is first order in dt for every method,
and the Monaghan-Gingold switch min(0, mu) is a kink that holds SynchronousRK4 to about 2;
the compatible-energy split weights switch with the sign of each pair's work, which leaves
SynchronousRK4 at orders -0.1 to 1.3, SynchronousRK2 1.75 then 0.6, PredictorCorrector
1.6 then 1.1, Verlet 1.3 then 1.1 (h integrated, viscosity on). CheapSynchronousRK2, whose
midpoint uses update_as_increment of the replacement and compatible-energy policies, keeps
its second order with compatible energy and viscosity on, and is checked so.
"""

import functools

import numpy as np
import pytest

import spheral as sph
from spheral import plugins
from spheral.kernels import NBSpline
from spheral.physics.viscosity import MonaghanGingoldViscosity

from _sph_helpers import explicit_integrators, wall

T_END = 0.12
N = 48


def _build(integrator, dt, compatible, viscosity):
    kernel = NBSpline(5, 1)
    dx = 1.0 / N
    x = (np.arange(N) + 0.5) * dx
    nodes = sph.FluidNodeList("gas", n=N, dim=1, eos=sph.GammaLawGas(5.0 / 3.0), n_per_h=1.51,
                              kernel_extent=kernel.kernel_extent)
    nodes.position.values[:, 0] = x
    nodes.mass[:] = dx
    nodes.mass_density[:] = 1.0
    nodes.specific_thermal_energy[:] = 1.0 + 0.2 * np.exp(-((x - 0.4) / 0.1) ** 2)
    nodes.velocity.values[:, 0] = 0.1 * np.sin(2.0 * np.pi * x)
    nodes.H.values[...] = 1.0 / (1.51 * dx)
    db = sph.DataBase([nodes])
    c = 1.0 if viscosity else 0.0
    hydro = sph.SPH(db, kernel, Q=MonaghanGingoldViscosity(Cl=c, Cq=c), cfl=0.25,
                    compatible_energy=compatible, h_update="integrate",
                    density_update="rigorous_sum")
    for b in (wall((0.0,), (1.0,)), wall((1.0,), (-1.0,))):
        hydro.append_boundary(b)
    cls = plugins.load("spheral.integrators", integrator)
    if dt is None:
        return nodes, hydro, cls
    integ = cls(db, [hydro], dt_min=dt, dt_max=dt, last_dt=dt, allow_dt_check=False,
                clamp_dt_min=True)
    return nodes, integ


def _courant_dt():
    """The SPH package's Courant vote of the initial state (cfl 0.25)."""
    nodes, hydro, _ = _build("ForwardEuler", None, False, False)
    hydro.initialize_problem_startup(hydro.db)
    return hydro.dt(hydro.db, None, None, 0.0)[0]


@functools.lru_cache(maxsize=None)
def _final(integrator, dt, compatible, viscosity):
    nodes, integ = _build(integrator, dt, compatible, viscosity)
    sph.Controller(integ, progress=False).advance(T_END)
    assert integ.current_time == pytest.approx(T_END, rel=1e-12)
    return np.concatenate([nodes.position.values[:, 0], nodes.velocity.values[:, 0],
                           nodes.specific_thermal_energy[:]])


def observed_orders(integrator, compatible=False, viscosity=False):
    dt0 = _courant_dt()
    ref = _final(integrator, dt0 / 16, compatible, viscosity)
    errs = np.array([np.abs(_final(integrator, dt0 / 2 ** k, compatible, viscosity) - ref).max()
                     for k in range(3)])
    return np.log2(errs[:-1] / errs[1:]), errs


def test_courant_step_is_the_default_vote():
    dt0 = _courant_dt()
    assert 5e-3 < dt0 < 1e-2          # 0.25 h / c with h = 1.51 / 48, c = 1.05


@pytest.mark.parametrize("integrator", explicit_integrators())
def test_each_integrator_converges_at_its_order(integrator):
    """Measured: ForwardEuler 1.27, 1.31; CheapSynchronousRK2 2.07, 2.08; SynchronousRK2
    and PredictorCorrector 2.02, 2.07; Verlet 2.01, 2.07; SynchronousRK4 3.98, 3.98."""
    order = plugins.load("spheral.integrators", integrator).order
    orders, errs = observed_orders(integrator)
    print(integrator, errs, orders)
    assert np.all(orders >= order - 0.2), (orders, errs)


def test_cheap_rk2_keeps_second_order_with_compatible_energy_and_viscosity():
    """Its midpoint state comes from update_as_increment (compatible energy's plain
    increment); a wrong sign or factor there drops the order to 1. Measured 2.30, 2.10."""
    orders, errs = observed_orders("CheapSynchronousRK2", compatible=True, viscosity=True)
    print(errs, orders)
    assert np.all(orders >= 1.85), (orders, errs)
