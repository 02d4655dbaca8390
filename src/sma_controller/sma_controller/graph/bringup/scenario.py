"""Scenarios and node parameters: YAML loading, overrides, the parameter files of a run.
(Part of the ``sma_controller.graph.bringup`` package.)
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROLES = ("plant", "estimator", "zone_selector", "controller", "reference")
OPTIONAL_ROLES = ("open_loop",)
PLANTS: dict[str, tuple[str, str]] = {
    "sim": ("sma_plant", "plant_node"),
    "serial": ("sma_plant", "serial_driver_node"),
}
DEFAULT_NAMESPACE = "/sma"
DEFAULT_SCENARIO = "p6_square"

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class BringupError(RuntimeError):
    """A usage / scenario / installation problem (exit status 2)."""


# -------------------------------------------------------------------------------------
# Scenarios


class _Loader(yaml.SafeLoader):
    """YAML loader that reads 5e-8 as a float (YAML 1.1 wants 5.0e-8), as ROS does."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def scenarios_dir() -> Path:
    """share/sma_controller/config/scenarios of the installed package."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("sma_controller")) / "config" / "scenarios"


def scenario_names() -> list[str]:
    try:
        return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))
    except Exception:  # not installed
        return []


def scenario_path(spec: str) -> Path:
    """A scenario file from a path or an installed scenario name."""
    p = Path(spec)
    if p.suffix in (".yaml", ".yml") or os.sep in spec:
        if not p.is_file():
            raise BringupError(f"scenario file {spec!r} not found")
        return p
    try:
        cand = scenarios_dir() / f"{spec}.yaml"
    except Exception as exc:
        raise BringupError(f"cannot find installed scenarios: {exc}") from exc
    if not cand.is_file():
        raise BringupError(f"unknown scenario {spec!r}; installed: "
                           + ", ".join(scenario_names()))
    return cand


@dataclass
class Scenario:
    """A scenario file (config/scenarios/README.md): ``scenario`` header and one
    parameter section per node role."""

    name: str
    path: Path | None
    text: str
    description: str = ""
    protocol: str = ""
    case: str = ""
    duration: float = 0.0
    clock: str = "lockstep"
    controller: str = "variable"
    graph: list[str] = field(default_factory=lambda: list(ROLES))
    report: dict[str, Any] = field(default_factory=dict)
    open_loop_schedule: dict[str, Any] = field(default_factory=dict)
    common: dict[str, Any] = field(default_factory=dict)
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def from_text(cls, text: str, path: Path | None = None) -> Scenario:
        doc = load_yaml(text) or {}
        if not isinstance(doc, dict) or not isinstance(doc.get("scenario"), dict):
            raise BringupError(f"{path or 'scenario'}: needs a 'scenario:' mapping")
        head = doc["scenario"]
        known = set(ROLES) | set(OPTIONAL_ROLES) | {"scenario", "common", "recorder"}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise BringupError(f"{path or 'scenario'}: unknown sections {unknown} "
                               f"(known: {sorted(known)})")
        graph = list(head.get("graph", ROLES))
        for role in graph:
            if role not in ROLES and role not in OPTIONAL_ROLES:
                raise BringupError(f"scenario graph: unknown role {role!r}")
        if "plant" not in graph:
            raise BringupError("scenario graph: the plant is needed")
        sections = {}
        for role in (*ROLES, *OPTIONAL_ROLES, "recorder"):
            sec = doc.get(role) or {}
            if not isinstance(sec, dict):
                raise BringupError(f"scenario section {role!r} must be a mapping")
            sections[role] = sec
        sc = cls(
            name=str(head.get("name") or (path.stem if path else "scenario")),
            path=path, text=text,
            description=str(head.get("description", "")),
            protocol=str(head.get("protocol", "")),
            case=str(head.get("case", "")),
            duration=float(head.get("duration", 0.0)),
            clock=str(head.get("clock", "lockstep")),
            controller=str(head.get("controller", "variable")),
            graph=graph,
            report=dict(head.get("report") or {}),
            open_loop_schedule=dict(head.get("open_loop_schedule") or {}),
            common=dict(doc.get("common") or {}),
            sections=sections,
        )
        if sc.clock not in ("lockstep", "realtime"):
            raise BringupError(f"scenario clock: {sc.clock!r} is not lockstep or realtime")
        if sc.controller not in ("variable", "fixed"):
            raise BringupError(f"scenario controller: {sc.controller!r} is not variable "
                               "or fixed")
        if not sc.duration >= 0.0:
            raise BringupError("scenario duration must be >= 0 s")
        return sc

    @classmethod
    def load(cls, spec: str) -> Scenario:
        path = scenario_path(spec)
        return cls.from_text(path.read_text(encoding="utf-8"), path)


def _nested(params: dict[str, Any]) -> dict[str, Any]:
    """{'model.A_S': 1.0} -> {'model': {'A_S': 1.0}} (merging with nested input)."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        parts = str(key).split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        if isinstance(value, dict):
            d.setdefault(parts[-1], {}).update(_nested(value))
        else:
            d[parts[-1]] = value
    return out


