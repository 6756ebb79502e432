"""Problems the stress tests share: a uniform 1D gas, a shock tube with any two states, and a
test package that injects energy into a few nodes from a given time on."""

import numpy as np

import spheral as sph
from spheral.field import Field
from spheral.physics import Physics

INJECTED = "delta specific thermal energy injection"


class Injector(Physics):
    """Heats ``nodes`` of every fluid list at the rate ``q`` from ``t_event`` on.

    The rate is a step in time, so a step that straddles ``t_event`` sees it at its
    midpoint but not at its start. The package votes ``eta * eps / |rate|`` (the time in
    which the rate changes a node's energy by the fraction ``eta``), from the rates of
    the last evaluation: zero rates abstain.
    """

    def __init__(self, nodes, q, t_event, eta=0.05):
        super().__init__()
        self.nodes = np.asarray(nodes, dtype=np.int64)
        self.q, self.t_event, self.eta = float(q), float(t_event), float(eta)
        self._rates = {}

    def label(self):
        return "Injector"

    def _rate(self, nl):
        f = self._rates.get(nl.name)
        if f is None or f.node_list is not nl:
            f = self._rates[nl.name] = Field(INJECTED, nl)
        return f

    def register_state(self, db, state):
        pass

    def register_derivatives(self, db, derivs):
        for nl in db.fluid_node_lists:
            derivs.enroll(self._rate(nl))

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        for nl in db.fluid_node_lists:
            rate = derivs[INJECTED + "|" + nl.name]
            rate.values[...] = 0.0
            if t >= self.t_event:
                rate.values[self.nodes] = self.q

    def dt(self, db, state, derivs, t):
        best = np.inf
        for nl in db.fluid_node_lists:
            rate = derivs[INJECTED + "|" + nl.name].values
            eps = state["specific thermal energy|" + nl.name].values[: nl.n_internal]
            active = np.abs(rate[: nl.n_internal]) > 0.0
            if active.any():
                best = min(best, float(np.min(self.eta * np.abs(eps[active])
                                              / np.abs(rate[: nl.n_internal][active]))))
        return best, f"Injector: eta eps / rate with eta = {self.eta:g}"


def total_energy(db):
    """Kinetic plus thermal energy of every internal node."""
    e = 0.0
    for nl in db.fluid_node_lists:
        m = nl.mass.values
        v = nl.velocity.values
        e += float(np.sum(m * (nl.specific_thermal_energy.values + 0.5 * np.sum(v * v, axis=1))))
    return e


def tube(rho, P, x, gamma=5.0 / 3.0, n_per_h=1.51, name="gas", velocity=None):
    """A 1D FluidNodeList at positions ``x`` (cell centres of the spacing around them) with
    the given density and pressure per node, masses rho * spacing, isotropic H."""
    x = np.asarray(x, dtype=np.float64)
    edges = np.concatenate([[x[0] - 0.5 * (x[1] - x[0])], 0.5 * (x[1:] + x[:-1]),
                            [x[-1] + 0.5 * (x[-1] - x[-2])]])
    dx = np.diff(edges)
    kernel = sph.kernels.NBSpline(5, dim=1)
    nodes = sph.FluidNodeList(name, n=x.size, dim=1, eos=sph.GammaLawGas(gamma=gamma),
                              n_per_h=n_per_h, kernel_extent=kernel.kernel_extent)
    nodes.position[:, 0] = x
    rho = np.broadcast_to(np.asarray(rho, dtype=np.float64), x.shape)
    P = np.broadcast_to(np.asarray(P, dtype=np.float64), x.shape)
    nodes.mass[:] = rho * dx
    nodes.mass_density[:] = rho
    nodes.specific_thermal_energy[:] = P / ((gamma - 1.0) * rho)
    nodes.H.values[:, 0, 0] = 1.0 / (n_per_h * dx)
    if velocity is not None:
        nodes.velocity[:, 0] = velocity
    return nodes, kernel


def walled_hydro(nodes_lists, kernel, lo, hi, **sph_options):
    """SPH over ``nodes_lists`` between reflecting walls at ``lo`` and ``hi`` (1D)."""
    db = sph.DataBase(list(nodes_lists))
    hydro = sph.SPH(db, kernel=kernel, **sph_options)
    hydro.append_boundary(sph.ReflectingBoundary(point=(lo,), normal=(1.0,)))
    hydro.append_boundary(sph.ReflectingBoundary(point=(hi,), normal=(-1.0,)))
    return db, hydro


def fields_of(db):
    """Copies of every internal field value of every node list, keyed by (list, field)."""
    out = {}
    for nl in db.node_lists:
        for name, f in nl.fields.items():
            out[(nl.name, name)] = np.array(f.values, copy=True)
    return out


def check_physical(db):
    """Every internal value finite, density > 0, specific thermal energy >= 0."""
    for nl in db.node_lists:
        for name, f in nl.fields.items():
            assert np.all(np.isfinite(f.values)), (nl.name, name)
        if nl.n_internal and hasattr(nl, "mass_density"):
            assert np.all(nl.mass_density.values > 0.0), nl.name
            assert np.all(nl.specific_thermal_energy.values >= 0.0), nl.name
