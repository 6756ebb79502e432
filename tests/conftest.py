import os
import sys
from pathlib import Path

import numpy as np
import pytest

import spheral as sph

# shared test helpers (tests/_support) for every directory of tests
sys.path.insert(0, str(Path(__file__).resolve().parent / "_support"))

# Two test workers on two cores: each runs its pair passes on one thread unless a test
# asks for more (the threaded passes give the same results on any number; the tests of
# threads set their own counts), so the workers do not oversubscribe the machine.
if os.environ.get("PYTEST_XDIST_WORKER") and not os.environ.get(sph.threads.ENV):
    sph.set_num_threads(1)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(params=[1, 2, 3], ids=lambda d: f"{d}d")
def dim(request):
    return request.param


@pytest.fixture
def gas(dim):
    return sph.FluidNodeList("gas", n=7, dim=dim)
