"""The initial state is checked once, before the first step advances it: non-finite or
out-of-domain values, a malformed H and nodes outside a boundary are refused with an
InitialStateError naming the field, the node list and the first nodes; the state is left
as it was. Each case below ran on (or failed late and elsewhere in) the earlier tree."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import spheral as sph
from spheral.integrators import SpheralWarning


def readme_noh(n=100, dim=1, walls=True, energy_weighting=None):
    """The README's planar Noh set-up (2D: a small lattice with two walls); the energy split
    SPH's default unless given."""
    kernel = sph.kernels.NBSpline(5, dim=dim)
    if dim == 1:
        x = ((np.arange(n) + 0.5) / n)[:, None]
    else:
        g = (np.arange(n) + 0.5) / n
        x = np.stack([a.ravel() for a in np.meshgrid(g, g, indexing="ij")], axis=1)
    dx = 1.0 / n
    nodes = sph.FluidNodeList("gas", n=x.shape[0], dim=dim, eos=sph.GammaLawGas(gamma=5 / 3),
                              n_per_h=1.35, kernel_extent=kernel.kernel_extent)
    nodes.position.values[...] = x
    nodes.mass[:] = dx ** dim
    nodes.mass_density[:] = 1.0
    nodes.velocity.values[:, 0] = -1.0
    nodes.H.values[...] = np.eye(dim)[None] / (1.35 * dx)
    db = sph.DataBase([nodes])
    split = {} if energy_weighting is None else {"energy_weighting": energy_weighting}
    hydro = sph.SPH(db, kernel=kernel, cfl=0.5, compatible_energy=True, **split)
    if walls:
        for k in range(dim):
            hydro.append_boundary(sph.ReflectingBoundary(point=(0.0,) * dim,
                                                         normal=tuple(np.eye(dim)[k])))
    integ = sph.CheapSynchronousRK2(db, [hydro], dt_min=1e-8, dt_max=0.1)
    return nodes, integ


def refused(nodes, integ, pattern):
    before = {k: f.values.copy() for k, f in nodes.fields.items()}
    with pytest.raises(sph.InitialStateError, match=pattern):
        integ.step(0.6)
    assert integ.current_cycle == 0 and integ.current_time == 0.0
    for k, f in nodes.fields.items():
        np.testing.assert_array_equal(f.values, before[k], err_msg=k)


def test_negative_thermal_energy_is_refused():
    """It used to run 19,000 steps to the end with u = -339."""
    nodes, integ = readme_noh()
    nodes.specific_thermal_energy[5] = -1.0
    refused(nodes, integ, r"'specific thermal energy' of node list 'gas' is outside the "
            r"domain \[0.0, inf\] of its GammaLawGas at 1 node\(s\), first indices \[5\]")


def test_node_behind_a_wall_is_refused():
    """It used to be mirrored into the gas silently (peak density 6.9 instead of 4.3)."""
    nodes, integ = readme_noh()
    nodes.position[3, 0] = -0.2
    refused(nodes, integ, r"'position' of node list 'gas'.*outside ReflectingBoundary.*"
            r"first indices \[3\]")


def test_node_outside_a_periodic_box_is_refused():
    nodes, integ = readme_noh(walls=False)
    integ.packages[0].append_boundary(sph.PeriodicBoundary((0.0,), (1.0,), (1.0,), (-1.0,)))
    nodes.position[7, 0] = 1.3
    refused(nodes, integ, r"'position' of node list 'gas'.*PeriodicBoundary.*first indices \[7\]")


def test_non_symmetric_H_is_refused():
    """A non-symmetric H in 2D used to make a static lattice move (v = 0.086)."""
    nodes, integ = readme_noh(n=8, dim=2)
    nodes.H.values[4, 0, 1] += 1.0
    refused(nodes, integ, r"'H' of node list 'gas' is not symmetric.*first indices \[4\]")


