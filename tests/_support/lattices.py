"""A gas at rest on a cubic lattice in the unit box, with SPH and walls on every side: the
set-up the stress, pay-for-use and pieces-cost checks share."""

import numpy as np

import spheral as sph


def lattice_points(n, dim):
    """Cell centres of an ``n``-per-side lattice in the unit box, shape (n**dim, dim)."""
    axes = [(np.arange(n) + 0.5) / n] * dim
    return np.stack([a.ravel() for a in np.meshgrid(*axes, indexing="ij")], axis=1)


def lattice_gas(n=8, dim=2, walls=True, x=None, eps=None, **sph_options):
    """``(db, hydro)``: gamma 5/3 gas of density 1 at the points ``x`` (default the lattice),
    quintic B-spline at 1.51 nodes per h, specific energy ``eps(x)`` (default 1), SPH with
    ``sph_options``, and reflecting walls on the box's faces unless ``walls`` is False."""
    dx = 1.0 / n
    x = lattice_points(n, dim) if x is None else np.asarray(x, dtype=np.float64)
    kernel = sph.kernels.NBSpline(5, dim=dim)
    nodes = sph.FluidNodeList("gas", n=x.shape[0], dim=dim, eos=sph.GammaLawGas(gamma=5 / 3),
                              n_per_h=1.51, kernel_extent=kernel.kernel_extent)
    nodes.position.values[...] = x
    nodes.mass[:] = dx ** dim
    nodes.mass_density[:] = 1.0
    nodes.specific_thermal_energy[:] = 1.0 if eps is None else eps(x)
    nodes.H.values[...] = np.eye(dim)[None] / (1.51 * dx)
    db = sph.DataBase([nodes])
    hydro = sph.SPH(db, kernel=kernel, **sph_options)
    if walls:
        for k in range(dim):
            e = np.eye(dim)[k]
            hydro.append_boundary(sph.ReflectingBoundary(point=tuple(0.0 * e), normal=tuple(e)))
            hydro.append_boundary(sph.ReflectingBoundary(point=tuple(e), normal=tuple(-e)))
    return db, hydro
