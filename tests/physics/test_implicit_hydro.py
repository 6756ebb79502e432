"""Implicit integrators on the hydro: the Sod tube runs to the end with each, and SPH with
HeatConduction conserves the total energy (to round-off explicitly, to the solver's
tolerance implicitly)."""

import numpy as np
import pytest

import spheral as sph
from spheral.scenes.sod import Sod

from _sph_helpers import run


@pytest.mark.parametrize("integrator,n", [("CVODEIntegrator", None), ("BackwardEuler", None)])
def test_sod_with_an_implicit_integrator(integrator, n):
    """L1 of the density below 0.02 at the default 450 nodes (measured: CVODE 3.8e-3 in 57
    steps, 1.6 s; BackwardEuler 8.5e-3 in 102 steps, 12 of 114 tries rejected, 12 s from
    the command line, unpreconditioned on the hydro:
    its ideal H is held through each solve, without which no implicit step converged)."""
    if integrator == "CVODEIntegrator":
        pytest.importorskip("sksundae")
    opts = {"integrator": integrator} if n is None else {"integrator": integrator, "n": n}
    problem = Sod(**opts).build()
    run(problem)
    assert problem.integrator.current_time == problem.goal_time
    assert problem.errors(problem.db, problem.goal_time)["mass density"]["L1"] < 0.02
    assert problem.integrator.num_implicit_steps > 0


def _hot_gas(n=64):
    """Periodic 1D gas with a smooth temperature bump (the pressure bump drives motion)."""
    kernel = sph.kernels.NBSpline(5, dim=1)
    nodes = sph.FluidNodeList("gas", n=n, dim=1, eos=sph.GammaLawGas(gamma=5 / 3),
                              n_per_h=1.51, kernel_extent=kernel.kernel_extent)
    x = (np.arange(n) + 0.5) / n
    nodes.position.values[:, 0] = x
    nodes.mass[:] = 1.0 / n
    nodes.mass_density[:] = 1.0
    nodes.specific_thermal_energy[:] = 1.0 + 0.5 * np.exp(-(x - 0.5) ** 2 / (2 * 0.1 ** 2))
    nodes.H.values[...] = n / 1.51
    db = sph.DataBase([nodes])
    hydro = sph.SPH(db, kernel, cfl=0.25)
    cond = sph.HeatConduction(db, kernel, conductivity=0.05)
    box = sph.PeriodicBoundary((0.0,), (1.0,), (1.0,), (-1.0,))
    hydro.append_boundary(box)
    cond.append_boundary(box)
    return nodes, db, [hydro, cond]


def _energy(nodes):
    v = nodes.velocity.values[:, 0]
    return float(np.sum(nodes.mass[:] * (0.5 * v * v + nodes.specific_thermal_energy[:])))


@pytest.mark.parametrize("name,tol", [("SynchronousRK2", 1e-13), ("BackwardEuler", 1e-13),
                                      ("CVODEIntegrator", 1e-6)])
def test_sph_with_heat_conduction_conserves_energy(name, tol):
    """The compatible energy adds the conduction rate: explicit steps conserve the total to
    round-off, and so do BackwardEuler's, whose solve takes the energy as an unknown and
    whose closing update takes the compatible split of the solved velocities. CVODE's
    state is its own solution: the total holds to its tolerance rtol = 1e-6 (measured
    drift -1.5e-8). The conduction moves heat out of the bump."""
    if name == "CVODEIntegrator":
        pytest.importorskip("sksundae")
    nodes, db, packages = _hot_gas()
    integ = getattr(sph.integrators, name)(db, packages)
    E0 = _energy(nodes)
    peak0 = nodes.specific_thermal_energy[:].max()
    while integ.current_time < 0.05:
        integ.step(0.05)
    assert abs(_energy(nodes) / E0 - 1.0) < tol
    assert nodes.specific_thermal_energy[:].max() < peak0


def test_heat_conduction_before_the_hydro_is_refused():
    """Listed before SPH, HeatConduction would enrol an energy policy of its own beside
    the compatible one: refused at start-up, naming the order to use."""
    nodes, db, (hydro, cond) = _hot_gas(16)
    integ = sph.integrators.SynchronousRK2(db, [cond, hydro])
    with pytest.raises(sph.SpheralError, match="after the hydro package"):
        integ.step(0.01)


def test_the_acoustic_scene_with_cvode():
    """Every hydro scene takes the implicit integrators; the smooth acoustic wave with CVODE
    keeps its error at the explicit run's level (measured L1 of the density 1.21e-8 of an
    amplitude 1e-6, in 76 steps; Verlet: 1.58e-8)."""
    pytest.importorskip("sksundae")
    from spheral.scenes.acoustic import Acoustic

    problem = Acoustic(integrator="CVODEIntegrator").build()
    run(problem)
    assert problem.errors(problem.db, problem.goal_time)["mass density"]["L1"] < 2e-8
