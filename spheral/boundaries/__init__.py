"""Boundary conditions: ghost nodes and violation handling.

``Boundary`` holds control, ghost and violation nodes per node list;
``ReflectingBoundary`` mirrors through a plane, ``PeriodicBoundary`` identifies two
parallel planes, ``ConstantVelocityBoundary`` pins the velocity of chosen nodes,
``DistributedBoundary`` holds the ghosts of the nodes other MPI ranks own.
``cull_ghost_nodes`` removes ghosts that no internal node sees. ``refresh_ghosts`` is the
one ghost API of packages and set-ups: it recreates ghosts and fills the ghost rows of
fields, through the compiled ghost plan when every boundary has a compiled form.
"""

from ._plan import refresh_ghosts
from .base import Boundary, cull_ghost_nodes, support_radius
from .constant_velocity import ConstantVelocityBoundary
from .distributed import DistributedBoundary
from .periodic import PeriodicBoundary
from .reflecting import ReflectingBoundary

__all__ = [
    "Boundary",
    "ReflectingBoundary",
    "PeriodicBoundary",
    "ConstantVelocityBoundary",
    "DistributedBoundary",
    "cull_ghost_nodes",
    "refresh_ghosts",
    "support_radius",
]
