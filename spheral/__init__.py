"""spheral: Spheral's integrator and State/StateDerivatives/update-policy model in Python.

Quick start::

    import spheral as sph
    nodes = sph.FluidNodeList("gas", n=400, dim=1, eos=sph.GammaLawGas(gamma=5/3, mu=1.0))
    db = sph.DataBase([nodes])
    hydro = sph.SPH(db, kernel=sph.kernels.WendlandC4(dim=1))
    integ = sph.CheapSynchronousRK2(db, [hydro])
    sph.Controller(integ).advance(goal_time=0.6)

Everything here is public API; subpackages (``spheral.state``, ``spheral.integrators``,
``spheral.boundaries``, ``spheral.neighbors``, ``spheral.analytic``, ``spheral.scenes``,
``spheral.plugins``, ``spheral.io``, ``spheral.parallel``) list their own in ``__all__``.
"""

import os as _os

# The OpenMP runtime of the threaded pair passes waits passively between parallel
# regions unless told otherwise: spinning threads cost a second process on the same cores
# (a parameter sweep, a test runner) more than twice its time (see spheral.threads).
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")


from .errors import *  # noqa: F401,F403
from .errors import __all__ as _errors_all
from .field import Field, FieldList
from .field_names import HydroFieldNames
from .nodes import FluidNodeList, NodeList
from .database import DataBase
from .state import *  # noqa: F401,F403
from .state import __all__ as _state_all
from .physics import Physics
from . import kernels, eos, analytic, plugins, parallel, io, scenes
from .eos import EquationOfState, GammaLawGas, IsothermalGas
from .neighbors import ConnectivityMap
from .boundaries import Boundary, ConstantVelocityBoundary, PeriodicBoundary, ReflectingBoundary
from .physics.hydro import SPH, PressurePolicy, SoundSpeedPolicy, SpecificThermalEnergyPolicy
from .physics.viscosity import (
    ArtificialViscosity,
    LimitedMonaghanGingoldViscosity,
    MonaghanGingoldViscosity,
)
from .physics.smoothing_scale import SmoothingScale, iterate_ideal_h
from .physics.conduction import HeatConduction
from .integrators import *  # noqa: F401,F403
from .integrators import __all__ as _integrators_all
from .controller import Controller, conserved_totals
from . import threads
from .threads import get_num_threads, set_num_threads

from ._version import __version__  # the one source (the distribution is ``pyspheral``)

__all__ = [
    *_errors_all,
    "Field",
    "FieldList",
    "HydroFieldNames",
    "NodeList",
    "FluidNodeList",
    "DataBase",
    *_state_all,
    "Physics",
    "kernels",
    "eos",
    "analytic",
    "plugins",
    "parallel",
    "io",
    "scenes",
    "threads",
    "get_num_threads",
    "set_num_threads",
    "EquationOfState",
    "GammaLawGas",
    "IsothermalGas",
    "ConnectivityMap",
    "Boundary",
    "ReflectingBoundary",
    "PeriodicBoundary",
    "ConstantVelocityBoundary",
    "SPH",
    "HeatConduction",
    "PressurePolicy",
    "SoundSpeedPolicy",
    "SpecificThermalEnergyPolicy",
    "ArtificialViscosity",
    "MonaghanGingoldViscosity",
    "LimitedMonaghanGingoldViscosity",
    "SmoothingScale",
    "iterate_ideal_h",
    *(n for n in _integrators_all if n not in _errors_all),   # SpheralWarning once
    "Controller",
    "conserved_totals",
    "__version__",
]
