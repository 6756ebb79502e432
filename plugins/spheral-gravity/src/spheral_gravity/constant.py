"""ConstantGravity: a uniform gravitational acceleration ``g`` on chosen node lists."""

import numpy as np

from spheral import PhysicsError
from spheral.physics import Physics

from ._kinematics import Kinematics, smallest_smoothing_length

__all__ = ["ConstantGravity"]


class ConstantGravity(Physics):
    """Uniform acceleration ``dv/dt = g`` on every node of the selected node lists.

    Contributes ``"delta velocity gravity"`` to the wildcard velocity policy (next to a hydro
    package's ``"delta velocity hydro"``). Used alone, it also advances position and
    velocity (see :mod:`spheral_gravity._kinematics`).

    Parameters
    ----------
    g : array_like, shape (dim,)
        The acceleration vector; its length must equal the database dimension.
    node_lists : sequence of NodeList or str, optional
        Node lists the force acts on (default: all of them).
    dt_factor : float, optional
        Accuracy parameter :math:`\\eta` of the time-step vote (default 0.05).

    Notes
    -----
    The time-step vote limits the distance fallen from rest in one step,
    :math:`|g| \\Delta t^2 / 2`, to the fraction :math:`\\eta` of the smallest smoothing
    length :math:`h_{min}` (``h = 1 /`` largest eigenvalue of ``H``):

    .. math:: \\Delta t = \\sqrt{2 \\eta \\, h_{min} / |g|}

    the criterion N-body codes apply with the softening length in place of ``h``
    (Springel 2005, MNRAS 364, 1105; Spheral ``NBodyGravity::dt``). For ``g = 0`` the package
    abstains (vote ``inf``).

    Examples
    --------
    >>> import spheral as sph
    >>> from spheral_gravity import ConstantGravity
    >>> gravity = ConstantGravity(g=(0.0, -9.81))
    """

    # each node on its own (the dt vote is the minimum over the ranks): runs on a problem
    # divided between MPI ranks
    local_physics = True

    def __init__(self, g, node_lists=None, dt_factor=0.05):
        super().__init__()
        g = np.array(g, dtype=np.float64).reshape(-1)
        if g.size == 0 or not np.all(np.isfinite(g)):
            raise PhysicsError(f"package 'ConstantGravity': g must be a finite vector, got {g!r}")
        if not (np.isfinite(dt_factor) and dt_factor > 0):
            raise PhysicsError(
                f"package 'ConstantGravity': dt_factor must be positive, got {dt_factor!r}")
        self.g = g
        self.dt_factor = float(dt_factor)
        self._kin = Kinematics(self.label(), node_lists)

    def label(self):
        return "ConstantGravity"

    def _check_dim(self, db):
        if db.dim is not None and self.g.size != db.dim:
            raise PhysicsError(
                f"package {self.label()!r}: g has {self.g.size} component(s) but the database "
                f"is {db.dim}-dimensional")

    def register_state(self, db, state):
        self._check_dim(db)
        self._kin.register_state(db, state)

    def register_derivatives(self, db, derivs):
        self._check_dim(db)
        self._kin.register_derivatives(db, derivs)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        for nl in self._kin.selected(db):
            accel = derivs[self._kin.acceleration(nl).name + "|" + nl.name]
            accel.values[...] = self.g
        self._kin.fill_position_rate(db, state, derivs)

    def potential_energy(self, db):
        r"""Potential energy :math:`-\sum_i m_i\, \mathbf g \cdot \mathbf x_i` of the selected nodes."""
        return float(sum(-np.dot(nl.mass.values, nl.position.values @ self.g)
                         for nl in self._kin.selected(db)))

    def dt(self, db, state, derivs, t):
        gmag = float(np.linalg.norm(self.g))
        if gmag == 0.0:
            return (np.inf, "ConstantGravity: g = 0, no constraint")
        h = smallest_smoothing_length(self._kin.selected(db))
        if not np.isfinite(h):
            return (np.inf, "ConstantGravity: no nodes")
        vote = np.sqrt(2.0 * self.dt_factor * h / gmag)
        return (vote, f"ConstantGravity: sqrt(2 eta h_min/|g|) with eta={self.dt_factor:g}, "
                      f"h_min={h:.6g}, |g|={gmag:.6g}")
