r"""Update policies of the hydro packages: pressure, sound speed and compatible energy.

:class:`PressurePolicy` and :class:`SoundSpeedPolicy` recompute derived state from the
node list's equation of state after mass density and specific thermal energy have been
updated. :class:`SpecificThermalEnergyPolicy` advances the specific thermal energy of every
fluid node list at once with the compatibly differenced work of Owen (2014), which returns
the change of kinetic energy of each interacting pair exactly as thermal energy, so total
energy is conserved to round-off.
"""

import numpy as np

from ... import threads as _threads

from ..._kernels import _eos
from ..._kernels import _policy_ops as _ops
from ...eos import _flat_same, fused_form_of
from ...errors import MissingDerivativeError, PolicyError
from ...field import Field
from ...field_names import HydroFieldNames as HFN
from ...field_names import INCREMENT_PREFIX, KEY_SEPARATOR
from ...state.policies import (
    OP_COMPATIBLE_ENERGY,
    OP_EOS_PRESSURE,
    OP_EOS_SOUND_SPEED,
    FieldUpdatePolicy,
    IncrementBoundedState,
    IncrementState,
    UpdatePolicyBase,
    register_compiled_op,
)

__all__ = ["PressurePolicy", "SoundSpeedPolicy", "SpecificThermalEnergyPolicy", "PairAccelerations"]

#: the splits of a pair's work in the compatible energy (SpecificThermalEnergyPolicy)
ENERGY_WEIGHTINGS = ("monotone", "predicted", "dudt")


def _eos_of(key, field):
    eos = getattr(field.node_list, "eos", None)
    if eos is None:
        raise PolicyError(
            f"{key!r}: node list {field.node_list.name!r} has no equation of state; "
            "give the FluidNodeList an eos (e.g. spheral.GammaLawGas)")
    return eos


class _EOSPolicy(FieldUpdatePolicy):
    """Shared body: ``f = eos.<method>(rho, eps)`` on the internal nodes of one node list.

    The field is replaced only if every value is finite (check, then write), so State
    needs no snapshot of it. An EOS with a compiled form (``EquationOfState.fused_form``)
    is evaluated by one compiled call that checks every value without storing it and then
    stores (``spheral._kernels._eos.update_pressure`` / ``update_sound_speed``); any other
    EOS writes into scratch storage kept by the policy, which is checked and copied.
    """

    _method = None
    _checks_finite = True
    overwrites = True   # every internal value from rho and eps; the old one is never read

    def __init__(self):
        super().__init__(depends_on=(HFN.mass_density, HFN.specific_thermal_energy))
        self._scratch = {}

    def _fused(self, form, rho, eps, target):
        # the compiled check-then-write of the subclass: -1, the first bad index, or None
        # (no compiled pass)
        return None

    def update(self, key, state, derivs, multiplier, t, dt):
        f = state[key]
        nl = f.node_list.name
        rho = state[HFN.mass_density + KEY_SEPARATOR + nl]
        eps = state[HFN.specific_thermal_energy + KEY_SEPARATOR + nl]
        target = f.values
        eos = _eos_of(key, f)
        form = fused_form_of(eos)
        r, e = rho.values, eps.values
        if form is not None and _flat_same(target, r, e):
            bad = self._fused(form, r, e, target)
            if bad is not None:
                if bad >= 0:
                    self._raise(key, f, eos, r, e)
                return
        new = self._scratch.get(key)
        if new is None or new.shape != target.shape:
            new = self._scratch[key] = np.empty(target.shape)
        getattr(eos, self._method)(rho.values, eps.values, out=new)
        if _ops.replace(target.reshape(-1), new.reshape(-1)) >= 0:
            from ...state.policies import raise_nonfinite
            raise_nonfinite(key, f, new.copy(), f"{type(self).__name__} update")

    def _raise(self, key, f, eos, rho, eps):
        from ...state.policies import raise_nonfinite
        raise_nonfinite(key, f, getattr(eos, self._method)(rho, eps),
                        f"{type(self).__name__} update")

    def update_as_increment(self, key, state, derivs, multiplier, t, dt):
        self.update(key, state, derivs, multiplier, t, dt)

    def independent(self):
        return False