def test_H_that_is_not_positive_definite_is_refused():
    nodes, integ = readme_noh(n=8, dim=2)
    nodes.H.values[6, 1, 1] *= -1.0
    refused(nodes, integ, r"'H' of node list 'gas' is not positive definite.*\[6\]")


def test_nan_in_H_is_named_not_a_linalg_error():
    nodes, integ = readme_noh(n=8, dim=2)
    nodes.H.values[2, 0, 0] = np.nan
    refused(nodes, integ, r"'H' of node list 'gas' is not finite.*first indices \[2\]")


@pytest.mark.parametrize("value", [0.0, -0.01])
def test_zero_or_negative_mass_is_refused(value):
    """Zero mass used to be reported as a non-finite thermal energy; negative mass ran
    about 500 steps before failing on other nodes."""
    nodes, integ = readme_noh()
    nodes.mass[5] = value
    refused(nodes, integ, r"'mass' of node list 'gas' is not > 0 at 1 node\(s\), first "
            r"indices \[5\]")


def test_nan_velocity_is_named():
    """It used to be blamed on 'H trace at node 1'."""
    nodes, integ = readme_noh()
    nodes.velocity[1, 0] = np.nan
    refused(nodes, integ, r"'velocity' of node list 'gas' is not finite.*first indices \[1\]")


@pytest.mark.parametrize("value", [0.0, -1.0, np.nan])
def test_bad_density_is_refused(value):
    nodes, integ = readme_noh()
    nodes.mass_density[9] = value
    refused(nodes, integ, r"'mass density' of node list 'gas' is not finite and > 0.*\[9\]")


@pytest.mark.parametrize("n", [0, 1])
def test_a_fluid_node_list_without_neighbours_warns(n):
    kernel = sph.kernels.NBSpline(5, dim=1)
    gas = sph.FluidNodeList("gas", n=40, dim=1, eos=sph.GammaLawGas(5 / 3),
                            kernel_extent=kernel.kernel_extent)
    lone = sph.FluidNodeList("lone", n=n, dim=1, eos=sph.GammaLawGas(5 / 3),
                             kernel_extent=kernel.kernel_extent)
    for nl, x0 in ((gas, 0.0), (lone, 3.0)):
        k = nl.n_internal
        nl.position.values[:, 0] = x0 + (np.arange(k) + 0.5) / 40
        nl.mass[:] = 1 / 40
        nl.mass_density[:] = 1.0
        nl.specific_thermal_energy[:] = 1.0
        nl.H.values[...] = 40 / 1.35
    db = sph.DataBase([gas, lone])
    integ = sph.CheapSynchronousRK2(db, [sph.SPH(db, kernel)], dt_max=1e-3)
    with pytest.warns(SpheralWarning, match=rf"'lone' has {n} node\(s\): SPH needs neighbours"):
        integ.step(1e-3)


def test_checked_once():
    nodes, integ = readme_noh()
    integ.step(0.6)
    nodes.mass[5] = 0.0          # later damage is the step's business, not the start's
    try:
        integ.step(0.6)
    except sph.InitialStateError:  # pragma: no cover - the failure this test is for
        pytest.fail("the initial state was checked again")
    except sph.SpheralError:
        pass


_FIELDS = ("mass", "position", "velocity", "H", "mass density", "specific thermal energy")
_KINDS = ("nan", "inf", "-inf", "negative", "zero", "swap", "asymmetric")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(field=st.sampled_from(_FIELDS), kind=st.sampled_from(_KINDS),
       node=st.integers(0, 63), other=st.integers(0, 63))
