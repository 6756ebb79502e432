"""ConstantVelocityBoundary: hold chosen nodes at their initial velocity."""

import numpy as np

from ..errors import BoundaryError, RestartError
from ..field_names import HydroFieldNames as HFN
from .base import Boundary, _state_field

__all__ = ["ConstantVelocityBoundary"]


class ConstantVelocityBoundary(Boundary):
    """Reset the velocity of a set of internal nodes to the value they had at construction.

    Creates no ghosts. The listed nodes are this boundary's violation nodes on their node
    list; :meth:`enforce_boundary` writes the stored velocities back into them (Spheral,
    ``ConstantVelocityBoundary::enforceBoundary``), e.g. for a piston.

    Parameters
    ----------
    node_list : NodeList
        Owner of the nodes.
    nodes : array_like of int
        Internal node indices; their current velocities are stored.

    Raises
    ------
    BoundaryError
        If an index is not an internal node of ``node_list``.

    Examples
    --------
    >>> piston = sph.ConstantVelocityBoundary(nodes, [0, 1, 2])   # doctest: +SKIP
    """

    #: it keeps the set-up's node indices, which a division between MPI ranks renumbers
    allow_division = False

    def __init__(self, node_list, nodes):
        super().__init__()
        idx = np.asarray(nodes, dtype=np.int64).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= node_list.n_internal):
            raise BoundaryError(
                f"ConstantVelocityBoundary: node indices must be internal nodes of node list "
                f"{node_list.name!r} (0..{node_list.n_internal - 1}), got {idx.min()}..{idx.max()}")
        self.node_list = node_list
        self.nodes = np.unique(idx)
        self.velocities = np.array(node_list.velocity.values[self.nodes], dtype=np.float64)
        self._entry(node_list, create=True).violation = self.nodes.copy()

    def set_ghost_nodes(self, db, extent_factor=1.0):
        """Register the node lists of ``db``; this boundary has no ghosts."""
        for nl in db.node_lists:
            self._entry(nl, create=True)

    def update_ghost_nodes(self, db=None):
        """No ghosts: nothing to update."""

    def apply_ghost_boundary(self, field):
        """No ghosts: nothing to fill."""

    def _ghost_form(self):
        return ("none", None, None)

    def set_violation_nodes(self, db):
        """The controlled nodes are the violation nodes of their node list; velocities are reset."""
        for nl in db.node_lists:
            s = self._entry(nl, create=True)
            s.violation = self.nodes.copy() if nl is self.node_list else np.empty(0, np.int64)
        if any(nl is self.node_list for nl in db.node_lists):
            self._reset(self.node_list.velocity)

    def enforce_boundary(self, state=None, db=None):
        """Write the stored velocities into the velocity field (from ``state`` if given)."""
        self._reset(_state_field(state, HFN.velocity, self.node_list))

    def enforce_field(self, field):
        """Reset ``field`` if it is the velocity of the controlled node list."""
        if field.node_list is self.node_list and field.name == HFN.velocity:
            self._reset(field)

    def _reset(self, velocity):
        if velocity is None or self.nodes.size == 0:
            return
        if self.nodes.max() >= velocity.node_list.n_internal:
            raise BoundaryError(
                f"ConstantVelocityBoundary: node list {self.node_list.name!r} now has "
                f"{velocity.node_list.n_internal} internal nodes, fewer than the controlled "
                f"index {int(self.nodes.max())}")
        velocity.all_values[self.nodes] = self.velocities

    def restart_state(self):
        """Durable state for a restart file: the controlled nodes and their velocities."""
        return {"nodes": self.nodes.copy(), "velocities": self.velocities.copy()}

    def restore_restart_state(self, values):
        """Take the stored velocities back (inverse of :meth:`restart_state`).

        Raises
        ------
        RestartError
            If the stored node set differs from this boundary's, or the velocities do not
            have one row of ``dim`` components per controlled node.
        """
        nodes = np.asarray(values.get("nodes", ()), dtype=np.int64).reshape(-1)
        vel = np.asarray(values.get("velocities", ()), dtype=np.float64)
        if not np.array_equal(nodes, self.nodes):
            raise RestartError(
                f"ConstantVelocityBoundary on node list {self.node_list.name!r}: the file "
                f"controls {nodes.size} node(s) {nodes[:8].tolist()}..., the running boundary "
                f"{self.nodes.size} {self.nodes[:8].tolist()}...")
        if vel.shape != self.velocities.shape:
            raise RestartError(
                f"ConstantVelocityBoundary on node list {self.node_list.name!r}: stored "
                f"velocities have shape {vel.shape}, expected {self.velocities.shape}")
        self.velocities[...] = vel

    def _remap(self, name, keep_ghost, old2new):
        pass

    def __repr__(self):
        return f"ConstantVelocityBoundary(node_list={self.node_list.name!r}, nodes={self.nodes.size})"