class PressurePolicy(_EOSPolicy):
    r"""Pressure from the node list's EOS: :math:`P_i = P(\rho_i, \varepsilon_i)`.

    Depends on ``"mass density"`` and ``"specific thermal energy"``; attach it to a
    ``"pressure"`` field (Spheral's src/Hydro/PressurePolicy.cc).

    Raises
    ------
    PolicyError
        If the field's node list has no ``eos``.
    """

    _method = "pressure"

    def _fused(self, form, rho, eps, target):
        return _eos.update_pressure(form, rho, eps, target)


class SoundSpeedPolicy(_EOSPolicy):
    r"""Sound speed from the node list's EOS: :math:`c_i = c(\rho_i, \varepsilon_i)`.

    Depends on ``"mass density"`` and ``"specific thermal energy"``; attach it to a
    ``"sound speed"`` field (Spheral's src/Hydro/SoundSpeedPolicy.cc).

    Raises
    ------
    PolicyError
        If the field's node list has no ``eos``.
    """

    _method = "sound_speed"

    def _fused(self, form, rho, eps, target):
        return _eos.update_sound_speed(form, eps, target)


# State.update evaluates both with the EOS's compiled form, without calling update
register_compiled_op(PressurePolicy, OP_EOS_PRESSURE)
register_compiled_op(SoundSpeedPolicy, OP_EOS_SOUND_SPEED)


