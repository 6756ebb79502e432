"""Long runs: 10^4 steps of the periodic acoustic wave keep their energy and their lattice."""

import numpy as np

import spheral as sph
from spheral import scenes


def _disorder(nl, box=1.0):
    """Rms relative deviation of the nearest-neighbour spacings from their mean (periodic)."""
    x = np.sort(nl.position.values[:, 0])
    d = np.diff(np.concatenate([x, [x[0] + box]]))
    return float(np.sqrt(np.mean((d / d.mean() - 1.0) ** 2)))


def test_ten_thousand_steps_of_the_acoustic_wave():
    """CheapSynchronousRK2 (one evaluation a step), 64 nodes, amplitude 1e-3: about 108
    periods. The compatible energy keeps the total to round-off (measured |dE/E| <= 2.2e-16
    at every thousandth step); the spacing disorder is the wave's own (7e-4 at the start)
    and only decays as the viscosity damps it (1.1e-4 at the end): it never grows."""
    p = scenes.load("acoustic", n=64, integrator="CheapSynchronousRK2", goal_time=1e9,
                    amplitude=1e-3).build()
    integ, nl = p.integrator, p.db.node_lists[0]

    def energy():
        m, v = nl.mass.values, nl.velocity.values
        return float(np.sum(m * (nl.specific_thermal_energy.values + 0.5 * np.sum(v * v, axis=1))))

    e0, d0 = energy(), _disorder(nl)
    ctrl = sph.Controller(integ, progress=False, print_stats=False)
    disorder = []
    for _ in range(10):
        ctrl.step(1000)
        assert abs(energy() / e0 - 1.0) < 1e-13
        disorder.append(_disorder(nl))
    assert integ.current_cycle == 10_000 and integ.stats["rejected_steps"] == 0
    assert 5e-4 < d0 < 1e-3
    assert max(disorder) <= d0
    assert all(b <= 1.01 * a for a, b in zip(disorder, disorder[1:]))
    assert np.all(np.isfinite(nl.position.values)) and nl.mass_density.values.min() > 0.99
