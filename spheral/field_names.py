"""Field-name strings shared by packages, policies and integrators.

The strings are Spheral's own (``HydroFieldNames``), so keys read the same as in Spheral:
``"<field name>|<node list name>"``. Increment derivatives are named
``INCREMENT_PREFIX + field name (+ qualifiers)`` and replacement values
``REPLACE_PREFIX + full state key``.
"""

__all__ = ["HydroFieldNames", "INCREMENT_PREFIX", "REPLACE_PREFIX", "KEY_SEPARATOR", "WILDCARD"]

INCREMENT_PREFIX = "delta "
REPLACE_PREFIX = "new "
KEY_SEPARATOR = "|"
WILDCARD = "*"


class HydroFieldNames:
    """Spheral's field-name strings (``src/Hydro/HydroFieldNames.cc``)."""

    mass = "mass"
    position = "position"
    velocity = "velocity"
    H = "H"
    work = "work"
    velocity_gradient = "velocity gradient"
    internal_velocity_gradient = "internal velocity gradient"
    hydro_acceleration = "delta velocity hydro"
    mass_density = "mass density"
    normalization = "normalization"
    specific_thermal_energy = "specific thermal energy"
    max_viscous_pressure = "max viscous pressure"
    effective_viscous_pressure = "effective viscous pressure"
    mass_density_correction = "density rescale factor"
    viscous_work = "viscous work rate"
    xsph_delta_v = "XSPH delta vi"
    xsph_weight_sum = "XSPH weight sum"
    h_smooth = "H smooth"
    mass_zeroth_moment = "mass zeroth moment"
    mass_first_moment = "mass first moment"
    mass_second_moment = "mass second moment"
    weighted_neighbor_sum = "weighted neighbor sum"
    pressure = "pressure"
    partial_p_partial_eps = "partial pressure partial eps energy derivative"
    partial_p_partial_rho = "partial pressure partial rho"
    temperature = "temperature"
    sound_speed = "sound speed"
    pair_accelerations = "pair-wise accelerations"
    pair_work = "pair-wise work"
    omega_gradh = "grad h corrections"
    gamma = "ratio of specific heats"
    entropy = "entropy"
    time_step_mask = "time step mask"
    volume = "node volume"
    linear_momentum = "linear momentum"
    total_energy = "total energy"
    mass_density_gradient = "mass density gradient"
    specific_heat = "specific heat"

    # derivative/replacement names built from the prefixes
    delta_mass_density = INCREMENT_PREFIX + mass_density
    delta_specific_thermal_energy = INCREMENT_PREFIX + specific_thermal_energy
    delta_specific_thermal_energy_conduction = delta_specific_thermal_energy + " conduction"
    delta_position = INCREMENT_PREFIX + position
    delta_H = INCREMENT_PREFIX + H
    new_H = REPLACE_PREFIX + H
    new_mass_density = REPLACE_PREFIX + mass_density