class PairAccelerations:
    """Per-pair accelerations of one derivative evaluation (a StateDerivatives entry).

    Attributes
    ----------
    i, j : ndarray of int64, shape (npairs,)
        Flat node indices (the hydro package's layout: fluid node lists in DataBase order,
        each list's internal then ghost nodes).
    values : ndarray of float64, shape (npairs, dim)
        Acceleration of node ``i`` due to node ``j``; node ``j``'s is ``-m_i/m_j`` times it.
    local : ndarray of int8, shape (npairs,)
        1 for pairs with a ghost node whose boundary image pair is not in the pair list:
        their work is given to node ``i`` alone (see :class:`SpecificThermalEnergyPolicy`).
    node_lists : tuple of str
        Names of the fluid node lists of the layout, in order.
    offsets : ndarray of int64, shape (n_lists + 1,)
        Start of each node list in the flat numbering.

    Notes
    -----
    :meth:`zero` is on demand: it marks the block, and ``values`` reads as zeros from
    then on (the array is filled at the first read), unless the hydro package claims the
    block with :meth:`resize` first -- its pair pass writes every pair's value, so the
    block (npairs x dim, 32 MB for a million pairs in 3D) is never cleared for nothing.
    The storage keeps spare rows, so a pair count that changes from step to step does not
    reallocate it.
    """

    def __init__(self, dim):
        self.dim = int(dim)
        self.i = np.zeros(0, dtype=np.int64)
        self.j = np.zeros(0, dtype=np.int64)
        self._buffer = np.zeros((0, self.dim))
        self._values = self._buffer
        self._zero_pending = False
        self.local = np.zeros(0, dtype=np.int8)
        self.node_lists = ()
        self.offsets = np.zeros(1, dtype=np.int64)
        #: the pair blocks, ghost rows and threads of the pass that wrote them
        #: (``Layout.schedule``), for the compatible-energy pass over the same pairs
        self.schedule = _threads._UNBLOCKED

    @property
    def values(self):
        if self._zero_pending:
            self._values.fill(0.0)
            self._zero_pending = False
        return self._values

    @values.setter
    def values(self, v):
        v = np.ascontiguousarray(v, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != self.dim:
            from ...errors import ShapeMismatchError
            raise ShapeMismatchError(
                f"{HFN.pair_accelerations!r}: values must have shape (npairs, {self.dim}), "
                f"got {v.shape}")
        self._buffer = self._values = v
        self._zero_pending = False

    def resize(self, npairs):
        """The ``(npairs, dim)`` block for a writer that sets every row; contents unspecified.

        A pending :meth:`zero` is dropped. Grows the storage by at least half when it
        must, and otherwise reuses it.
        """
        npairs = int(npairs)
        if npairs > self._buffer.shape[0]:
            cap = max(npairs, self._buffer.shape[0] + self._buffer.shape[0] // 2)
            self._buffer = np.empty((cap, self.dim))
        self._values = self._buffer[:npairs]
        self._zero_pending = False
        return self._values

    def zero(self):
        """Set every pair acceleration to 0 (on demand: at the next read of ``values``)."""
        self._zero_pending = True

    def clone(self):
        new = PairAccelerations(self.dim)
        new.assign(self)
        return new

    copy = clone

    def assign(self, other):
        self.i = other.i.copy()
        self.j = other.j.copy()
        if other._zero_pending:
            self.resize(len(other))
            self._zero_pending = True
        else:
            np.copyto(self.resize(len(other)), other._values)
        self.local = other.local.copy()
        self.node_lists = tuple(other.node_lists)
        self.offsets = other.offsets.copy()
        self.schedule = other.schedule      # read-only arrays: shared

    def __len__(self):
        return self._values.shape[0]

    def __repr__(self):
        return f"PairAccelerations(npairs={len(self)}, dim={self.dim})"


def _flat(fields, what):
    """Concatenate ``all_values`` of fields (no copy for a single field)."""
    if len(fields) == 1:
        return fields[0].all_values
    return np.concatenate([f.all_values for f in fields])


class SummedDensityPolicy(IncrementBoundedState):
    """The density policy of ``density_update="rigorous_sum"``: the continuity equation's
    increment within a stage (as :class:`~spheral.IncrementBoundedState`), while the hydro
    package sums the density from the positions before every evaluation. Implicit
    integrators leave it out of their unknowns (:meth:`implicit_form`): each candidate's
    density is the sum at its positions, which an unknown density would contradict."""

    def implicit_form(self, key, state):
        return []


class SpecificThermalEnergyPolicy(UpdatePolicyBase):
    r"""Compatibly differenced specific thermal energy update (Owen 2014).

    One policy for the whole ``"specific thermal energy|*"`` field list. It reads, from the
    StateDerivatives, the pair accelerations (``"pair-wise accelerations"``, a
    :class:`PairAccelerations`), the hydro acceleration (``"delta velocity hydro"``) and the
    ordinary energy rate (``"delta specific thermal energy"``, used only as the weight that
    splits each pair's work), and from the State mass and velocity.

    Notes
    -----
    For a pair with acceleration :math:`\mathbf{a}_{ij}` of node i
    (:math:`m_i\mathbf{a}_{ij} = -m_j\mathbf{a}_{ji}`) and time-centred velocities
    :math:`\mathbf{v}^{1/2} = \mathbf{v}^0 + \tfrac{\Delta t}{2}\mathbf{a}` (equal to
    :math:`(\mathbf{v}^0 + \mathbf{v}^1)/2` of the velocity update),

    .. math::

        \Delta u_{ij} = (\mathbf{v}_j^{1/2} - \mathbf{v}_i^{1/2})\cdot\mathbf{a}_{ij},\qquad
        \dot\varepsilon_i \mathrel{+}= w_{ij}\Delta u_{ij},\qquad
        \dot\varepsilon_j \mathrel{+}= (1 - w_{ij})\frac{m_i}{m_j}\Delta u_{ij},

    so :math:`m_i\dot\varepsilon_i + m_j\dot\varepsilon_j = m_i\Delta u_{ij}`, minus the
    pair's kinetic-energy rate. With ``weighting="dudt"`` the split weight is Spheral's
    :math:`w_{ij} = s_i/(s_i+s_j)`, :math:`s = \max(\epsilon,
    \dot\varepsilon^0\,\mathrm{sgn}\,\Delta u_{ij})` (src/Hydro/SpecificThermalEnergyPolicy.cc).
    J. M. Owen, "A compatibly differenced total energy conserving form of SPH", Int. J.
    Numer. Meth. Fluids 75, 749-774 (2014).

    With ``weighting="predicted"`` (the default) the monotone split below weighs by the energies each node's own
    rate predicts at the end of the update, :math:`u_i + \Delta t\,(du/dt)_i` (their ghost
    rows imaging their sources), instead of those at its beginning. At a cold start, where
    every beginning energy is zero, a pair of cold nodes that a newly heated neighbour
    pushes apart would otherwise share that expansion's cooling by mass and go below zero
    (-1.8e-5 of the largest energy in a perturbed 2D Noh inflow); the predicted energies
    give it to the node the step heats. Every energy stays at or above zero there, and the
    scenes' norms move by under 1.3% (sod 3.190e-3 against 3.192e-3, planar Noh 0.05102
    against 0.05116, cylindrical Noh 0.636 against 0.628).

    With ``weighting="monotone"`` it is :math:`\chi w^{m}_{ij} + (1 -
    \chi) w_{ij}`, :math:`\chi = |u_i - u_j|/(|u_i| + |u_j|)` of the specific energies at
    the beginning of the update. :math:`w^{m}` gives the pair's work :math:`\Delta E =
    m_i \Delta u_{ij} \Delta t` to the colder node when it heats and to the hotter one
    when it cools until the two specific energies meet, and shares the rest in proportion
    to the masses (the monotonic weighting of Spheral's 2004 version of the same file).
    Where the energies are alike the rate weighting rules; where one node is cold next to
    a hot one, the cold node no longer takes half of a cooling pair's work. Deliberate
    change from Spheral: with the rate weighting alone, two nodes with small rates split
    a cooling pair 50/50 whatever their energies, which drives cold gas ahead of a blast
    below zero (Spheral's own 3D Sedov set-up at n = 20: a minimum of -0.84, 1.8 times the
    exact peak density and a density L1 of 3.2, against +8e-4, 0.56 and 0.31 with the
    monotone split). The monotone split spreads a shock's heating over about one more node
    ahead of the front: on Spheral's planar Noh set-up the thermal-energy and pressure
    norms grow by up to 20%, the density norms fall by 2-5% and the wall-heating error
    halves.

    The velocity policy must depend on ``"specific thermal energy"`` so that this policy
    sees the beginning-of-stage velocities :math:`\mathbf{v}^0`. Ghost nodes take part with
    the ghost values of velocity (State), hydro acceleration and energy rate (the hydro
    package copies boundary values into those in ``finalize_derivatives``). Only internal
    nodes are updated. A ghost pair and its exact image pair (node i with the ghost of
    k, node k with the ghost of i) split symmetrically conserve energy together, as in
    Spheral. Pairs flagged ``local`` -- the hydro package flags the ghost pairs whose image
    pair is missing, which boundaries whose ghost bands follow each node's own h do not
    always provide -- give node i the work done on it, :math:`-\mathbf{a}_{ij}\cdot
    \mathbf{v}_i^{1/2}`, and nothing to the ghost, which keeps the total energy of the
    internal nodes exact whatever ghost set the boundaries build. Deliberate change from
    Spheral: the local split is not Galilean invariant (heat moves across the pair in
    proportion to the velocity), so it is kept to those unmatched pairs.

    Every other registered energy rate of a node list, ``"delta specific thermal energy
    ...|<node list>"`` (the hydro package's artificial conductivity, a
    :class:`~spheral.HeatConduction` package's rate: pairwise exchanges that
    conserve thermal energy by themselves), is added to the rate of each node.

    Implicit integrators replace this policy by :meth:`implicit_form` for their steps.

    ``update_as_increment`` (predictor stages) falls back to the plain increment
    :math:`\varepsilon \mathrel{+}= \Delta t\,\dot\varepsilon^0` (plus the conduction
    rate, where registered).

    The update is atomic: with one node list the compiled pair pass applies the increment
    itself, checking every new value before it writes any; with several, every list is
    checked before any is written. A non-finite result leaves all energies unchanged.

    Parameters
    ----------
    refresh_ghosts : callable, optional
        ``refresh_ghosts(fields)`` copies boundary values into the ghost nodes of the
        velocity fields (and, with the monotone weighting, the energy fields) before the
        work is computed (the hydro package passes its boundaries' ``apply_ghost_boundary``).
    weighting : {"monotone", "predicted", "dudt"}, optional
        The split of each pair's work (see Notes; default "predicted").

    Raises
    ------
    MissingDerivativeError
        If the pair accelerations or the acceleration/energy-rate fields are not registered.
    PolicyError
        If the pair data were built for different node lists than the State holds, or for
        an unknown ``weighting``.
    """

    def __init__(self, refresh_ghosts=None, weighting="predicted"):
        self._predicted = {}        # node list name -> scratch Field of predicted energies
        super().__init__(depends_on=())
        if weighting not in ENERGY_WEIGHTINGS:
            raise PolicyError(f"SpecificThermalEnergyPolicy: weighting must be one of "
                              f"{list(ENERGY_WEIGHTINGS)}, got {weighting!r}")
        self.weighting = weighting
        # wildcard: the increment fallback sums the conduction rate too, where registered
        self._increment = IncrementState(wildcard_derivs=True)
        self._refresh_ghosts = refresh_ghosts

    def independent(self):
        return False

    def _require(self, derivs, key):
        if key not in derivs:
            raise MissingDerivativeError(
                f"SpecificThermalEnergyPolicy: {key!r} is not in the StateDerivatives; the "
                "hydro package must register it when compatible energy is on")
        return derivs[key]

    def update(self, key, state, derivs, multiplier, t, dt):
        from ..._kernels import _sph

        eps_fields = list(state.fields(HFN.specific_thermal_energy))
        if not eps_fields:
            return
        pairs = self._require(derivs, HFN.pair_accelerations)
        names = tuple(f.node_list.name for f in eps_fields)
        if names != tuple(pairs.node_lists):
            raise PolicyError(
                f"SpecificThermalEnergyPolicy for {key!r}: pair accelerations were built for "
                f"node lists {list(pairs.node_lists)}, the State holds specific thermal energy "
                f"on {list(names)}")
        acc, rate = [], []
        for f in eps_fields:
            nl = KEY_SEPARATOR + f.node_list.name
            acc.append(self._require(derivs, HFN.hydro_acceleration + nl))
            rate.append(self._require(derivs, INCREMENT_PREFIX + HFN.specific_thermal_energy + nl))
        vel = [state[HFN.velocity + KEY_SEPARATOR + n] for n in names]
        monotone = self.weighting == "monotone"
        predicted = self.weighting == "predicted"
        # ghost velocities (and energies, which the monotone split reads) must image the
        # current internal ones (integrators may apply several updates in a row without a
        # ghost refresh, e.g. RK4's final sum); with the predicted split in the refresh of
        # the predicted energies, one exchange on a divided problem, as the compiled update
        if predicted:
            u_fields = self.predicted_energies(eps_fields, rate, multiplier, also=vel)
        elif self._refresh_ghosts is not None and any(f.node_list.n_ghost
                                                      or f.node_list.divided for f in vel):
            self._refresh_ghosts(vel + eps_fields if monotone else vel)
        m = _flat([state[HFN.mass + KEY_SEPARATOR + n] for n in names], "mass")
        v = _flat(vel, "velocity")
        a = _flat(acc, "acceleration")
        r0 = _flat(rate, "energy rate")
        n_total = int(pairs.offsets[-1])
        if m.shape[0] != n_total:
            raise PolicyError(
                f"SpecificThermalEnergyPolicy for {key!r}: pair accelerations were built for "
                f"{n_total} nodes (internal + ghost), the State has {m.shape[0]}; ghost nodes "
                "changed between the derivative evaluation and this update")
        dim = v.shape[1]
        out = self._rate_buffer(n_total)      # zeroed by the pair pass (zero=True)
        # the energies the split reads (with one list the field's own storage, which the
        # pass increments only after its pair sums)
        if predicted:
            u = np.ascontiguousarray(_flat(u_fields, "energy"))
        else:
            u = np.ascontiguousarray(_flat(eps_fields, "energy")) if monotone else None
        args = (pairs.i, pairs.j, dim, np.ascontiguousarray(m), np.ascontiguousarray(v),
                np.ascontiguousarray(a), np.ascontiguousarray(r0), pairs.values, pairs.local,
                0.5 * multiplier, out)
        others = [self._other_rates(derivs, n) for n in names]
        if len(eps_fields) == 1 and not others[0]:
            # one list: the pair pass applies the increment too (check, then write)
            f = eps_fields[0]
            if _sph.compatible_energy(*args, zero=True, eps=f.values, multiplier=multiplier,
                                      **_threads._at_most_now(pairs.schedule), u=u) >= 0:
                self._raise_nonfinite(state, f, out[:f.node_list.n_internal], multiplier)
            return
        _sph.compatible_energy(*args, zero=True, **_threads._at_most_now(pairs.schedule), u=u)
        rates = [out[start:start + f.node_list.n_internal]
                 for f, start in zip(eps_fields, pairs.offsets[:-1])]
        for r, extra in zip(rates, others):
            for c in extra:
                r += c.values
        # every list is checked before any is written: the policy is atomic
        for f, r in zip(eps_fields, rates):
            if _ops.first_bad_increment(f.values, r, multiplier) >= 0:
                self._raise_nonfinite(state, f, r, multiplier)
        for f, r in zip(eps_fields, rates):
            if _ops.increment(f.values, r, multiplier) >= 0:
                self._raise_nonfinite(state, f, r, multiplier)

    def predicted_energies(self, eps_fields, rates, multiplier, also=()):
        """The specific thermal energies the ``"predicted"`` split weighs by: each node's
        energy at the end of the update by its own rate, ``u + multiplier * DepsDt``, in
        scratch Fields whose ghost rows image their sources (through the package's ghost
        refresh, which also refreshes the Fields ``also`` when there is one), so that an
        image pair is split as its pair is."""
        out = []
        for f, r in zip(eps_fields, rates):
            nl = f.node_list
            p = self._predicted.get(nl.name)
            if p is None or p.node_list is not nl:
                p = self._predicted[nl.name] = Field("predicted specific thermal energy", nl)
            # every row: the ghost rows from the ghosts' own energies and rates, which the
            # refresh below (when the package gives one) makes images of their sources
            np.add(f.all_values, multiplier * r.all_values, out=p.all_values)
            out.append(p)
        if self._refresh_ghosts is not None and any(f.node_list.n_ghost or f.node_list.divided
                                                    for f in out):
            self._refresh_ghosts(list(also) + out)
        return out

    @staticmethod
    def _other_rates(derivs, name):
        """The energy rates on node list ``name`` besides the hydro's (its artificial
        conductivity, a heat-conduction package's): every ``"delta specific thermal
        energy ...|name"``, which the update adds to the compatible rate."""
        main = INCREMENT_PREFIX + HFN.specific_thermal_energy + KEY_SEPARATOR + name
        suffix = KEY_SEPARATOR + name
        return [derivs[k] for k in derivs.keys_with_prefix(INCREMENT_PREFIX + HFN.specific_thermal_energy)
                if k != main and k.endswith(suffix)]

    def implicit_form(self, key, state):
        """The policies implicit integrators use instead (``ImplicitIntegrator``): a plain
        increment of each node list's specific thermal energy by the sum of its rates, an
        independent unknown of the implicit solve. The compatible split is an update
        between explicit stages; an implicit solve's candidates must not each increment
        the energy, which a dependent policy would do."""
        return [(state.key(f), IncrementState(wildcard_derivs=True))
                for f in state.fields(HFN.specific_thermal_energy)]

    def _rate_buffer(self, n):
        # the per-node energy rate the pair pass sums into, kept between updates (the pass
        # zeroes it)
        buf = getattr(self, "_rate", None)
        if buf is None or buf.shape[0] < n:
            buf = self._rate = np.empty(max(n, 1))
        return buf[:n]

    @staticmethod
    def _raise_nonfinite(state, f, rate, multiplier):
        from ...state.policies import raise_nonfinite
        raise_nonfinite(state.key(f), f, f.values + multiplier * rate, "compatible energy update")

    _checks_finite = True

    def update_as_increment(self, key, state, derivs, multiplier, t, dt):
        for f in state.fields(HFN.specific_thermal_energy):
            self._increment.update(state.key(f), state, derivs, multiplier, t, dt)


# one node list without conduction: State.update runs the compiled pair pass itself
register_compiled_op(SpecificThermalEnergyPolicy, OP_COMPATIBLE_ENERGY)
