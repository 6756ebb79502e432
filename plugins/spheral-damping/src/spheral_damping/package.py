r"""VelocityDamping: relax velocities toward rest, e.g. to settle initial conditions."""

import numpy as np

from spheral import PhysicsError
from spheral.physics import Physics
from spheral.state import IncrementState

from .policy import DampedIncrementState

__all__ = ["VelocityDamping"]


class VelocityDamping(Physics):
    r"""Replace the velocity policy by a :class:`DampedIncrementState` with time scale ``tau``.

    The packages that move the nodes (hydro, gravity) register velocity with an
    ``IncrementState``; this package, appended after them, swaps that policy for a damped
    one with the same dependencies and derivative matching, so

    .. math:: \dot{\mathbf v} = \sum_k \mathbf a_k - \mathbf v / \tau.

    Typical use: settle a noisy initial configuration into equilibrium (e.g. a
    hydrostatic atmosphere), then drop the package or set :attr:`tau` to ``inf``.

    Parameters
    ----------
    tau : float
        Damping time (> 0; ``inf`` switches damping off). Settable between steps.
    node_lists : sequence of NodeList or str, optional
        Node lists to damp (default: all).

    Raises
    ------
    PhysicsError
        At registration, when no package registered a velocity policy before this one, or
        the policy there is not a plain ``IncrementState`` (its meaning would be lost); in
        :meth:`pre_step_initialize`, when a package registered after this one replaced the
        damped policy again. Append VelocityDamping after the packages it damps.

    Notes
    -----
    The damping adds no time-step constraint (the policy is unconditionally stable); the
    package abstains from the time-step vote.

    Examples
    --------
    >>> from spheral_damping import VelocityDamping
    >>> settle = VelocityDamping(tau=0.05)
    """

    # each node on its own: runs on a problem divided between MPI ranks
    local_physics = True
    hook_writes = ()   # pre_step_initialize only checks the policy; it writes no field

    def __init__(self, tau, node_lists=None):
        super().__init__()
        self._names = None if node_lists is None else tuple(
            getattr(nl, "name", nl) for nl in node_lists)
        self._policies = {}  # node-list name -> DampedIncrementState
        self.tau = tau

    @property
    def tau(self):
        return self._tau

    @tau.setter
    def tau(self, value):
        DampedIncrementState(value)  # validates
        self._tau = float(value)
        for policy in self._policies.values():
            policy.tau = self._tau

    def label(self):
        return "VelocityDamping"

    def _selected(self, db):
        if self._names is None:
            return db.node_lists
        have = {nl.name: nl for nl in db.node_lists}
        missing = [n for n in self._names if n not in have]
        if missing:
            raise PhysicsError(f"package {self.label()!r}: node list(s) {missing} are not in "
                               f"the database, which has {sorted(have)}")
        return tuple(have[n] for n in self._names)

    def register_state(self, db, state):
        for nl in self._selected(db):
            key = state.key(nl.velocity)
            current = state.policy(key)
            if current is None:
                raise PhysicsError(
                    f"package {self.label()!r}: no velocity policy on {key!r} to damp; append "
                    f"VelocityDamping after the packages that move node list {nl.name!r} "
                    f"(e.g. SPH or ConstantGravity)")
            if current is self._policies.get(nl.name):
                continue
            if type(current) is not IncrementState:
                raise PhysicsError(
                    f"package {self.label()!r}: the velocity policy on {key!r} is "
                    f"{type(current).__name__}, not a plain IncrementState; replacing it by a "
                    f"damped increment would drop its behaviour")
            policy = self._policies.get(nl.name)
            if (policy is None or policy.dependencies != current.dependencies
                    or policy.wildcard_derivs != current.wildcard_derivs):
                policy = DampedIncrementState(self._tau, depends_on=current.dependencies,
                                              wildcard_derivs=current.wildcard_derivs)
                self._policies[nl.name] = policy
            state.enroll(nl.velocity, policy)

    def register_derivatives(self, db, derivs):
        pass  # the damping acts in the policy; the accelerations come from other packages

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        pass

    def pre_step_initialize(self, db, state, derivs):
        for nl in self._selected(db):
            key = state.key(nl.velocity)
            if state.policy(key) is not self._policies.get(nl.name):
                raise PhysicsError(
                    f"package {self.label()!r}: the damped velocity policy on {key!r} was "
                    f"replaced by {state.policy(key)!r} from a package registered after "
                    f"VelocityDamping; append VelocityDamping after the packages it damps")

    def dt(self, db, state, derivs, t):
        return (np.inf, f"VelocityDamping: unconditionally stable (tau={self._tau:g})")
