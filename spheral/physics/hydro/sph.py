r"""The SPH hydrodynamics package (Spheral's SPH, Owen 2014 compatible-energy form).

The package is written like any third-party package: it registers its state, derivatives
and policies, and the integrators know nothing of it. Registration (Spheral's
"Registration Example: SPH-Like Packages"), per fluid node list:

=============================  ============================================================
state                          policy
=============================  ============================================================
``mass``                       none
``mass density``               IncrementBoundedState(rho_min, rho_max) ("rigorous_sum",
                               "integrate") or ReplaceBoundedState ("sum")
``position``                   IncrementState, depends on specific thermal energy
``velocity``                   IncrementState (wildcard derivatives), depends on position and
                               specific thermal energy
``specific thermal energy``    SpecificThermalEnergyPolicy (one for all lists, compatible
                               energy) or IncrementState
``pressure``, ``sound speed``  PressurePolicy, SoundSpeedPolicy
``grad h corrections``         none (recomputed in ``initialize``)
=============================  ============================================================

Derivatives: ``delta velocity hydro``, ``delta position``, ``delta mass density``,
``delta specific thermal energy``, ``velocity gradient``, ``weighted neighbor sum``,
``max viscous pressure``; ``new mass density`` ("sum"), ``XSPH weight sum`` and
``XSPH delta vi`` (XSPH only), ``pair-wise accelerations`` (compatible energy only).
The artificial viscosity runs as a pre-subpackage and the smoothing-scale update as a
post-subpackage.
"""

import numpy as np

from ... import threads as _threads
from ...errors import PhysicsError, ValidationError
from ...field import Field, FieldList
from ...field_names import HydroFieldNames as HFN
from ...field_names import KEY_SEPARATOR
from ...nodes import FluidNodeList
from ...state.base import StateBase
from ...state.policies import IncrementBoundedState, IncrementState, ReplaceBoundedState
from ..base import Physics
from ..smoothing_scale import H_METHODS, SmoothingScale
from ..viscosity import ArtificialViscosity, MonaghanGingoldViscosity
from ...boundaries._plan import refresh_ghosts
from ..._kernels import _sph
from ..._kernels._registry import claim_data, field_data
from . import _passes, _votes
from ._image_pairs import unpaired
from ._layout import layout_of
from .policies import (ENERGY_WEIGHTINGS, PairAccelerations, PressurePolicy, SoundSpeedPolicy,
                       SpecificThermalEnergyPolicy, SummedDensityPolicy)

__all__ = ["SPH", "DENSITY_UPDATES"]

DENSITY_UPDATES = ("rigorous_sum", "sum", "integrate")

_DT_KINDS = ("Courant", "viscous Courant", "velocity divergence", "acceleration")


def _check_number(name, value, lo=None, lo_open=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValidationError(f"SPH: parameter {name!r} must be a number, got {value!r}") from None
    if not np.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)):
        rel = ">" if lo_open else ">="
        raise ValidationError(f"SPH: parameter {name!r} must be finite and {rel} {lo}, got {value!r}")
    return v


