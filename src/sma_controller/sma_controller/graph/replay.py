"""The plant_node's Actuator rebuilt from a run's parameters (energy and bang-bang replays
of the report, open-loop schedules of the bring-up).
"""

from __future__ import annotations

from typing import Any



# -------------------------------------------------------------------------------------
# Plant replay (P6 energy and bang-bang times)


def _defaults(specs: list[Any]) -> dict[str, Any]:
    return {s.name: s.default for s in specs}


def make_plant(plant_params: dict[str, Any]):
    """The plant_node's Actuator for these parameters (its defaults filled in)."""
    from sma_plant.model import Actuator
    from sma_plant.ros.node_util import memory_from_values, model_from_values
    from sma_plant.nodes.plant_node import PLANT_SPECS

    v = _defaults(PLANT_SPECS) | dict(plant_params)
    seed = int(v["noise_seed"])
    act = Actuator(
        model_from_values(v), sigma=float(v["sigma"]), h=float(v["h"]),
        coated=bool(v["coated"]), t_inf=float(v["t_inf"]), noise=v["noise_variance"] > 0.0,
        noise_seed=None if seed < 0 else seed, noise_variance=float(v["noise_variance"]),
        noise_cutoff_hz=float(v["noise_cutoff_hz"]), internal_dt=float(v["internal_dt"]),
        memory=memory_from_values(v))
    return act, v


def _apply_inputs(act: Any, v: dict[str, Any]) -> None:
    """plant_node._apply_inputs: load and h of the step starting now."""
    from sma_plant.nodes.plant_node import profile_value

    act.sigma = profile_value(v["load_profile"], act.t, float(v["sigma"]))
    act.h = profile_value(v["h_profile"], act.t, float(v["h"]))
