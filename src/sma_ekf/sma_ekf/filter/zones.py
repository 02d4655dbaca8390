"""Estimator zones and their mapping from the plant's zones. (Part of the
``sma_ekf.filter`` package.)
"""

from __future__ import annotations

from sma_plant.model import (
    ZONE_AUSTENITE,
    ZONE_NONE,
    ZONE_OVERLAP_COOLING_UNLOADING,
    ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE,
    Parameters,
    plant_zone,
)

# --------------------------------------------------------------------------------------
# Zones (MODEL.md section 8); codes = sma_msgs/EstimatedState.EST_ZONE_*

EST_ZONE_NONE = 0
EST_ZONE_A = 1
EST_ZONE_B = 2
EST_ZONE_C = 3
EST_ZONES = (EST_ZONE_NONE, EST_ZONE_A, EST_ZONE_B, EST_ZONE_C)

#: kinetic law (plant zone code of :func:`sma_plant.model.fractions`) of each estimator zone
KINETICS = {
    EST_ZONE_NONE: ZONE_NONE,
    EST_ZONE_A: ZONE_AUSTENITE,
    EST_ZONE_B: ZONE_STRESS_MARTENSITE,
    EST_ZONE_C: ZONE_THERMAL_MARTENSITE,  # zone 5''' has the same equations (MODEL.md 5)
}

_PLANT_TO_ESTIMATOR = {
    ZONE_AUSTENITE: EST_ZONE_A,
    ZONE_STRESS_MARTENSITE: EST_ZONE_B,
    ZONE_THERMAL_MARTENSITE: EST_ZONE_C,
    ZONE_OVERLAP_COOLING_UNLOADING: EST_ZONE_C,
}


def estimator_zone_of_plant_zone(zone: int) -> int:
    """Estimator zone of a plant zone (MODEL.md 8): 1 -> a, 2 -> b, 3 and 5''' -> c,
    every other zone -> none."""
    return _PLANT_TO_ESTIMATOR.get(zone, EST_ZONE_NONE)


def estimator_zone(p: Parameters, T1: float, sigma: float, dT1: float, dsigma: float,
                   xi_s: float, xi_t: float) -> int:
    """Estimator zone of a state and its rates: :func:`sma_plant.model.plant_zone` mapped
    by :func:`estimator_zone_of_plant_zone` (MODEL.md 8: a = 1, b = 2, c = 3 merged with
    5'''). ``dT1`` [degC/s], ``dsigma`` [MPa/s]; only their signs matter."""
    return _PLANT_TO_ESTIMATOR.get(plant_zone(p, T1, sigma, dT1, dsigma, xi_s, xi_t),
                                   EST_ZONE_NONE)