class SPH(Physics):
    r"""Smoothed particle hydrodynamics with compatible energy and grad-h corrections.

    Parameters
    ----------
    db : DataBase
        Node lists to evolve; every :class:`~spheral.FluidNodeList` takes part.
    kernel : spheral.kernels.Kernel
        Interpolation kernel (its ``kernel_extent`` should match the node lists').
    Q : ArtificialViscosity, optional
        Artificial viscosity; default ``MonaghanGingoldViscosity(Cl=1, Cq=1)``.
    cfl : float, optional
        Courant factor of the time-step vote (default 0.25).
    compatible_energy : bool, optional
        Owen (2014) compatibly differenced energy (default True): total energy is
        conserved to round-off.
    energy_weighting : {"predicted", "monotone", "dudt"}, optional
        How the compatible energy splits each pair's work between its two nodes:
        "monotone" moves their specific energies towards each other where they differ, so a
        cold node is not cooled below zero next to a hot one; "predicted" (default) does so
        with the energies the step's own rates predict at its end, which also holds at a
        cold start; "dudt" is Spheral's split by the energy rates (see
        :class:`SpecificThermalEnergyPolicy`).
    gradh : bool, optional
        Grad-h correction :math:`\Omega_i` (default True).
    xsph : bool, optional
        Move nodes with the XSPH-smoothed velocity (default False).
    density_update : {"rigorous_sum", "sum", "integrate"}, optional
        "rigorous_sum" (default): :math:`\rho_i = m_i W(0, h_i) + \sum_{j \ne i} m_j
        W(x_{ij}, h_j)` (each neighbour's mass spread with its own h, same node list:
        Spheral's computeSPHSumMassDensity) recomputed from the current positions before
        every derivative evaluation, integrated by the continuity equation within a stage;
        "sum": the pair loop's sum :math:`\sum_j m_j W_{ij}(h_i)` replaces the density at
        the update; "integrate": continuity equation.
    h_update : {"ideal", "integrate", "fixed"}, optional
        Smoothing-scale evolution (default "ideal"), see :class:`SmoothingScale`.
    h_relaxation : float, optional
        Fraction of the ideal-H rule's change of h taken per replacement (default 1), see
        :class:`SmoothingScale`'s ``relaxation``.
    epsilon_tensile, n_tensile : float, optional
        Tensile-instability correction (Monaghan 2000) strength and power (default 0, 4).
    correct_velocity_gradient : bool, optional
        Linear correction :math:`\partial v = (\sum m_j v_{ij}\otimes\nabla W)M^{-1}` of
        the velocity gradient (default True).
    conductivity : float, optional
        Coefficient :math:`\alpha_u \ge 0` of the artificial conductivity (Price 2008;
        default 0, off, as in Spheral's SPH). When positive, the package registers
        ``"delta specific thermal energy conduction"``, a pairwise exchange of thermal
        energy that conserves the total, and the energy update adds it (see Notes).

    implicit_cfl : float, optional
        Courant factor of the implicit vote (:meth:`dt_implicit`, default 1): an implicit
        step of the hydro stays within ``implicit_cfl / cfl`` times the explicit vote.

    Raises
    ------
    ValidationError
        For an option outside its allowed values.

    Notes
    -----
    With :math:`\tilde P_i = P_i/(\Omega_i\rho_i^2)` and :math:`\Pi_i` the viscous term,

    .. math::

        \dot{\mathbf{v}}_i = -\sum_j m_j\left[(\tilde P_i + \tfrac12\Pi_i)\nabla W_{ij}(h_i)
            + (\tilde P_j + \tfrac12\Pi_j)\nabla W_{ij}(h_j)\right],\quad
        \dot\varepsilon_i = \sum_j m_j (\tilde P_i + \tfrac12\Pi_i)\,
            \mathbf{v}_{ij}\cdot\nabla W_{ij}(h_i),

    :math:`\Omega_i = -\sum_j \eta_{ij} w'(\eta_{ij}) / (d\sum_j w(\eta_{ij}))` (Springel &
    Hernquist 2002, number-density form as Spheral's computeSPHOmegaGradhCorrection), and
    the time-step vote is the smallest over internal nodes of
    :math:`C h/c_i`, :math:`C h/(c_i + \sqrt{Q_i/\rho_i})`, :math:`C/|\nabla\cdot v|` and
    :math:`C\sqrt{h/|\dot{\mathbf{v}}|}`. J. M. Owen, Int. J. Numer. Meth. Fluids 75,
    749-774 (2014); Spheral's src/SPH/SPHEvaluateDerivatives.cc and SPHBase.cc.

    The artificial conductivity adds, per pair,

    .. math::

        \dot\varepsilon_i \mathrel{-}= m_j q_{ij},\quad
        \dot\varepsilon_j \mathrel{+}= m_i q_{ij},\quad
        q_{ij} = \alpha_u \sqrt{|P_i - P_j|/\bar\rho_{ij}}\,
            (\varepsilon_i - \varepsilon_j)\,\bar F_{ij}/\bar\rho_{ij},

    with :math:`\bar\rho_{ij}` the mean density and :math:`\bar F_{ij}` the mean of
    :math:`|\nabla W_{ij}(h_i)|` and :math:`|\nabla W_{ij}(h_j)|` (D. J. Price, J.
    Comput. Phys. 227, 10040 (2008), eqs. 28 and 30). It diffuses the entropy spikes a
    point blast leaves on a few nodes: without it, a lattice set-up of the multi-D Sedov
    problem at one node per h keeps the blast's entropy on the nodes of the lattice lines
    through the source, which then run ahead of the shock as jets (see
    :mod:`spheral.scenes.sedov`, whose defaults avoid them with 1.51 nodes per h).

    Examples
    --------
    >>> hydro = SPH(db, kernel=sph.kernels.WendlandC4(dim=1))     # doctest: +SKIP
    >>> [p.label() for p in hydro.pre_subpackages() + hydro.post_subpackages()]  # doctest: +SKIP
    ['MonaghanGingoldViscosity', 'SmoothingScale(ideal)']
    """

    # pairs within kernel reach only: runs on a problem divided between MPI ranks
    local_physics = True
    requires_connectivity = True

    def __init__(self, db, kernel, Q=None, cfl=0.25, compatible_energy=True, gradh=True,
                 xsph=False, density_update="rigorous_sum", h_update="ideal",
                 epsilon_tensile=0.0, n_tensile=4.0, correct_velocity_gradient=True,
                 conductivity=0.0, energy_weighting="predicted", implicit_cfl=1.0,
                 h_relaxation=1.0):
        super().__init__()
        for attr in ("kind", "norm", "kernel_extent", "dim"):
            if not hasattr(kernel, attr):
                raise ValidationError(f"SPH: parameter 'kernel' must be a spheral.kernels kernel, "
                                      f"got {kernel!r}")
        if db.dim is not None and kernel.dim != db.dim:
            raise ValidationError(f"SPH: kernel dimension {kernel.dim} differs from the "
                                  f"DataBase's {db.dim}")
        if density_update not in DENSITY_UPDATES:
            raise ValidationError(f"SPH: parameter 'density_update' must be one of "
                                  f"{list(DENSITY_UPDATES)}, got {density_update!r}")
        if h_update not in H_METHODS:
            raise ValidationError(f"SPH: parameter 'h_update' must be one of {list(H_METHODS)}, "
                                  f"got {h_update!r}")
        if Q is None:
            Q = MonaghanGingoldViscosity()
        if not isinstance(Q, ArtificialViscosity):
            raise ValidationError(f"SPH: parameter 'Q' must be an ArtificialViscosity, got {Q!r}")
        if not db.fluid_node_lists:
            raise ValidationError("SPH: the DataBase has no FluidNodeList")
        short = [(nl.name, nl.kernel_extent) for nl in db.fluid_node_lists
                 if nl.kernel_extent < kernel.kernel_extent]
        if short:
            # the neighbour search would miss pairs inside the kernel's support
            raise ValidationError(
                f"SPH: node list(s) {[n for n, _ in short]} have kernel_extent "
                f"{[e for _, e in short]}, smaller than the support of {type(kernel).__name__} "
                f"({kernel.kernel_extent}); create them with "
                f"kernel_extent=kernel.kernel_extent")
        self.db = db
        self.kernel = kernel
        self.Q = Q
        if getattr(Q, "kernel", None) is None:
            Q.kernel = kernel  # for the viscosity's start-up velocity gradient
        self.cfl = _check_number("cfl", cfl, 0.0, lo_open=True)
        self.implicit_cfl = _check_number("implicit_cfl", implicit_cfl, 0.0, lo_open=True)
        self.compatible_energy = bool(compatible_energy)
        if energy_weighting not in ENERGY_WEIGHTINGS:
            raise ValidationError(f"SPH: parameter 'energy_weighting' must be one of "
                                  f"{list(ENERGY_WEIGHTINGS)}, got {energy_weighting!r}")
        self.energy_weighting = energy_weighting
        self.gradh = bool(gradh)
        self.xsph = bool(xsph)
        self.density_update = density_update
        self.h_update = h_update
        self.epsilon_tensile = _check_number("epsilon_tensile", epsilon_tensile, 0.0)
        self.n_tensile = _check_number("n_tensile", n_tensile, 0.0)
        self.correct_velocity_gradient = bool(correct_velocity_gradient)
        self.conductivity = _check_number("conductivity", conductivity, 0.0)
        self.smoothing_scale = SmoothingScale(kernel, h_update, relaxation=h_relaxation)
        #: Sum the smoothing-scale package's ideal-H zeroth moments in the density pass of
        #: each derivative evaluation (one node list; the same values bit for bit) instead
        #: of a pair pass of their own.
        self.fuse_moments = True
        self._pre_subpackages.append(Q)
        self._post_subpackages.append(self.smoothing_scale)
        self.requires_reinitialize_ghosts = density_update == "rigorous_sum" or self.gradh
        # what initialize writes (the density sum and its equation of state, the grad-h
        # Omega): the integrators' restore points after the first evaluation copy only these
        writes = []
        if density_update == "rigorous_sum":
            writes += [HFN.mass_density, HFN.pressure, HFN.sound_speed]
        if self.gradh:
            writes.append(HFN.omega_gradh)
        self.hook_writes = tuple(writes)
        self._fields = {}
        self._field_epoch = 0           # counts new fields (register_state's kept record)
        self._registration = None
        self._policy_cache = {}
        self._pressure_policy = PressurePolicy()
        self._sound_speed_policy = SoundSpeedPolicy()
        self._pairs = PairAccelerations(kernel.dim)
        self._votes = None
        self._scratch = {}
        self.w0 = float(kernel.w(0.0))

    def label(self):
        return "SPH"

    # -- package-owned storage ---------------------------------------------------------------
    def _field(self, name, nl, shape=(), fill=0.0):
        key = (name, nl.name)
        f = self._fields.get(key)
        if f is None or f.node_list is not nl:
            f = Field(name, nl, shape, fill)
            self._fields[key] = f
            self._field_epoch += 1
            # the kept field tuples hold the fields it replaces
            for k in [k for k in self._scratch if k == "output fields"
                      or k.startswith("derivative fields ")]:
                del self._scratch[k]
        return f

    def _derivative_field(self, name, nl, shape):
        # every derivative the package registers is written in full by each evaluation
        # (the pair pass zeroes and sums its outputs, the node pass writes every internal
        # row, ghost rows are zeroed), so StateDerivatives.zero leaves them to be zeroed on
        # demand instead of filling them only to have them overwritten
        f = self._field(name, nl, shape)
        f.zero_on_demand = True
        return f

    def _derivative_fields(self, nl):
        """The derivative fields of ``nl`` (:meth:`_derivative_specs`), kept while the
        options that choose them stay the same."""
        key = (nl, self.density_update, self.xsph, self.conductivity > 0.0)
        cached = self._scratch.get("derivative fields " + nl.name)
        if cached is None or cached[0] != key:
            fields = tuple(self._derivative_field(name, nl, shape)
                           for name, shape in self._derivative_specs(nl))
            cached = self._scratch["derivative fields " + nl.name] = (key, fields)
        return cached[1]

    def _derivative_specs(self, nl):
        d = nl.dim
        specs = [(HFN.hydro_acceleration, (d,)), (HFN.delta_position, (d,)),
                 (HFN.delta_mass_density, ()), (HFN.delta_specific_thermal_energy, ()),
                 (HFN.velocity_gradient, (d, d)), (HFN.weighted_neighbor_sum, ()),
                 (HFN.max_viscous_pressure, ())]
        if self.density_update == "sum":
            specs.append((HFN.new_mass_density, ()))
        if self.xsph:
            specs += [(HFN.xsph_weight_sum, ()), (HFN.xsph_delta_v, (d,))]
        if self.conductivity > 0.0:
            specs.append((HFN.delta_specific_thermal_energy_conduction, ()))
        return specs

    def pressure(self, nl):
        """The package's pressure Field on node list ``nl``."""
        return self._field(HFN.pressure, nl)

    def sound_speed(self, nl):
        """The package's sound-speed Field on node list ``nl``."""
        return self._field(HFN.sound_speed, nl)

    def omega(self, nl):
        """The package's grad-h correction Field on node list ``nl``."""
        return self._field(HFN.omega_gradh, nl, fill=1.0)

    def restart_fields(self):
        out = {f"{nl} {name}": f for (name, nl), f in self._fields.items()
               if name in (HFN.pressure, HFN.sound_speed, HFN.omega_gradh)}
        if self._votes is not None:
            # the dt votes of the last evaluation, each at the node that cast it (_votes)
            votes, where, offsets, names = self._votes
            out.update(_votes.as_fields(votes, where, offsets, names,
                                        lambda n: self._fields[(HFN.pressure, n)].node_list))
            out["dt vote node lists"] = "\n".join(names)
        return out

    def restore_restart_fields(self, values):
        for name, f in self.restart_fields().items():
            if isinstance(f, Field) and f.name != _votes.VOTES and name in values:
                f.values[...] = values[name]
        self._votes = None
        if "dt vote node lists" not in values:
            return
        names = tuple(str(values["dt vote node lists"]).split("\n"))
        if "dt votes" in values:                # a file that stores the four votes alone
            self._votes = (np.array(values["dt votes"], dtype=np.float64),
                           np.array(values["dt vote nodes"], dtype=np.int64),
                           np.array(values["dt vote offsets"], dtype=np.int64), names)
        else:
            self._votes = _votes.from_values(values, names, len(_DT_KINDS))

    # -- registration --------------------------------------------------------------------------
    def register_state(self, db, state):
        lists = db.fluid_node_lists
        # what is enrolled depends only on these: kept, and enrolled in two calls, while
        # they stay the same (the State is new every step, the registrations need not be)
        stamp = (db, lists, self.gradh, self.compatible_energy, self.density_update,
                 self.conductivity > 0.0, self.energy_weighting, self._field_epoch,
                 [(nl.rho_min, nl.rho_max) for nl in lists])
        rec = self._registration
        if rec is None or rec[0] != stamp:
            rec = self._registration = (stamp,) + self._registrations(db, lists)
        enroll = getattr(state, "_enroll_entries", None)
        if enroll is not None:
            enroll(rec[1], rec[2])
        else:                       # a registry of another kind: one field at a time
            policies = dict(rec[2])
            for f in rec[1]:
                state.enroll(f, policies.pop(StateBase.key(f), None))
            for key, policy in policies.items():
                state.add_policy(key, policy)

    def _registrations(self, db, lists):
        """The Fields :meth:`register_state` enrols and its ``(key, policy)`` pairs."""
        fields, policies = [], []

        def add(field, policy=None):
            fields.append(field)
            if policy is not None:
                policies.append((StateBase.key(field), policy))

        eps_list = []
        for nl in lists:
            rho_policy, x_policy, v_policy, eps_policy = self._policies_of(nl)
            add(nl.mass)
            add(nl.mass_density, rho_policy)
            add(nl.position, x_policy)
            add(nl.velocity, v_policy)
            add(self.pressure(nl), self._pressure_policy)
            add(self.sound_speed(nl), self._sound_speed_policy)
            if self.gradh:
                add(self.omega(nl))
            if self.compatible_energy:
                eps_list.append(nl.specific_thermal_energy)
            else:
                add(nl.specific_thermal_energy, eps_policy)
        if eps_list:
            fields.extend(eps_list)
            energy = self._energy_policy(db)
            if energy.clone_per_field():
                policies.extend((StateBase.key(f), energy) for f in eps_list)
            else:
                policies.append((StateBase.key(FieldList(eps_list)), energy))
        return tuple(fields), tuple(policies)

    def _policies_of(self, nl):
        """The update policies of ``nl``'s density, position, velocity and (without
        compatible energy) energy, kept from step to step while the options and the node
        list's density bounds stay the same: the State is new every step, the policies
        and their update order need not be."""
        key = (self.density_update, nl.rho_min, nl.rho_max, self.conductivity > 0.0,
               self.compatible_energy)
        cached = self._policy_cache.get(nl.name)
        if cached is None or cached[0] != key or cached[1] is not nl:
            if self.density_update == "sum":
                rho_policy = ReplaceBoundedState(nl.rho_min, nl.rho_max)
            else:
                rho_policy = (SummedDensityPolicy if self.density_update == "rigorous_sum"
                              else IncrementBoundedState)(nl.rho_min, nl.rho_max)
            policies = (
                rho_policy,
                IncrementState(depends_on=(HFN.specific_thermal_energy,)),
                IncrementState(depends_on=(HFN.position, HFN.specific_thermal_energy),
                               wildcard_derivs=True),
                # the increment sums every energy rate (conductivity, heat conduction)
                None if self.compatible_energy else IncrementState(wildcard_derivs=True))
            cached = self._policy_cache[nl.name] = (key, nl, policies)
        return cached[2]

    def _energy_policy(self, db):
        """The compatible-energy policy of ``db`` (kept, as :meth:`_policies_of`)."""
        cached = self._policy_cache.get("|compatible energy")
        if cached is None or cached[0] is not db or cached[1].weighting != self.energy_weighting:
            policy = SpecificThermalEnergyPolicy(
                refresh_ghosts=lambda fields: refresh_ghosts(db, self.boundaries, fields),
                weighting=self.energy_weighting)
            cached = self._policy_cache["|compatible energy"] = (db, policy)
        return cached[1]

    def register_derivatives(self, db, derivs):
        for nl in db.fluid_node_lists:
            derivs._enroll_all(self._derivative_fields(nl))
        if self.compatible_energy:
            derivs.enroll(HFN.pair_accelerations, self._pairs)

    # -- start-up --------------------------------------------------------------------------------
    def initialize_problem_startup(self, db):
        for nl in db.fluid_node_lists:
            self.pressure(nl)
            self.sound_speed(nl)
            if self.gradh:
                self.omega(nl)
            for name, shape in self._derivative_specs(nl):
                self._derivative_field(name, nl, shape)
        self._update_eos(db)

    def initialize_problem_startup_dependencies(self, db, state, derivs):
        self._update_eos(db)

    def startup_iteration(self, db, integrator):
        """Start-up of the initial nodes, run once by the Controller (Spheral's controller).

        Iterates H to the ideal H of the initial positions when ``h_update`` is "ideal"
        (otherwise it only builds ghosts and connectivity), then measures the viscosity's
        velocity gradient of the initial state when the viscosity needs one. Runs once per
        SPH object: the built-in scenes do it when they build, and are not repeated.
        """
        if getattr(self, "_started_up", False):
            return
        from ..smoothing_scale import iterate_ideal_h

        boundaries = integrator.boundaries
        if self.h_update == "ideal":
            iterate_ideal_h(db, self.kernel, boundaries)
        else:
            refresh_ghosts(db, boundaries)
            db.update_connectivity_map()
        if self.Q.needs_gradient:
            self.Q.initialize_gradient(db, self.kernel)
        self._started_up = True

    def _update_eos(self, db, internal_only=True):
        for nl in db.fluid_node_lists:
            if nl.eos is None:
                raise PhysicsError(f"SPH: node list {nl.name!r} has no equation of state")
            self._eos_of(nl)

    def _eos_of(self, nl):
        rho = nl.mass_density.values
        eps = nl.specific_thermal_energy.values
        nl.eos.pressure(rho, eps, out=self.pressure(nl).values)
        nl.eos.sound_speed(rho, eps, out=self.sound_speed(nl).values)

    # -- per-evaluation hooks ----------------------------------------------------------------------
    def initialize(self, t, dt, db, state, derivs):
        """Sum the density (``"rigorous_sum"``) and the grad-h correction at the current positions."""
        if not self.requires_reinitialize_ghosts:
            return False
        self.update_density_and_omega(db, fuse=self.fuse_moments)
        return True

    def update_density_and_omega(self, db, cm=None, fuse=False):
        """Recompute (per the options) mass density, pressure, sound speed and Omega.

        Uses ``cm`` (default ``db.connectivity_map``) at the current positions and H;
        internal nodes only (ghost values are refreshed by the boundaries). With ``fuse``
        (from :meth:`initialize`, in a derivative evaluation) the pass also sums the
        smoothing-scale package's zeroth moments for its :meth:`evaluate_derivatives`
        (:meth:`SmoothingScale.fused_moment_buffer`).
        """
        cm = db.connectivity_map if cm is None else cm
        lay = self._layout(db, cm)
        pi, pj = lay.pairs()
        n, D = lay.n_total, db.dim
        rec = _passes.density_record(self, lay, D)
        if lay.single:
            nl0 = lay.lists[0]
            x, H, m = field_data((nl0.position, nl0.H, nl0.mass), Field)
        else:
            x, H, m = lay.gather(HFN.position), lay.gather(HFN.H), lay.gather(HFN.mass)
        H = H.reshape(n, D * D)
        rho, wsum, ewsum, det, none, segments, generic = rec[1:]
        sched = lay.schedule()          # at each pass: it follows the thread count
        # the smoothing-scale package's zeroth moments come from the same kernel values
        # (SmoothingScale.fused_moment_buffer), when it is this package's and may take them
        moment = self.smoothing_scale.fused_moment_buffer(lay, self.kernel) if fuse else None
        if not fuse:
            self.smoothing_scale._fused = None        # moments of other positions: not taken
        # scatter form: each neighbour's mass spread with its own h, as Spheral's
        # src/SPH/computeSPHSumMassDensity.cc; the pair pass zeroes the accumulators
        _sph.density_sum(pi, pj, D, self.kernel.kind, self.kernel.norm, x, H, m, lay.list_id,
                         rho, wsum, ewsum, scatter=True, zero=True, det_out=det,
                         moment=moment, **sched)
        rigorous = self.density_update == "rigorous_sum"
        for s, ni, nl, form, fields in segments:
            # rho = clip(pairs + m w(0) det H, rho_min, rho_max); Omega of the grad-h sums;
            # with the rigorous sum, P and c of the new rho where the EOS has a compiled form
            # (one pass instead of two more over rho and eps)
            rho_out, omega_out, eps, P, cs = field_data(fields, Field)
            _sph.density_nodes(s, ni, D, self.w0, m, H, rho, wsum, ewsum, nl.rho_min,
                               nl.rho_max, rigorous, self.gradh,
                               rho_out if rigorous else none,
                               omega_out if self.gradh else none, form,
                               eps if form is not None else None,
                               P if form is not None else None,
                               cs if form is not None else None, det=det)
        for nl in generic:
            self._eos_of(nl)

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        cm = db.connectivity_map if db.connectivity_map is not None else state.connectivity_map
        lay = self._layout(db, cm)
        pi, pj = lay.pairs()
        n, D = lay.n_total, db.dim
        lists = lay.lists

        def sfields(name):
            return [state[name + KEY_SEPARATOR + nl.name] for nl in lists]

        def dfields(name):
            return [self._fields[(name, nl.name)] for nl in lists]

        ins = _passes.state_inputs(self._scratch, lay, state, self.gradh) if lay.single else None
        if ins is not None:
            # one node list: the fields' own storage, found in two calls
            x, v, H_data, m, rho, P, cs, omega = ins
            H = H_data.reshape(n, D * D)
            if omega is None:
                omega = self._ones(n)
        else:
            x = lay.gather_fields(sfields(HFN.position))
            v = lay.gather_fields(sfields(HFN.velocity))
            H_data = lay.gather_fields(sfields(HFN.H))
            H = H_data.reshape(n, D * D)
            m = lay.gather_fields(sfields(HFN.mass))
            rho = lay.gather_fields(sfields(HFN.mass_density))
            P = lay.gather_fields(sfields(HFN.pressure))
            cs = lay.gather_fields(sfields(HFN.sound_speed))
            if self.gradh:
                omega = lay.gather_fields(sfields(HFN.omega_gradh))   # the pass takes 1/Omega
            else:
                omega = self._ones(n)
        # the pair pass checks rho > 0 (internal nodes of one list, every node of several)
        # before its loop
        n_positive = lists[0].n_internal if lay.single else n

        Q = self.Q
        gradQ = gradQ_data = None
        if Q.needs_gradient:
            from ..viscosity import Q_VELOCITY_GRADIENT
            gradQ_data = lay.gather_fields(sfields(Q_VELOCITY_GRADIENT))
            gradQ = gradQ_data.reshape(n, D * D)

        # the pair loop overwrites its outputs (zero=False); the node pass writes only
        # internal nodes of DrhoDt and DxDt (their ghost rows are zeroed)
        rho_sum = xsph_w = xsph_dv = Mc = None
        if lay.single:
            outs = claim_data(_passes.package_outputs(self._scratch, self._fields, lists[0],
                                                      self.density_update, self.xsph))
            DvDt, DepsDt, DvDx_data, wsum, max_q, DrhoDt, DxDt = outs[:7]
            DvDx = DvDx_data.reshape(n, D * D)
            ni = lists[0].n_internal
            DrhoDt[ni:] = 0.0
            DxDt[ni:] = 0.0
            k = 7
            if self.density_update == "sum":
                rho_sum = outs[k]
                k += 1
            if self.xsph:
                xsph_w, xsph_dv = outs[k:k + 2]
        else:
            DvDt = self._out(lay, dfields(HFN.hydro_acceleration), (n, D), zero=False)
            DepsDt = self._out(lay, dfields(HFN.delta_specific_thermal_energy), (n,),
                               zero=False)
            DvDx_data = self._out(lay, dfields(HFN.velocity_gradient), (n, D, D), zero=False)
            DvDx = DvDx_data.reshape(n, D * D)
            wsum = self._out(lay, dfields(HFN.weighted_neighbor_sum), (n,), zero=False)
            max_q = self._out(lay, dfields(HFN.max_viscous_pressure), (n,), zero=False)
            DrhoDt = self._out(lay, dfields(HFN.delta_mass_density), (n,), zero="ghosts")
            DxDt = self._out(lay, dfields(HFN.delta_position), (n, D), zero="ghosts")
            if self.density_update == "sum":
                rho_sum = self._out(lay, dfields(HFN.new_mass_density), (n,), zero=False)
            if self.xsph:
                xsph_w = self._out(lay, dfields(HFN.xsph_weight_sum), (n,), zero=False)
                xsph_dv = self._out(lay, dfields(HFN.xsph_delta_v), (n, D), zero=False)
        if self.correct_velocity_gradient:
            Mc = self._buffer("M", (n, D * D))
        nneigh = self._buffer("nneigh", (n,))
        pairs = self._pairs
        pacc = pairs.resize(pi.shape[0]) if self.compatible_energy else None

        n_per_h = lists[0].n_per_h
        hp = _passes.hydro_pass(self._scratch, self.kernel, self.Q, self.epsilon_tensile,
                                self.n_tensile, self._w_at(1.0 / n_per_h), self.xsph,
                                self.compatible_energy, n_per_h)
        # the storage behind the views (reshape makes a new view object every time)
        arrays = (pi, pj, lay.list_id, x, v, H_data, m, rho, P, cs, omega, DvDt, DepsDt,
                  DvDx_data, wsum, nneigh, max_q, rho_sum, xsph_w, xsph_dv, Mc, gradQ_data)
        if not (_passes.rebinds_pairs(self._scratch, "hydro pass arrays", hp, arrays)
                or _passes.is_bound(self._scratch, "hydro pass arrays", hp, arrays)):
            self._scratch.pop("hydro pass arrays", None)     # a failed bind holds nothing
            hp.bind(pi, pj, lay.list_id, x, v, H, m, rho, P, cs, omega, DvDt, DepsDt, DvDx,
                    wsum, nneigh, max_q, DvDxQ=gradQ if Q.limiter else None, Mc=Mc,
                    rho_sum=rho_sum, xsph_dv=xsph_dv, xsph_w=xsph_w)
            self._scratch["hydro pass arrays"] = (hp, arrays)
        if Q.balsara:
            hp.set_fshear(Q.shear_factors(gradQ, H, cs, D))
        hp.set_pacc(pacc)
        sched = lay.schedule()
        hp.set_blocks(sched["blocks"], sched["ghost_rows"], sched["nthreads"])
        bad = _sph.run_hydro_pass(hp, n_positive)
        if bad >= 0:
            names = [nl.name for nl in lists
                     if np.any(~(state[HFN.mass_density + KEY_SEPARATOR + nl.name].values > 0.0))]
            raise PhysicsError(f"SPH: non-positive mass density on node list(s) {names}")

        if self.conductivity > 0.0:
            eps = lay.gather_fields(sfields(HFN.specific_thermal_energy))
            cond = self._out(lay, dfields(HFN.delta_specific_thermal_energy_conduction), (n,),
                             zero=False)    # the pass overwrites every row
            _sph.conduction(pi, pj, D, self.kernel.kind, self.kernel.norm, self.conductivity,
                            x, H, m, rho, P, eps, cond, **sched)
            if not lay.single:
                lay.scatter(cond, dfields(HFN.delta_specific_thermal_energy_conduction))

        votes, where = np.array([np.inf] * 4), np.array([-1] * 4, dtype=np.int64)
        fp = _passes.finish_pass(self._scratch, D, self.w0, self.correct_velocity_gradient,
                                 self.xsph, self.density_update == "sum", self.cfl)
        arrays = arrays[2:] + (DrhoDt, DxDt)     # the node arrays, not the pairs
        if not _passes.is_bound(self._scratch, "finish pass arrays", fp, arrays):
            fp.bind(v, H, m, rho, cs, nneigh, DvDx, DrhoDt, DxDt, DvDt, max_q, Mc=Mc,
                    xsph_dv=xsph_dv, xsph_w=xsph_w, rho_sum=rho_sum)
            self._scratch["finish pass arrays"] = (fp, arrays)
        for k, nl, s, ni in lay.segments():
            fp.run(s, ni, votes, where, _threads.get_num_threads())
        self._votes = (votes, where, lay.offsets.copy(), lay.names)

        if not lay.single:
            for name, arr in ((HFN.hydro_acceleration, DvDt), (HFN.delta_specific_thermal_energy, DepsDt),
                              (HFN.velocity_gradient, DvDx), (HFN.weighted_neighbor_sum, wsum),
                              (HFN.max_viscous_pressure, max_q), (HFN.delta_mass_density, DrhoDt),
                              (HFN.delta_position, DxDt)):
                lay.scatter(arr, dfields(name))
            if self.density_update == "sum":
                lay.scatter(rho_sum, dfields(HFN.new_mass_density))
            if self.xsph:
                lay.scatter(xsph_w, dfields(HFN.xsph_weight_sum))
                lay.scatter(xsph_dv, dfields(HFN.xsph_delta_v))
        if self.compatible_energy:
            pairs.i, pairs.j = pi, pj
            pairs.node_lists = lay.names
            pairs.offsets = lay.offsets
            pairs.local = self._unpaired_ghost_pairs(db, lay, pi, pj)
            pairs.schedule = sched

    def _unpaired_ghost_pairs(self, db, lay, pi, pj):
        """The ghost pairs without an exact image pair (:func:`._image_pairs.unpaired`)."""
        return unpaired(self._scratch, self.boundaries, db, lay, pi, pj)

    def finalize_derivatives(self, t, dt, db, state, derivs):
        """Copy boundary values into the ghosts of the hydro acceleration and energy rate.

        The compatible-energy policy works over pairs with ghost nodes; it needs the ghost
        values of these derivatives to be the boundary images of their sources (as in
        Spheral's SPHBase::finalizeDerivatives).
        """
        if not self.compatible_energy or not self.boundaries:
            return
        fields = []
        for nl in db.fluid_node_lists:
            if nl.n_ghost or nl.divided:
                fields.append(self._fields[(HFN.hydro_acceleration, nl.name)])
                fields.append(self._fields[(HFN.delta_specific_thermal_energy, nl.name)])
        if fields:
            refresh_ghosts(db, self.boundaries, fields)

    def _out(self, lay, fields, shape, zero=True):
        """Flat output array over the layout (the field's own storage for one node list).

        ``zero``: True fills it with 0, ``"ghosts"`` only the ghost rows of every node
        list (the caller writes every internal row), False nothing (the caller writes
        every row).
        """
        if lay.single:
            arr = fields[0].overwrite()
        else:
            arr = np.empty(shape)
        if zero is True:
            arr.fill(0.0)
        elif zero:
            for k, nl, s, ni in lay.segments():
                arr[s + ni:lay.offsets[k + 1]] = 0.0
        return arr

    def _layout(self, db, cm):
        """The flat numbering for ``cm``, shared with the other packages of the step and
        kept while the map, the database and the node counts are the same."""
        return layout_of(db, cm)

    def _w_at(self, eta):
        """``kernel.w(eta)`` as a float, kept for the last ``eta`` (the tensile correction's
        W(1/n_per_h), the same every evaluation)."""
        cached = self._scratch.get("w at")
        if cached is None or cached[0] is not self.kernel or cached[1] != eta:
            cached = self._scratch["w at"] = (self.kernel, eta, float(self.kernel.w(eta)))
        return cached[2]

    def _ones(self, n):
        """A read-only array of n ones, kept (filled once, not per call)."""
        b = self._scratch.get("ones")
        if b is None or b.shape != (n,):
            b = np.ones(n)
            b.setflags(write=False)
            self._scratch["ones"] = b
        return b

    def _buffer(self, name, shape, fill=None):
        b = self._scratch.get(name)
        if b is None or b.shape != shape:
            b = np.empty(shape)
            self._scratch[name] = b
        if fill is not None:
            b.fill(fill)
        return b

    # -- time step ---------------------------------------------------------------------------------
    def dt_implicit(self, db, state, derivs, t):
        """The explicit vote with the Courant factor ``implicit_cfl``: implicit steps of the
        hydro stay bounded through shocks."""
        dt, why = self.dt(db, state, derivs, t)
        return dt * self.implicit_cfl / self.cfl, f"implicit Courant {self.implicit_cfl:g}: {why}"

    def save_cache(self):
        """The dt votes of the last derivative evaluation (what :meth:`dt` reads)."""
        return self._votes

    def restore_cache(self, saved):
        self._votes = saved

    def dt(self, db, state, derivs, t):
        """The smallest Courant / viscous / divergence / acceleration vote, with its reason.

        Uses the votes of the last derivative evaluation; before the first one, a Courant
        vote from the sound speed plus the speed of each node.
        """
        if self._votes is None:
            best, reason = np.inf, "no nodes"
            for nl in db.fluid_node_lists:
                if nl.n_internal == 0:
                    continue
                h = nl.h()
                c = self.sound_speed(nl).values + np.linalg.norm(nl.velocity.values, axis=1)
                vote = self.cfl * h / np.maximum(c, 1.0e-30)
                i = int(np.argmin(vote))
                if vote[i] < best:
                    best = float(vote[i])
                    reason = (f"SPH initial Courant limit: node {i} of node list {nl.name!r}, "
                              f"h = {h[i]:.6g}, cs + |v| = {c[i]:.6g}")
            return best, reason
        votes, where, offsets, names = self._votes
        k = int(votes.argmin())
        node = int(where[k])
        if node < 0:
            return np.inf, "SPH: no internal nodes"
        li = int(offsets.searchsorted(node, side="right")) - 1
        return float(votes[k]), (f"SPH {_DT_KINDS[k]} limit: node {node - int(offsets[li])} of "
                                 f"node list {names[li]!r}, dt = {votes[k]:.6g}")