def _flat(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, name + "."))
        else:
            out[name] = value
    return out


def parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """``ROLE.NAME=VALUE`` (VALUE in YAML: 0.5, true, [1.0, 2.0], text) -> {role: {name: v}}."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        role, dot, name = key.partition(".")
        if not sep or not dot or not name:
            raise BringupError(f"--param {item!r}: expected ROLE.NAME=VALUE")
        if role not in (*ROLES, *OPTIONAL_ROLES, "recorder", "common"):
            raise BringupError(f"--param {item!r}: unknown role {role!r}")
        out.setdefault(role, {})[name] = load_yaml(text)
    return out


def node_parameters(sc: Scenario, role: str, clock: str, controller: str,
                    duration: float, overrides: dict[str, dict[str, Any]] | None = None
                    ) -> dict[str, Any]:
    """The flat parameter dict of one node (module docstring, step 2)."""
    ov = overrides or {}
    params: dict[str, Any] = {}
    if role != "recorder":
        params.update(_flat(sc.common))
        params.update(_flat(ov.get("common", {})))
    section = dict(sc.sections.get(role, {}))
    # the estimator's p0 / q may be a mapping of state names (expand_covariances)
    keep = {k: section.pop(k) for k in ("p0", "q")
            if role == "estimator" and isinstance(section.get(k), dict)}
    params.update(_flat(section))
    params.update(keep)
    lockstep = clock == "lockstep"
    params["use_sim_time"] = bool(lockstep and role != "plant")
    if role in ("plant", "estimator", "open_loop"):
        params["clock"] = clock
    if role == "open_loop":
        params.setdefault("wait_for_estimate", "estimator" in sc.graph)
    if role == "plant":
        params["duration"] = float(duration)
    if role == "controller":
        params["controller"] = controller
    params.update(_flat(ov.get(role, {})))
    return params


def excursion_overrides(sc: Scenario, seconds: float,
                        overrides: dict[str, dict[str, Any]] | None = None
                        ) -> dict[str, dict[str, Any]]:
    """``--excursion S``: the calibration excursion of issue 14 (controller_node's
    ``excursion.*``) inserted after the rest, as the offline ``robustness --excursion S``:
    with R the reference's delay of the run (the scenario's ``reference.delay`` or a
    ``-p reference.delay`` override, else reference_node's default 120 s), the controller
    gives ``excursion.voltage`` (default 1.0 V = V_SAT) open loop over [R, R + S) and the
    reference starts at R + S. Returned as the ``-p`` overrides it amounts to
    (``controller.excursion.start``, ``controller.excursion.duration``,
    ``reference.delay``), {} for S = 0. BringupError for a negative or non-finite S, a
    graph without controller or reference, or a scenario / ``-p`` that sets the
    excursion's start or duration itself."""
    import math

    seconds = float(seconds)
    if not math.isfinite(seconds) or not 0.0 <= seconds <= 1e6:
        raise BringupError(f"--excursion: between 0 and 1e6 s, got {seconds!r}")
    if seconds == 0.0:
        return {}
    missing = [r for r in ("controller", "reference") if r not in sc.graph]
    if missing:
        raise BringupError(f"--excursion needs the controller and the reference in the "
                           f"graph (scenario {sc.name!r} has no {', '.join(missing)})")
    ov = overrides or {}
    given = {**_flat(sc.sections.get("controller", {})), **_flat(ov.get("controller", {}))}
    clash = sorted(k for k in given if k in ("excursion.start", "excursion.duration"))
    if clash:
        raise BringupError(f"--excursion sets controller.{' and controller.'.join(clash)}: "
                           "give one or the other")
    ref = {**_flat(sc.common), **_flat(ov.get("common", {})),
           **_flat(sc.sections.get("reference", {})), **_flat(ov.get("reference", {}))}
    if "delay" in ref:
        rest = float(ref["delay"])
    else:
        from sma_controller.nodes.reference_node import REFERENCE_SPECS

        rest = float(next(s.default for s in REFERENCE_SPECS if s.name == "delay"))
    return {"controller": {"excursion.start": rest, "excursion.duration": seconds},
            "reference": {"delay": rest + seconds}}


