"""Randomised properties: random policy graphs and behaviours, and random lattice
perturbations, never leave a corrupted state behind silently; every failure is a
SpheralError."""

import warnings

import numpy as np
from _problems import check_physical, total_energy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import spheral as sph

BEHAVIOURS = ("write", "nan", "raise", "spheral")


class Scripted(sph.FieldUpdatePolicy):
    """Writes ``value`` into its field and logs its key, or fails in the way it is told."""

    def __init__(self, log, value, how, depends_on=()):
        super().__init__(depends_on)
        self.log, self.value, self.how = log, value, how

    def update(self, key, state, derivs, multiplier, t, dt):
        self.log.append("start " + key)
        f = state[key]
        f[:] = self.value
        if self.how == "nan":
            f[0] = np.nan
        elif self.how == "raise":
            raise ValueError("scripted failure")
        elif self.how == "spheral":
            raise sph.PhysicsError("scripted physics failure")
        self.log.append(key)


@st.composite
def policy_graphs(draw):
    n = draw(st.integers(2, 7))
    names = [f"f{i}" for i in range(n)]
    deps = {}
    for i, name in enumerate(names):
        # mostly earlier fields (acyclic); sometimes a later one (maybe a cycle) or a
        # name nobody registered
        pool = names[:i] + (names[i:] if draw(st.booleans()) and draw(st.booleans()) else [])
        pool = pool + (["ghost field"] if draw(st.integers(0, 9)) == 0 else [])
        deps[name] = draw(st.lists(st.sampled_from(pool), max_size=3, unique=True)) if pool else []
    how = {name: draw(st.sampled_from(BEHAVIOURS) if draw(st.integers(0, 4)) == 0
                      else st.just("write")) for name in names}
    return names, deps, how


def _reachable_cycle(names, deps):
    """True if the dependencies among ``names`` (unknown ones ignored) contain a cycle."""
    state = {}

    def visit(u):
        state[u] = 1
        for v in deps[u]:
            if v in deps and (state.get(v) == 1 or (v not in state and visit(v))):
                return True
        state[u] = 2
        return False

    return any(u not in state and visit(u) for u in names)


@given(policy_graphs())
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_policy_graphs_update_in_order_or_fail_cleanly(graph):
    names, deps, how = graph
    nl = sph.FluidNodeList("a", n=3, dim=1)
    fields = {name: sph.Field(name, nl) for name in names}
    for k, f in enumerate(fields.values()):
        f[:] = float(k)
    before = {name: f.values.copy() for name, f in fields.items()}
    log = []
    state = sph.State()
    for k, name in enumerate(names):
        state.enroll(fields[name], Scripted(log, 100.0 + k, how[name], deps[name]))
    try:
        state.update(sph.StateDerivatives(), 0.5, 0.0, 0.5)
    except sph.SpheralError as exc:
        done = [k for k in log if not k.startswith("start ")]
        failed = None
        if isinstance(exc, sph.CircularDependencyError):
            assert _reachable_cycle(names, deps) and not log
        elif isinstance(exc, sph.UnknownDependencyError):
            assert "ghost field" in str(exc) and not log
        else:
            # a policy failed: the last one started, which is the one named (a NaN or a
            # foreign exception) or the one whose own SpheralError this is; its field is
            # as it was
            started = [k for k in log if k.startswith("start ")]
            failed = started[-1][len("start "):].split("|")[0]
            assert how[failed] != "write"
            if how[failed] in ("nan", "raise"):
                assert repr(failed + "|a") in str(exc), str(exc)
            else:
                assert type(exc) is sph.PhysicsError
            np.testing.assert_array_equal(fields[failed].values, before[failed])
        # the policies that did not finish left their fields alone
        for name in names:
            if name + "|a" not in done or name == failed:
                np.testing.assert_array_equal(fields[name].values, before[name])
        return
    log[:] = [k for k in log if not k.startswith("start ")]
    # success: no cycle, no unknown name, no failing policy; each fired once, in order
    assert not _reachable_cycle(names, deps)
    assert all(h == "write" for h in how.values())
    assert sorted(log) == sorted(name + "|a" for name in names)
    for name in names:
        for d in deps[name]:
            assert log.index(d + "|a") < log.index(name + "|a")
        assert np.all(fields[name].values == 100.0 + names.index(name))


def _perturbed_gas(seed_values, amplitude):
    n = 40
    dx = 1.0 / n
    x = (np.arange(n) + 0.5) * dx
    x = x + amplitude * dx * np.asarray(seed_values[:n])
    kernel = sph.kernels.NBSpline(5, dim=1)
    nodes = sph.FluidNodeList("gas", n=n, dim=1, eos=sph.GammaLawGas(gamma=5.0 / 3.0),
                              n_per_h=1.51, kernel_extent=kernel.kernel_extent)
    nodes.position[:, 0] = x
    nodes.mass[:] = dx
    nodes.mass_density[:] = 1.0
    nodes.specific_thermal_energy[:] = 1.0 + 0.5 * np.asarray(seed_values[n:2 * n])
    nodes.velocity[:, 0] = 0.3 * np.asarray(seed_values[2 * n:3 * n])
    nodes.H.values[:, 0, 0] = 1.0 / (1.51 * dx)
    db = sph.DataBase([nodes])
    hydro = sph.SPH(db, kernel=kernel, cfl=0.4, compatible_energy=True)
    hydro.append_boundary(sph.ReflectingBoundary(point=(0.0,), normal=(1.0,)))
    hydro.append_boundary(sph.ReflectingBoundary(point=(1.0,), normal=(-1.0,)))
    return nodes, db, hydro


@given(st.lists(st.floats(-1.0, 1.0), min_size=120, max_size=120),
       st.floats(0.0, 0.49), st.sampled_from(["SynchronousRK2", "CheapSynchronousRK2",
                                             "SynchronousRK4", "Verlet"]))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_random_lattice_perturbations_run_physically_or_fail_as_spheral_errors(
        values, amplitude, integrator):
    """Nodes moved by up to half a spacing, with random energies and velocities: a few steps
    either keep every field finite and in its domain with the total energy conserved, or
    raise a SpheralError; the state is never garbage."""
    nodes, db, hydro = _perturbed_gas(values, amplitude)
    integ = getattr(sph.integrators, integrator)(db, [hydro], dt_min=1e-9, dt_max=0.05)
    e0 = total_energy(db)
    ctrl = sph.Controller(integ, progress=False, print_stats=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sph.SpheralWarning)
        for _ in range(8):
            before = {k: f.values.copy() for k, f in nodes.fields.items()}
            try:
                ctrl.step(1)
            except sph.SpheralError:
                # a failed step put back the state it started from, value for value
                for k, f in nodes.fields.items():
                    np.testing.assert_array_equal(f.values, before[k], err_msg=k)
                return
    check_physical(db)
    assert abs(total_energy(db) / e0 - 1.0) < 1e-10
