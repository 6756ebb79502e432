"""A small SPH problem for the integrator tests: a jittered 1D gas between two reflecting
walls (ghosts on both sides), cubic spline, compatible energy and ideal H."""

import numpy as np

import spheral as sph


def sph_line(seed):
    """``(db, hydro)``: 40 nodes on [0, 1], random velocities and energies from ``seed``."""
    from spheral.boundaries import ReflectingBoundary
    from spheral.physics.hydro import SPH

    W = sph.kernels.CubicSpline(1)
    n = 40
    dx = 1.0 / n
    rng = np.random.default_rng(seed)
    nl = sph.FluidNodeList("gas", n=n, dim=1, eos=sph.GammaLawGas(1.4), n_per_h=1.5,
                           kernel_extent=W.kernel_extent)
    nl.position.values[:, 0] = (np.arange(n) + 0.5 + rng.uniform(-0.1, 0.1, n)) * dx
    nl.velocity.values[:, 0] = rng.normal(scale=0.2, size=n)
    nl.mass[:] = dx
    nl.mass_density[:] = 1.0
    nl.specific_thermal_energy[:] = rng.uniform(1.0, 2.0, n)
    nl.H.values[...] = 1.0 / (1.5 * dx)
    db = sph.DataBase([nl])
    hydro = SPH(db, W)
    hydro.append_boundary(ReflectingBoundary(point=(0.0,), normal=(1.0,)))
    hydro.append_boundary(ReflectingBoundary(point=(1.0,), normal=(-1.0,)))
    for p in hydro.pre_subpackages() + [hydro] + hydro.post_subpackages():
        p.initialize_problem_startup(db)
    return db, hydro
