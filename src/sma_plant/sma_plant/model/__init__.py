"""The actuator model: a NiTiCu wire coated with silicone rubber (no rclpy).

This module is the single place where the physics is written (``MODEL.md`` sections 1-7):

* :class:`Parameters`: the material, geometry and thermal parameters (MODEL.md section 2),
* :func:`strain`, :func:`strain_partials`: the constitutive law (thesis eq. 2.9, MODEL.md 4),
* :func:`resistance`, :func:`resistance_partials`: the electrical resistance (thesis eq. 5.31),
* :func:`plant_zone`: the transformation zones 0-5 with the corrected conditions (MODEL.md 5),
* :func:`fractions`: the continuous kinetics of every zone with their exact derivatives,
* :class:`LawMemory`, :func:`forward_fractions`, :func:`window_start_anchor`: the
  return-point memory (MODEL.md 6),
* :func:`thermal_rates`: the two-node thermal model with exact latent heat (eqs. 5.29-5.35),
* :class:`Actuator`: the simulated plant that integrates all of the above at 200 Hz,
* :func:`lowpass_alpha`, :func:`whiten`: its measurement noise model (MODEL.md 7) and the
  exact whitening of a residual under it.

The estimator (``sma_ekf.filter``) calls these functions; it does not copy them.

Units everywhere (MODEL.md section 1): temperatures in degC, stresses and moduli in MPa,
Clausius-Clapeyron slopes in MPa/degC, strain as a dimensionless fraction (0.01 = 1 %),
h in W/(m^2 K), volts, ohms, watts, joules, metres and kilograms.

The package's modules (import from the package; the modules import each other by their full path):

* ``sma_plant.model.parameters``: The parameter set of the actuator (MODEL.md sections
  1-2: units, thesis defaults), its checks and YAML form.
* ``sma_plant.model.kinetics``: Transformation zones and kinetics with their memory
  (MODEL.md sections 5-6): plant zones, the cosine laws, the fraction update.
* ``sma_plant.model.constitutive``: Constitutive law (MODEL.md section 4): modulus,
  strain and its partials, rest fractions and rest strain, the wire's electrical
  resistance.
* ``sma_plant.model.thermal``: Thermal model (MODEL.md section 3): heat flows,
  temperature rates and steady temperatures.
* ``sma_plant.model.actuator``: The Actuator: its state, energy ledger, measurement
  noise (MODEL.md section 7) and the time step that composes the laws.
"""

from sma_plant.model.parameters import (
    ParameterError,
    Parameters,
)
from sma_plant.model.kinetics import (
    ZONE_NONE,
    ZONE_AUSTENITE,
    ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE,
    ZONE_CONSTANT_STRESS_MARTENSITE,
    ZONE_OVERLAP_COOLING_LOADING,
    ZONE_OVERLAP_HEATING_LOADING,
    ZONE_OVERLAP_COOLING_UNLOADING,
    ZONE_NAMES,
    Memory,
    plant_zone,
    fractions,
    MEMORY_RETURN_POINT,
    MEMORY_ZONE_ENTRY,
    MEMORY_RETURN_POINT_CROSSING,
    MEMORY_RULES,
    RETURN_POINT_RULES,
    DEFAULT_MEMORY,
    FRACTION_CHANGE_TOL,
    REACH_TOL,
    LAW_OF_ZONE,
    check_memory,
    law_drivers,
    forward_fractions,
    window_start_anchor,
    LawMemory,
)
from sma_plant.model.constitutive import (
    modulus,
    strain,
    strain_partials,
    rest_fractions,
    rest_strain,
    resistance,
    resistance_partials,
)
from sma_plant.model.thermal import (
    heat_flows,
    thermal_rates,
    steady_temperatures,
)
from sma_plant.model.actuator import (
    ActuatorState,
    EnergyLedger,
    Actuator,
    NOISE_VARIANCE,
    NOISE_CUTOFF_HZ,
    lowpass_alpha,
    whiten,
)

__all__ = [
    "ParameterError",
    "Parameters",
    "ZONE_NONE",
    "ZONE_AUSTENITE",
    "ZONE_STRESS_MARTENSITE",
    "ZONE_THERMAL_MARTENSITE",
    "ZONE_CONSTANT_STRESS_MARTENSITE",
    "ZONE_OVERLAP_COOLING_LOADING",
    "ZONE_OVERLAP_HEATING_LOADING",
    "ZONE_OVERLAP_COOLING_UNLOADING",
    "ZONE_NAMES",
    "Memory",
    "plant_zone",
    "fractions",
    "MEMORY_RETURN_POINT",
    "MEMORY_ZONE_ENTRY",
    "MEMORY_RETURN_POINT_CROSSING",
    "RETURN_POINT_RULES",
    "window_start_anchor",
    "MEMORY_RULES",
    "DEFAULT_MEMORY",
    "FRACTION_CHANGE_TOL",
    "REACH_TOL",
    "LAW_OF_ZONE",
    "check_memory",
    "law_drivers",
    "forward_fractions",
    "LawMemory",
    "modulus",
    "strain",
    "strain_partials",
    "rest_fractions",
    "rest_strain",
    "resistance",
    "resistance_partials",
    "heat_flows",
    "thermal_rates",
    "steady_temperatures",
    "ActuatorState",
    "EnergyLedger",
    "Actuator",
    "NOISE_VARIANCE",
    "NOISE_CUTOFF_HZ",
    "lowpass_alpha",
    "whiten",
]
