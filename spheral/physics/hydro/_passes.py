"""SPH's per-evaluation glue, prepared once: the compiled pair pass and per-node completion
with their options, the storage of the state's inputs and of the package's outputs.

Each is kept in the package's scratch dict and made again only when what it depends on
changes (the options, the layout, the node list, the storage behind the arrays), so an
evaluation neither rebuilds long argument lists nor looks its fields up one by one.
"""

import operator

from ..._kernels import _sph
from ..._kernels._registry import field_data, same_objects
from ...eos import fused_form_of
from ...errors import PhysicsError
from ...field import Field
from ...field_names import HydroFieldNames as HFN
from ...field_names import KEY_SEPARATOR

__all__ = ["state_inputs", "package_outputs", "is_bound", "rebinds_pairs", "finish_pass", "hydro_pass",
           "density_record"]


def state_inputs(scratch, lay, state, gradh):
    """The storage of the state's position, velocity, H, mass, density, pressure, sound
    speed and Omega (None without grad-h) of the layout's one node list, or None if some
    entry is missing or not a Field (the general path then says which)."""
    cached = scratch.get("input keys")
    if cached is None or cached[0] is not lay or cached[2] != gradh:
        name = lay.lists[0].name
        names = [HFN.position, HFN.velocity, HFN.H, HFN.mass, HFN.mass_density,
                 HFN.pressure, HFN.sound_speed] + ([HFN.omega_gradh] if gradh else [])
        cached = (lay, operator.itemgetter(*[k + KEY_SEPARATOR + name for k in names]), gradh)
        scratch["input keys"] = cached
    try:
        fields = cached[1](state._storage)
    except KeyError:
        return None
    data = field_data(fields, Field)
    if data is None:
        return None
    return data if gradh else data + (None,)


def package_outputs(scratch, fields, nl, density_update, xsph):
    """The derivative fields (from the package's ``fields``, keyed ``(name, node list
    name)``) of node list ``nl`` that an evaluation writes, in a fixed order: the seven of
    every evaluation, then the summed density and the XSPH sums where those are on. The
    package drops ``scratch["output fields"]`` when it replaces one of its fields."""
    cached = scratch.get("output fields")
    key = (nl, density_update, xsph)
    if cached is None or cached[0] != key:
        names = [HFN.hydro_acceleration, HFN.delta_specific_thermal_energy,
                 HFN.velocity_gradient, HFN.weighted_neighbor_sum,
                 HFN.max_viscous_pressure, HFN.delta_mass_density, HFN.delta_position]
        if density_update == "sum":
            names.append(HFN.new_mass_density)
        if xsph:
            names += [HFN.xsph_weight_sum, HFN.xsph_delta_v]
        cached = (key, tuple(fields[(k, nl.name)] for k in names))
        scratch["output fields"] = cached
    return cached[1]


def is_bound(scratch, slot, prepared, arrays):
    """True when ``prepared`` was last bound (recorded in ``slot``) to exactly the storage
    ``arrays``; False after a new layout, other ghost counts or another State, when the
    caller binds it again and records ``(prepared, arrays)`` in the slot."""
    bound = scratch.get(slot)
    return bound is not None and bound[0] is prepared and same_objects(bound[1], arrays)


def rebinds_pairs(scratch, slot, prepared, arrays):
    """When ``prepared`` was last bound to ``arrays`` but for their first two entries (the
    pair list, new with every connectivity map), bind the pairs alone
    (``prepared.set_pairs``), record ``arrays`` in the slot and return True: the fields
    keep their arrays while the ghost counts stay. False otherwise, changing nothing."""
    bound = scratch.get(slot)
    if (bound is not None and bound[0] is prepared and len(bound[1]) == len(arrays)
            and not same_objects(bound[1][:2], arrays[:2])
            and same_objects(bound[1][2:], arrays[2:])):
        prepared.set_pairs(arrays[0], arrays[1])
        scratch[slot] = (prepared, arrays)
        return True
    return False


def finish_pass(scratch, D, w0, correct_gradient, xsph, add_self_density, cfl):
    """The prepared per-node completion (``_sph.FinishPass``) of these options."""
    options = (D, w0, correct_gradient, float(2 ** D), xsph, add_self_density, cfl)
    fp = scratch.get("finish pass")
    if fp is None or fp.options() != options:
        fp = scratch["finish pass"] = _sph.FinishPass(
            dim=D, w0=w0, correct_gradient=correct_gradient, min_neighbors=float(2 ** D),
            xsph=xsph, add_self_density=add_self_density, cfl=cfl)
    return fp


def hydro_pass(scratch, kernel, Q, epsilon_tensile, n_tensile, WnPerh, xsph, compatible,
               n_per_h):
    """The prepared pair pass (``_sph.HydroPass``) of these options (``WnPerh`` the
    kernel at ``1 / n_per_h``), kept while they stay the same."""
    eta_crit = getattr(Q, "eta_crit_frac", 1.0) / n_per_h
    eta_fold = getattr(Q, "eta_fold_frac", 0.2) / n_per_h
    options = (kernel.dim, kernel.kind, kernel.norm, Q.Cl, Q.Cq, Q.epsilon2,
               Q.linear_in_expansion, Q.quadratic_in_expansion, Q.balsara, Q.limiter,
               eta_crit, eta_fold, epsilon_tensile, n_tensile, WnPerh, xsph, compatible)
    hp = scratch.get("hydro pass")
    if hp is None or type(hp) is not _sph.HydroPass or hp.options() != options:
        hp = scratch["hydro pass"] = _sph.HydroPass(
            dim=options[0], kind=options[1], norm=options[2], Cl=options[3], Cq=options[4],
            eps2=options[5], linear_in_expansion=options[6],
            quadratic_in_expansion=options[7], balsara=options[8], limiter=options[9],
            eta_crit=eta_crit, eta_fold=eta_fold, eps_tensile=epsilon_tensile,
            n_tensile=n_tensile, WnPerh=WnPerh, xsph=xsph, compatible=compatible)
    return hp


def density_record(sph, lay, D):
    """What ``SPH.update_density_and_omega`` needs besides the current field values and
    the thread schedule, kept for a layout (one per connectivity map) and the options: the
    pair pass's buffers, and per node list its equation-of-state form and the Fields
    the node pass writes."""
    key = (lay, D, sph.density_update, sph.gradh, sph._field_epoch)
    rec = sph._scratch.get("density record")
    if rec is not None and rec[0] == key:
        return rec
    n = lay.n_total
    rigorous = sph.density_update == "rigorous_sum"
    segments, generic = [], []
    for k, nl, s, ni in lay.segments():
        form = None
        if rigorous:
            if nl.eos is None:
                raise PhysicsError(f"SPH: node list {nl.name!r} has no equation of state")
            form = fused_form_of(nl.eos)
            if form is None:
                generic.append(nl)
        fields = (nl.mass_density, sph.omega(nl) if sph.gradh else nl.mass_density,
                  nl.specific_thermal_energy, sph.pressure(nl), sph.sound_speed(nl))
        segments.append((s, ni, nl, form, fields))
    rec = (key, sph._buffer("density pairs", (n,)), sph._buffer("density wsum", (n,)),
           sph._buffer("density etawsum", (n,)),
           sph._buffer("density det", (n,)),      # det H, for the node pass instead of H
           sph._buffer("none", (0,)), tuple(segments), tuple(generic))
    sph._scratch["density record"] = rec
    return rec
