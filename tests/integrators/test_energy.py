"""Long-time energy behaviour on the harmonic oscillator: Verlet bounded, ForwardEuler grows.

For x'' = -omega^2 x velocity Verlet conserves the modified energy
``v^2/2 + omega^2 x^2 (1 - q)/2`` exactly, ``q = (omega h)^2 / 4``; started from x = 1,
v = 0, the true energy therefore stays in ``[(1 - q) E0, E0]`` for ever: bounded, no drift.
ForwardEuler multiplies the energy by ``1 + (omega h)^2`` every step.
"""

import math

import numpy as np
import pytest

import spheral as sph
from spheral.integrators import ForwardEuler, Verlet

from _odes import Oscillator

STEPS_PER_PERIOD = 8


def run_energy(cls, periods, omega=2.0):
    nl = sph.NodeList("spring", n=1, dim=1)
    db = sph.DataBase([nl])
    nl.position.values[0, 0] = 1.0
    pkg = Oscillator(nl, omega=omega)
    h = 2.0 * math.pi / omega / STEPS_PER_PERIOD
    integ = cls(db, [pkg], dt_max=h)
    e0 = pkg.energy()
    n = periods * STEPS_PER_PERIOD
    energy = np.empty(n)
    for i in range(n):
        integ.step(math.inf)
        energy[i] = pkg.energy()
    return energy / e0, (omega * h) ** 2


def check_bounded(ratio, wh2):
    q = wh2 / 4.0
    dev = 1.0 - ratio
    assert dev.max() <= q * (1.0 + 1e-9) and dev.min() >= -1e-12
    # the oscillation fills the band at the beginning and at the end alike: no drift
    tenth = len(dev) // 10
    first, last = dev[:tenth].max(), dev[-tenth:].max()
    assert first > 0.99 * q and last > 0.99 * q
    assert abs(first - last) < 1e-3 * q


def test_verlet_energy_stays_bounded_for_1000_periods():
    ratio, wh2 = run_energy(Verlet, 1000)
    check_bounded(ratio, wh2)


def test_verlet_energy_stays_bounded_for_10000_periods():
    ratio, wh2 = run_energy(Verlet, 10000)
    check_bounded(ratio, wh2)


def test_forward_euler_energy_grows_every_step():
    ratio, wh2 = run_energy(ForwardEuler, 5)
    n = np.arange(1, len(ratio) + 1)
    np.testing.assert_allclose(ratio, (1.0 + wh2) ** n, rtol=1e-12)
    assert np.all(np.diff(ratio) > 0) and ratio[-1] > 1e3