def test_random_corruptions_are_refused_or_harmless(field, kind, node, other):
    """A random corruption of a valid 2D state either raises a SpheralError naming the
    corrupted field, or is physical: then a few steps run with every field finite and the
    density positive. Never another exception, never silent garbage. (That the thermal
    energy also stays in its domain is the test below.)"""
    nodes, integ = readme_noh(n=8, dim=2)
    f = nodes.fields[field] if field in nodes.fields else {
        "mass density": nodes.mass_density,
        "specific thermal energy": nodes.specific_thermal_energy}[field]
    v = f.values
    if kind == "swap":
        v[[node, other]] = v[[other, node]]
    elif kind == "asymmetric":
        if field != "H":
            return
        v[node, 0, 1] += 0.5 * v[node, 0, 0]
    else:
        value = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf, "zero": 0.0}.get(kind)
        flat = v.reshape(v.shape[0], -1)
        flat[node, 0] = -abs(flat[node, 0]) - 0.1 if kind == "negative" else value
    try:
        for _ in range(3):
            integ.step(0.6)
    except sph.SpheralError as exc:
        assert repr(field) in str(exc), str(exc)
        return
    for name in ("position", "velocity", "H", "mass"):
        assert np.all(np.isfinite(nodes.fields[name].values)), name
    assert np.all(np.isfinite(nodes.specific_thermal_energy[:]))
    assert np.all(nodes.mass_density[:] > 0.0)


@pytest.mark.parametrize("weighting", ["predicted", "monotone", "dudt"])
def test_thermal_energy_stays_in_its_domain_after_a_physical_perturbation(weighting):
    """Found by the property test above: one node of the cold 2D inflow 0.1 faster. The
    monotone energy split keeps every energy >= 0; Spheral's rate split leaves cold nodes
    below zero (-7.5e-8 of a largest 0.67, far above round-off)."""
    nodes, integ = readme_noh(n=8, dim=2, energy_weighting=weighting)
    integ.domain_tolerance = None           # the split alone, without the domain rule
    nodes.velocity.values[27, 0] = -1.1
    for _ in range(3):
        integ.step(0.6)
    e = nodes.specific_thermal_energy[:]
    if weighting in ("monotone", "predicted"):
        assert np.all(e >= 0.0)
    else:
        assert e.min() < -1e-9 * e.max()


def test_with_the_domain_rule_the_perturbed_inflow_stays_in_its_domain():
    """The same run with the rate split and Integrator.domain_tolerance on: the tries that
    leave the domain by more than round-off are retried with smaller steps, the rest
    clamped."""
    nodes, integ = readme_noh(n=8, dim=2, energy_weighting="dudt")
    integ.domain_tolerance = 1e-10
    nodes.velocity.values[27, 0] = -1.1
    for _ in range(3):
        integ.step(0.6)
    assert np.all(nodes.specific_thermal_energy[:] >= 0.0)
    assert integ.stats["rejected_steps"] > 0 and integ.stats["domain_clamps"] > 0


@pytest.mark.parametrize("node", range(0, 64, 3))
def test_the_predicted_split_keeps_every_perturbed_cold_inflow_in_its_domain(node):
    """Nodes of the cold 2D inflow in turn 0.1 faster. With the monotone split weighed by
    the energies at the start of the step (all zero at a cold start) a pair of cold nodes
    that a newly hot neighbour pushes apart shares that expansion's cooling (down to -1.8e-5
    of the largest energy over the 64 nodes and 4 steps); ``energy_weighting="predicted"``
    weighs by the energies the step's own rates predict, gives the cooling to the node the
    step heats, and every energy stays >= 0."""
    nodes, integ = readme_noh(n=8, dim=2, energy_weighting="predicted")
    integ.domain_tolerance = None           # the split alone
    nodes.velocity.values[node, 0] = -1.1
    for _ in range(4):
        integ.step(0.6)
        assert nodes.specific_thermal_energy[:].min() >= 0.0


def test_the_monotone_split_goes_below_zero_where_the_predicted_one_does_not():
    nodes, integ = readme_noh(n=8, dim=2, energy_weighting="monotone")
    integ.domain_tolerance = None
    nodes.velocity.values[8, 0] = -1.1
    integ.step(0.6)
    e = nodes.specific_thermal_energy[:]
    assert e.min() < -1e-6 * e.max()
