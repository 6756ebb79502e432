r"""SelfGravity: Plummer-softened Newtonian gravity of the nodes on each other, by direct sum.

The pair sum is O(N^2) and evaluated with numpy in row blocks: block ``[s, e)`` forms the
``(e - s, N, dim)`` separation array once, so memory stays near ``_BLOCK_ENTRIES`` doubles
per block however large N is, and the arithmetic runs in vectorised loops. This keeps the
plugin pure Python (no compiled extension to build) and is adequate up to a few thousand
nodes; larger N wants a tree code.
"""

import numpy as np

from spheral import PhysicsError
from spheral.physics import Physics

from ._kinematics import Kinematics

__all__ = ["SelfGravity", "direct_sum"]

#: Target size (in doubles) of one block's separation array.
_BLOCK_ENTRIES = 1 << 20


def direct_sum(positions, masses, G, softening):
    r"""Softened gravitational acceleration and potential of every point due to all others.

    Parameters
    ----------
    positions : array_like, shape (n, dim)
    masses : array_like, shape (n,)
    G : float
        Gravitational constant (> 0).
    softening : float
        Plummer softening length :math:`\epsilon` (>= 0).

    Returns
    -------
    acceleration : ndarray, shape (n, dim)
    potential : ndarray, shape (n,)
        Specific potential :math:`\phi_i`; the total potential energy is
        :math:`\frac12 \sum_i m_i \phi_i`.

    Raises
    ------
    PhysicsError
        Bad shapes or non-finite input, or coincident points with ``softening = 0``.

    Notes
    -----
    Plummer softening (Plummer 1911; Aarseth 1963, MNRAS 126, 223):

    .. math::

        \mathbf a_i = G \sum_{j \ne i} m_j
            \frac{\mathbf x_j - \mathbf x_i}{(|\mathbf x_j - \mathbf x_i|^2 + \epsilon^2)^{3/2}},
        \qquad
        \phi_i = -G \sum_{j \ne i} \frac{m_j}{(|\mathbf x_j - \mathbf x_i|^2 + \epsilon^2)^{1/2}}.

    The 3-D force law is used in every dimension: in 1-D and 2-D runs the nodes are point
    masses constrained to a line or plane, not infinite sheets or rods.
    """
    x = np.ascontiguousarray(positions, dtype=np.float64)
    m = np.ascontiguousarray(masses, dtype=np.float64)
    if x.ndim != 2 or m.shape != (x.shape[0],):
        raise PhysicsError(
            f"direct_sum: positions must be (n, dim) and masses (n,), got {x.shape} and {m.shape}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(m))):
        raise PhysicsError("direct_sum: positions and masses must be finite")
    n, dim = x.shape
    acc = np.zeros((n, dim))
    phi = np.zeros(n)
    eps2 = float(softening) ** 2
    rows = max(1, min(n, _BLOCK_ENTRIES // max(1, n * dim)))
    for s in range(0, n, rows):
        e = min(n, s + rows)
        sep = x[None, :, :] - x[s:e, None, :]                  # (b, n, dim): x_j - x_i
        r2 = np.einsum("bnk,bnk->bn", sep, sep) + eps2
        local = np.arange(e - s)
        r2[local, s + local] = np.inf                          # no self-interaction
        with np.errstate(divide="ignore"):
            inv_r = 1.0 / np.sqrt(r2)
        if not np.all(np.isfinite(inv_r)):
            i, j = np.argwhere(~np.isfinite(inv_r))[0]
            raise PhysicsError(
                f"direct_sum: points {s + i} and {j} coincide and softening is 0; "
                f"give SelfGravity a positive softening length")
        w = m[None, :] * inv_r                                 # m_j / r_ij
        phi[s:e] = -G * w.sum(axis=1)
        acc[s:e] = G * np.einsum("bn,bnk->bk", w * inv_r * inv_r, sep)
    return acc, phi


class SelfGravity(Physics):
    r"""Newtonian self-gravity of the selected node lists, Plummer-softened, by direct sum.

    Contributes ``"delta velocity gravity"`` to the wildcard velocity policy; used alone it
    also advances position and velocity (see :mod:`spheral_gravity._kinematics`). Every
    selected node list attracts every other one.

    Parameters
    ----------
    G : float
        Gravitational constant in the problem's units (> 0).
    softening : float
        Plummer softening length :math:`\epsilon` (> 0).
    node_lists : sequence of NodeList or str, optional
        Node lists that attract each other (default: all of them).
    dt_factor : float, optional
        Accuracy parameter :math:`\eta` of the time-step vote (default 0.05).

    Attributes
    ----------
    max_acceleration : float or None
        Largest :math:`|\mathbf a|` of the last derivative evaluation.

    Notes
    -----
    Acceleration and potential as in :func:`direct_sum`. The time-step vote is the usual
    N-body criterion (Springel 2005, MNRAS 364, 1105; Spheral ``NBodyGravity::dt``):

    .. math:: \Delta t = \sqrt{2 \eta \epsilon / |\mathbf a|_{max}}

    with :math:`|\mathbf a|_{max}` from the last evaluation (computed on the spot before
    the first one).

    Examples
    --------
    >>> from spheral_gravity import SelfGravity
    >>> gravity = SelfGravity(G=1.0, softening=0.01)
    """

    # the direct sum reads every node: not on a problem divided between MPI ranks
    local_physics = False

    def __init__(self, G, softening, node_lists=None, dt_factor=0.05):
        super().__init__()
        for name, value in (("G", G), ("softening", softening), ("dt_factor", dt_factor)):
            if not (isinstance(value, (int, float, np.floating)) and np.isfinite(value)
                    and value > 0):
                raise PhysicsError(
                    f"package 'SelfGravity': {name} must be a positive number, got {value!r}")
        self.G = float(G)
        self.softening = float(softening)
        self.dt_factor = float(dt_factor)
        self.max_acceleration = None
        self._kin = Kinematics(self.label(), node_lists)

    def label(self):
        return "SelfGravity"

    def register_state(self, db, state):
        self._kin.register_state(db, state)

    def register_derivatives(self, db, derivs):
        self._kin.register_derivatives(db, derivs)

    def _gather(self, db, state=None):
        lists = self._kin.selected(db)
        if state is None:
            pos = [nl.position.values for nl in lists]
            mass = [nl.mass.values for nl in lists]
        else:
            pos = [state["position|" + nl.name].values for nl in lists]
            mass = [state["mass|" + nl.name].values for nl in lists]
        return lists, np.concatenate(pos), np.concatenate(mass)

    def accelerations(self, db, state=None):
        """``(node_lists, acceleration (N, dim), potential (N,))`` over the selected lists.

        Reads ``state`` if given, else the node lists' own fields.
        """
        lists, x, m = self._gather(db, state)
        acc, phi = direct_sum(x, m, self.G, self.softening)
        return lists, acc, phi

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        lists, acc, _ = self.accelerations(db, state)
        k = 0
        for nl in lists:
            n = nl.n_internal
            derivs["delta velocity gravity|" + nl.name].values[...] = acc[k:k + n]
            k += n
        self.max_acceleration = float(np.sqrt((acc * acc).sum(axis=1).max())) if k else 0.0
        self._kin.fill_position_rate(db, state, derivs)

    def potential_energy(self, db):
        r"""Total potential energy :math:`\frac12 \sum_i m_i \phi_i` of the current positions."""
        _, x, m = self._gather(db)
        _, phi = direct_sum(x, m, self.G, self.softening)
        return 0.5 * float(np.dot(m, phi))

    def dt(self, db, state, derivs, t):
        if self.max_acceleration is None:
            _, acc, _ = self.accelerations(db, state)
            self.max_acceleration = (float(np.sqrt((acc * acc).sum(axis=1).max()))
                                     if len(acc) else 0.0)
        a = self.max_acceleration
        if a == 0.0:
            return (np.inf, "SelfGravity: zero acceleration, no constraint")
        vote = np.sqrt(2.0 * self.dt_factor * self.softening / a)
        return (vote, f"SelfGravity: sqrt(2 eta softening/|a|max) with eta={self.dt_factor:g}, "
                      f"softening={self.softening:g}, |a|max={a:.6g}")
