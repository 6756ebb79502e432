"""The run-time domain rule (Integrator.domain_tolerance, 1e-10 by default): an update that
leaves the equation of state's domain by round-off is clamped and counted, by more is a
failed try retried with a smaller dt, and an EOS floor raises low values to it."""

import numpy as np
import pytest

import spheral as sph
from spheral.field_names import HydroFieldNames as HFN


class Cooling(sph.Physics):
    """d eps / dt = -rate on every node, dt vote fixed."""

    def __init__(self, rate, vote):
        super().__init__()
        self.rate, self.vote = rate, vote
        self._d = {}

    def register_state(self, db, state):
        for nl in db.fluid_node_lists:
            state.enroll(nl.specific_thermal_energy, sph.IncrementState())
            state.enroll(nl.mass_density)

    def register_derivatives(self, db, derivs):
        for nl in db.fluid_node_lists:
            f = self._d.get(nl.name)
            if f is None:
                f = self._d[nl.name] = sph.Field(HFN.delta_specific_thermal_energy, nl)
            derivs.enroll(f)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        for nl in db.fluid_node_lists:
            derivs[HFN.delta_specific_thermal_energy + "|" + nl.name].values[:] = -self.rate

    def dt(self, db, state, derivs, t):
        return self.vote, "fixed"


def _problem(eps, rate, vote, tol, eps_floor=None):
    nl = sph.FluidNodeList("gas", n=len(eps), dim=1,
                           eos=sph.GammaLawGas(gamma=5 / 3, eps_floor=eps_floor))
    nl.position.values[:, 0] = np.arange(len(eps), dtype=float)
    nl.mass[:] = 1.0
    nl.mass_density[:] = 1.0
    nl.specific_thermal_energy[:] = eps
    integ = sph.ForwardEuler(sph.DataBase([nl]), [Cooling(rate, vote)])
    integ.domain_tolerance = tol
    return nl, integ


def test_on_by_default_and_none_keeps_the_spec_s_update():
    assert sph.Integrator.domain_tolerance == sph.ForwardEuler.domain_tolerance == 1e-10
    # the implicit methods keep Spheral's behaviour: their solves probe outside the domain
    assert sph.BackwardEuler.domain_tolerance is None
    assert sph.CVODEIntegrator.domain_tolerance is None
    nl, integ = _problem([1.0, 1e-3, 1.0], rate=1.0, vote=0.01, tol=None)
    integ.step(1.0)
    assert nl.specific_thermal_energy[1] == pytest.approx(1e-3 - 0.01)   # negative, kept
    nl, integ = _problem([1.0, 1e-3, 1.0], rate=1.0, vote=0.01, tol=1e-10)
    integ.step(1.0)                                   # retried until it holds
    assert nl.specific_thermal_energy[:].min() >= 0.0 and integ.stats["rejected_steps"] > 0


def test_round_off_below_the_domain_is_clamped_and_counted():
    # 1e-3 - 0.01 * 0.1 = 0 up to round-off; within 1e-10 of the scale (1.0)
    nl, integ = _problem([1.0, 0.001 * (1 - 1e-12), 1.0], rate=0.1, vote=0.01, tol=1e-10)
    integ.step(1.0)
    assert nl.specific_thermal_energy[1] == 0.0
    assert integ.stats["domain_clamps"] == 1 and integ.stats["rejected_steps"] == 0


def test_leaving_the_domain_is_a_failed_try_retried_with_a_smaller_dt():
    nl, integ = _problem([1.0, 1e-3, 1.0], rate=1.0, vote=0.01, tol=1e-10)
    integ.step(1.0)
    # 0.01 / 2**k < 1e-3 first for k = 4: four failed tries, then a step of 0.000625
    assert integ.stats["rejected_steps"] == 4
    assert integ.last_dt == pytest.approx(0.01 / 16)
    assert np.all(nl.specific_thermal_energy[:] >= 0.0)


def test_a_try_that_never_fits_fails_naming_field_node_list_and_nodes():
    nl, integ = _problem([1.0, 0.0, 1.0, 0.0], rate=1.0, vote=0.01, tol=1e-10)
    before = nl.specific_thermal_energy[:].copy()
    with pytest.raises(sph.StepFailedError, match=r"DomainError.*'specific thermal energy' "
                       r"of node list 'gas'.*first indices \[1, 3\]") as info:
        integ.step(1.0)
    assert isinstance(info.value.__cause__, sph.errors.DomainError)
    np.testing.assert_array_equal(nl.specific_thermal_energy[:], before)


def test_an_eos_floor_raises_low_values_to_it():
    nl, integ = _problem([1.0, 1e-3, 1.0], rate=1.0, vote=0.01, tol=None, eps_floor=1e-4)
    integ.step(1.0)
    assert nl.specific_thermal_energy[1] == 1e-4
    assert integ.stats["domain_clamps"] == 1
    with pytest.raises(sph.ValidationError, match="eps_floor"):
        sph.GammaLawGas(gamma=1.4, eps_floor=-1.0)
