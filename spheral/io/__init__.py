"""Input and output: restart files (exact continuation) and snapshots (analysis), in HDF5.

See :mod:`spheral.io.restart` for the restart file layout and the hooks through which
packages, policies, integrators and boundaries store their durable data, and
:mod:`spheral.io.snapshot` for snapshots. :func:`gather_restart` and
:func:`scatter_restart` move a restart between rank counts.
"""

from .restart import (
    FORMAT_VERSION,
    Restart,
    rank_path,
    read_restart,
    restart_path,
    restore_restart,
    write_restart,
)
from ._gather import gather_restart, scatter_restart
from .snapshot import read_snapshot, write_snapshot

__all__ = [
    "FORMAT_VERSION",
    "Restart",
    "write_restart",
    "read_restart",
    "restore_restart",
    "restart_path",
    "rank_path",
    "gather_restart",
    "scatter_restart",
    "write_snapshot",
    "read_snapshot",
]