def open_loop_pulses(sc: Scenario, duration: float,
                     overrides: dict[str, dict[str, Any]] | None = None
                     ) -> dict[str, Any]:
    """``pulses`` and ``level`` of the open-loop node from ``scenario.open_loop_schedule``:

    * ``kind: p3_pulses`` (``start`` [s], optional ``over``, ``under`` [degC]): the P3
      pulse train of :func:`sma_controller.experiments.protocols_ekf.pulse_schedule` for the plant's
      load and h over the run's duration, at V_SAT (what the offline runner uses);
    * ``kind: p2_heat`` (``margin`` [degC], ``level`` [V], ``max_heat`` [s]): one pulse
      from 0 s until the noise-free plant reaches T1 = A_F + sigma / C_A + margin (P2).
    Without a schedule: {} (the open_loop section's own ``pulses`` and ``level``)."""
    spec = sc.open_loop_schedule
    if not spec:
        return {}
    from sma_controller.graph.replay import make_plant

    plant_params = node_parameters(sc, "plant", "lockstep", "variable", duration, overrides)
    act, v = make_plant(plant_params | {"noise_variance": 0.0})
    p = act.params
    kind = spec.get("kind")
    if kind == "p3_pulses":
        from sma_controller.experiments.protocols_ekf import pulse_schedule

        pulses = pulse_schedule(p, float(v["sigma"]), float(v["h"]),
                                float(spec.get("start", 60.0)), duration,
                                over=float(spec.get("over", 5.0)),
                                under=float(spec.get("under", 5.0)))
        level = p.V_SAT
    elif kind == "p2_heat":
        level = float(spec.get("level", p.V_SAT))
        target = p.A_F + float(v["sigma"]) / p.C_A + float(spec.get("margin", 4.0))
        n_max = int(round(float(spec.get("max_heat", 600.0)) / p.t_s))
        k = 0
        while act.state.T1 < target and k < n_max:
            act.step(level, p.t_s)
            k += 1
        pulses = [(0.0, k * p.t_s)]
    else:
        raise BringupError(f"open_loop_schedule kind {kind!r}: p3_pulses or p2_heat")
    return {"pulses": [float(x) for pair in pulses for x in pair], "level": float(level)}


def expand_covariances(params: dict[str, Any]) -> dict[str, Any]:
    """The estimator's ``p0`` / ``q`` given as a mapping of state names to variances
    (``{sigma: 0.01, h: 0.01}``: the other entries the library's defaults, the form of
    ``sma_ekf.filter.StateEstimator(p0=...)`` that the offline protocols use) become the
    full lists ekf_node takes, computed by the filter itself (so that a default changed in
    sma_ekf.filter is followed)."""
    keys = [k for k in ("p0", "q") if isinstance(params.get(k), dict)]
    if not keys:
        return params
    from sma_ekf.nodes.ekf_node import EKF_SPECS
    from sma_ekf.filter import StateEstimator
    from sma_plant.ros.node_util import memory_from_values, model_from_values

    v = {s.name: s.default for s in EKF_SPECS} | params
    cutoff = float(v["noise_cutoff_hz"])
    est = StateEstimator(
        model_from_values(v), sigma0=float(v["sigma0"]), h0=float(v["h0"]),
        t_inf=float(v["t_inf"]), dt=float(v["sample_time"]),
        q=dict(v["q"]) if "q" in keys else (list(v["q"]) or None),
        r=float(v["r"]) or None,
        p0=dict(v["p0"]) if "p0" in keys else (list(v["p0"]) or None),
        noise_variance=float(v["noise_variance"]),
        noise_cutoff_hz=cutoff if cutoff > 0.0 else None,
        discretisation=str(v["discretisation"]), memory=memory_from_values(v))
    out = dict(params)
    for key, m in (("p0", est._P0), ("q", est.Q)):
        if key in keys:
            diag = np.diag(np.diag(m))
            out[key] = [float(x) for x in (np.diag(m) if np.array_equal(diag, m) else m.ravel())]
    return out


def write_params_file(path: Path, params: dict[str, Any]) -> Path:
    """A ROS 2 params file (``/**: ros__parameters:``) with ``params`` nested by '.'."""
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"/**": {"ros__parameters": _nested(params)}}
    path.write_text("# generated by sma_controller.graph.bringup\n"
                    + yaml.safe_dump(doc, sort_keys=False, default_flow_style=False),
                    encoding="utf-8")
    return path
