"""report: the offline runner's metrics.json and plots, computed from graph bags.

    python -m sma_controller.report BAG [BAG ...] --out DIR [--no-plots]

BAG is a rosbag2 bag written by the recorder (a directory with metadata.yaml) or a
bring-up run directory (``--record DIR``: the bag is ``DIR/bag``). The bag's custom data
``sma.scenario`` (written by the bring-up) names the scenario, its protocol, the clock,
the controller and every node's parameters.

The bag's messages are turned into the traces of the offline runner
(:class:`sma_controller.experiments.loop.TraceRecorder`, filled through its own ``add`` with one
:class:`~sma_controller.experiments.loop.TickRecord` per tick), and the protocol's own functions
make
the metrics and plots from them, exactly as the offline runner does:

* P3, P4, P5: :func:`sma_controller.experiments.protocols_ekf.case_metrics`,
  :func:`~sma_controller.experiments.protocols_ekf.compare_with_thesis` and
  :func:`~sma_controller.experiments.protocols_ekf.plot_case` (metrics ``{"cases": [...]}``);
* P6: :func:`sma_controller.experiments.protocols_control.controller_metrics` per controller (one
  bag
  per controller: give the variable and the fixed run together), and with both
  :func:`~sma_controller.experiments.protocols_control.comparison` and
  :func:`~sma_controller.experiments.protocols_control.plot_case`;
* any other scenario: a summary (duration, energy, peak temperatures, tracking error)
  and an overview plot.

metrics.json has the envelope of ``python -m sma_controller.experiment`` (protocol,
inputs, model parameters, versions, seeds, metrics, figures) plus ``source`` (the bags,
their clock, controller and message counts, and what was reconstructed).

Tick k of the traces: the messages with ``tick == k`` of strain, plant/state, estimate,
zone, reference and voltage_cmd (the first of duplicates: a lockstep re-send repeats the
same message), for k = first .. last - 1 (the plant's last sample has no applied voltage;
the offline runner's n ticks are 0 .. n - 1). Reconstructed, not recorded:

* ``estimator_zone_in`` = zone(k-1).transformation_zone (0 at the first tick; -1 without
  a zone selector or with the estimator's ``use_zone: false``), the zone the estimator
  was given (GRAPH.md);
* ``est_prediction_zone``, ``est_innovation_variance``: the estimator replayed on the
  recorded inputs (voltage and strain of each sample, the zone it was given) reproduces
  the recorded estimates bitwise (checked; ``source.estimator_replayed``) and gives the
  filter's own values; without that (real time with lost samples, unknown parameters):
  the zone it was given (-1 when it chose its own: EstimatedState carries no prediction
  zone) and innovation^2 / nis (EstimatedState carries no S);
* P6 only: the plant's energy ledger, the step start states and the bang-bang times
  come from the plant model replayed with the voltages the plant applied
  (``StrainMeasurement.voltage_applied``); the replay is checked bitwise against the
  recorded ground truth (``source.replay_matches``; a hardware bag has none: the energy
  then is the sum of the recorded power and bang_bang_s is None).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from sma_controller.experiments.loop import TickRecord, TraceRecorder

from sma_controller.graph.replay import _apply_inputs, _defaults, make_plant

TOPICS = ("strain", "plant/state", "estimate", "zone", "reference", "voltage_cmd",
          "controller/status")


# -------------------------------------------------------------------------------------
# Reading a bag


def bag_path(path: str | Path) -> Path:
    """The bag directory of ``path`` (a bag, or a run directory holding ``bag/``)."""
    p = Path(path)
    if (p / "metadata.yaml").is_file():
        return p
    if (p / "bag" / "metadata.yaml").is_file():
        return p / "bag"
    raise FileNotFoundError(f"{path}: not a rosbag2 bag (no metadata.yaml) nor a run "
                            "directory with bag/")


@dataclass
class Run:
    """One recorded run: per topic {tick: message} (first of duplicates), counts,
    the scenario header and the nodes' parameters."""

    path: Path
    namespace: str
    messages: dict[str, dict[int, Any]]
    counts: dict[str, int]
    duplicates: dict[str, int]
    diagnostics: list[Any]
    scenario: dict[str, Any]
    run: dict[str, Any]
    metadata: dict[str, Any] = field(default_factory=dict)
    estimator_replayed: bool | None = None

    @property
    def nodes(self) -> dict[str, dict[str, Any]]:
        return self.run.get("nodes", {})

    @property
    def clock(self) -> str:
        return str(self.run.get("clock", "lockstep"))

    @property
    def controller(self) -> str:
        return str(self.run.get("controller", self.nodes.get("controller", {})
                                .get("controller", "variable")))

    def params(self, role: str) -> dict[str, Any]:
        return dict(self.nodes.get(role, {}))

    def has(self, topic: str) -> bool:
        return bool(self.messages.get(topic))


def _connection_store(conn: Any, store: Any, own: dict[tuple[str, str], Any]) -> Any:
    """The typestore that decodes ``conn``: ``store`` (the installed definitions) when the
    bag's definition of the type is the installed one (or the bag has none), else a
    typestore of the bag's own definition (``own``: cache), so that a bag recorded before
    a message gained fields (EstimatedState, issue 14) still reads (without them)."""
    from rosbags.interfaces import MessageDefinitionFormat
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    msgdef = getattr(conn, "msgdef", None)
    text = getattr(msgdef, "data", "") or ""
    if not text or getattr(msgdef, "format", None) != MessageDefinitionFormat.MSG:
        return store
    try:
        if store.generate_msgdef(conn.msgtype, ros_version=2)[0] == text:
            return store
    except Exception:  # the type is not installed: the bag's definition then
        pass
    key = (conn.msgtype, text)
    if key not in own:
        s = get_typestore(Stores.ROS2_JAZZY)
        s.register(get_types_from_msg(text, conn.msgtype))
        own[key] = s
    return own[key]


def read_run(path: str | Path) -> Run:
    """Read a bag with rosbags (sma_msgs from the installed .msg files; a connection whose
    definition in the bag differs from the installed one with the bag's own)."""
    import yaml
    from rosbags.rosbag2 import Reader

    from sma_controller.graph.bringup import load_yaml
    from sma_controller.graph.recorder import SCENARIO_KEY, typestore

    bag = bag_path(path)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta.get("custom_data") or {}
    doc = load_yaml(custom.get(SCENARIO_KEY, "")) or {}
    rec = json.loads(custom.get("sma.recorder", "{}") or "{}")
    ns = str(rec.get("namespace", "/sma")).rstrip("/")
    store = typestore()
    messages: dict[str, dict[int, Any]] = {t: {} for t in TOPICS}
    counts: dict[str, int] = {}
    dups: dict[str, int] = {}
    diags: list[Any] = []
    own: dict[tuple[str, str], Any] = {}
    with Reader(bag) as reader:
        stores = {c.id: _connection_store(c, store, own) for c in reader.connections}
        for conn, _t, raw in reader.messages():
            topic = conn.topic
            counts[topic] = counts.get(topic, 0) + 1
            msg = stores[conn.id].deserialize_cdr(raw, conn.msgtype)
            if topic == "/diagnostics":
                diags.append(msg)
                continue
            rel = topic[len(ns) + 1:] if topic.startswith(ns + "/") else topic
            if rel not in messages:
                continue
            tick = int(msg.tick)
            if tick in messages[rel]:
                dups[rel] = dups.get(rel, 0) + 1
            else:
                messages[rel][tick] = msg
    return Run(bag, ns or "/", messages, counts, dups, diags,
               dict(doc.get("scenario") or {}), dict(doc.get("run") or {}), meta)


# -------------------------------------------------------------------------------------
# Traces


def _truth(m: Any) -> SimpleNamespace:
    return SimpleNamespace(T1=m.t1, T2=m.t2, xi_s=m.xi_s, xi_t=m.xi_t, xi=m.xi,
                           strain=m.strain, strain_measured=m.strain_measured,
                           r_el=m.r_el, sigma=m.sigma, h=m.h, zone=int(m.zone))


def _estimate(m: Any, prediction_zone: int) -> SimpleNamespace:
    nis = float(m.nis)
    innov = float(m.innovation)
    s = innov * innov / nis if nis and math.isfinite(nis) else math.nan
    return SimpleNamespace(T1=m.t1, T2=m.t2, xi_s=m.xi_s, xi_t=m.xi_t, xi=m.xi,
                           strain=m.strain, r_el=m.r_el, sigma=m.sigma, h=m.h,
                           zone=int(m.estimator_zone), prediction_zone=prediction_zone,
                           innovation=innov, innovation_variance=s, nis=nis,
                           covariance=np.asarray(m.covariance, dtype=float).reshape(9, 9))


def trace_ticks(run: Run) -> list[int]:
    """Ticks k of the traces: strain, state, estimate and voltage_cmd all recorded (and
    zone, reference when the graph has them), k below the plant's last sample."""
    need = ["strain", "plant/state", "estimate", "voltage_cmd"]
    need += [t for t in ("zone", "reference") if run.has(t)]
    if not run.has("strain"):
        return []
    last = max(run.messages["strain"])
    common = set(run.messages["strain"])
    for t in need[1:]:
        common &= set(run.messages[t])
    return sorted(k for k in common if k < last)


def sample_time(run: Run) -> float:
    return float(run.params("plant").get("sample_time", 0.005))


_EST_FIELDS = (("T1", "t1"), ("T2", "t2"), ("xi_s", "xi_s"), ("xi_t", "xi_t"), ("xi", "xi"),
               ("strain", "strain"), ("r_el", "r_el"), ("sigma", "sigma"), ("h", "h"),
               ("innovation", "innovation"), ("nis", "nis"))


def _same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


def replay_estimator(run: Run, ticks: list[int], zones_in: list[int | None]
                     ) -> list[Any] | None:
    """The ekf_node's estimator replayed on the recorded inputs (the voltage, strain and
    resistance of each strain sample, the zone it was given): its Estimates if they equal the
    recorded estimates bitwise (then prediction_zone and innovation_variance are the
    filter's own), else None."""
    from sma_ekf.nodes.ekf_node import EKF_SPECS, EkfNode

    m = run.messages
    if not ticks or ticks != list(range(ticks[0], ticks[0] + len(ticks))) or ticks[0] != 0:
        return None
    v = _defaults(EKF_SPECS) | run.params("estimator")
    try:
        est = EkfNode._make_estimator(v)
    except Exception:
        return None
    command = v.get("voltage_source") == "command"
    out = []
    for k, zin in zip(ticks, zones_in):
        sm = m["strain"][k]
        if command:
            prev = m["voltage_cmd"].get(k - 1)
            volt = float(prev.voltage) if prev is not None else 0.0
        else:
            volt = float(sm.voltage_applied)
            volt = volt if math.isfinite(volt) else 0.0
        # the resistance sample as the node fuses it (NaN: none; bags without the field)
        e = est.step(volt, float(sm.strain), zin,
                     resistance=float(getattr(sm, "resistance", math.nan)),
                     resistance_variance=float(getattr(sm, "resistance_variance", math.nan)))
        rec = m["estimate"][k]
        if not all(_same(float(getattr(e, a)), float(getattr(rec, b))) for a, b in _EST_FIELDS) \
                or int(e.zone) != int(rec.estimator_zone) \
                or not np.array_equal(e.covariance.ravel(), np.asarray(rec.covariance)):
            return None
        out.append(e)
    return out


def build_traces(run: Run, replay: bool = True) -> dict[str, np.ndarray]:
    """The offline runner's trace arrays (TraceRecorder.arrays() keys) from the bag
    (``replay``: the estimator replay of :func:`replay_estimator` supplies the
    prediction zone and innovation variance when it reproduces the recorded estimates)."""
    dt = sample_time(run)
    m = run.messages
    use_zone = bool(run.params("estimator").get("use_zone", True)) and run.has("zone")
    ticks = trace_ticks(run)
    zones_in: list[int | None] = []
    for k in ticks:
        if use_zone:
            zones_in.append(0 if k == 0 or (k - 1) not in m["zone"]
                            else int(m["zone"][k - 1].transformation_zone))
        else:
            zones_in.append(None)
    replayed = replay_estimator(run, ticks, zones_in) if replay else None
    run.estimator_replayed = replayed is not None
    rec = TraceRecorder()
    for i, k in enumerate(ticks):
        zin = zones_in[i]
        if run.has("reference"):
            ref = m["reference"][k]
            r, active = float(ref.strain), bool(ref.active)
        else:
            r, active = 0.0, True
        zone = int(m["zone"][k].zone) if run.has("zone") else 0
        v = float(m["voltage_cmd"][k].voltage)
        est = replayed[i] if replayed is not None else \
            _estimate(m["estimate"][k], -1 if zin is None else zin)
        rec.add(TickRecord(k, k * dt, r, active, v, zone, zin,
                           _truth(m["plant/state"][k]), est))
    return rec.arrays()


def replay_steps(run: Run, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """``protocols_control.run_controller``'s result (traces, steps with the bang-bang
    times, energy) from the plant model replayed under the applied voltages."""
    from sma_controller.experiments.protocols_control import bang_bang_time

    ticks = trace_ticks(run)
    m = run.messages
    dt = sample_time(run)
    act, v = make_plant(run.params("plant"))
    matches = bool(ticks) and ticks[0] == 0
    steps: list[dict[str, Any]] = []
    prev = None
    for k in ticks:
        if matches and act.state.strain_measured != m["plant/state"][k].strain_measured:
            matches = False
        ref = m["reference"][k]
        idx = int(ref.step_index)
        if bool(ref.active) and idx != prev:
            r = float(ref.strain)
            steps.append({"k": k - ticks[0], "t": k * dt, "reference": r,
                          "strain_start": float(m["plant/state"][k].strain),
                          "energy_start_J": float(act.energy.electrical) if matches else None,
                          "bang_bang_s": bang_bang_time(act, r) if matches else None})
        prev = idx
        nxt = m["strain"].get(k + 1)
        applied = float(nxt.voltage_applied) if nxt is not None else \
            float(m["voltage_cmd"][k].voltage)
        if matches:
            _apply_inputs(act, v)
            act.step(applied, dt)
    if matches:
        energy = float(act.energy.electrical)
    else:  # no replay (hardware, or a plant the model does not reproduce)
        power = np.array([float(m["plant/state"][k].power) for k in ticks])
        cum = np.concatenate([[0.0], np.cumsum(power[1:] * dt)]) if power.size else power
        for s in steps:
            s["energy_start_J"] = float(cum[s["k"]])
        energy = float(cum[-1]) if cum.size else 0.0
    return {"traces": arrays, "steps": steps, "energy_J": energy, "n": len(ticks),
            "replay_matches": matches}


# -------------------------------------------------------------------------------------
# Protocol reports


def _model(run: Run):
    from sma_plant.ros.node_util import model_from_values

    return model_from_values(run.params("plant"))


def _transient(sc: dict[str, Any], delay: float) -> float:
    """The scenario's ``report.transient`` [s], else the offline runner's: P5
    ``P5_TRANSIENT + (delay - 120 s)`` (protocols_ekf.p5_cases), P3 and P4 0."""
    given = (sc.get("report") or {}).get("transient")
    if given is not None:
        return float(given)
    if sc.get("protocol") == "p5":
        from sma_controller.experiments.protocols_ekf import P5_TRANSIENT

        return max(P5_TRANSIENT + (delay - 120.0), 0.0)
    return 0.0


def graph_excursion(run: Run) -> tuple[float, float, float] | None:
    """The controller's calibration excursion of a run (controller_node ``excursion.*``):
    (start [s], duration [s], voltage [V]), None when there is none."""
    ctrl = run.params("controller")
    start = float(ctrl.get("excursion.start", 0.0))
    duration = float(ctrl.get("excursion.duration", 0.0))
    voltage = float(ctrl.get("excursion.voltage", 1.0))
    return None if duration == 0.0 or voltage == 0.0 else (start, duration, voltage)


def offline_excursion(run: Run, delay: float) -> float | None:
    """The run's excursion as ``CaseSpec.excursion`` [s]: 0 without one; its duration S
    when it has the offline form (V_SAT over the last S s of the reference's delay,
    protocols_ekf.excursion_voltage; the bring-up's ``--excursion S``); None for another
    form, which the offline runner cannot give."""
    exc = graph_excursion(run)
    if exc is None:
        return 0.0
    start, duration, voltage = exc
    if voltage != float(_model(run).V_SAT) or abs(start + duration - delay) > 1e-9:
        return None
    return duration


def case_spec(run: Run, duration: float):
    """The protocols_ekf.CaseSpec of a P3-P5 run (an excursion without the offline form,
    :func:`offline_excursion`, is left out: excursion 0)."""
    from sma_controller.experiments.protocols_ekf import THESIS_FIGURES, CaseSpec

    sc = run.scenario
    plant = run.params("plant")
    est = run.params("estimator")
    ref = run.params("reference")
    p0 = list(est.get("p0") or [])
    kind = str(ref.get("kind", "pulses" if "open_loop" in run.nodes else "square"))
    case = str(sc.get("case") or sc.get("name") or "case")
    delay = float(ref["delay"] if "delay" in ref else
                  (sc.get("open_loop_schedule") or {}).get("start", 0.0))
    return CaseSpec(
        name=case, protocol=str(sc.get("protocol", "")), reference=kind,
        sigma=float(plant.get("sigma", 200.0)), h=float(plant.get("h", 15.0)),
        sigma0f=float(est.get("sigma0", 200.0)), h0f=float(est.get("h0", 15.0)),
        delay=delay,
        duration=duration,
        transient=_transient(sc, float(ref.get("delay", 120.0))),
        seed=int(plant.get("noise_seed", 1)),
        thesis=case if case in THESIS_FIGURES else None,
        p0_sigma=float(p0[4]) if len(p0) >= 6 else 400.0,
        p0_h=float(p0[5]) if len(p0) >= 6 else 225.0,
        excursion=offline_excursion(run, delay) or 0.0)


def report_estimator(runs: list[Run], out: Path, plots: bool) -> dict[str, Any]:
    """P3-P5: the ``{"cases": [...]}`` of protocols_ekf.run_cases, one case per bag."""
    from sma_controller.experiments.protocols_ekf import case_entry

    results = []
    for run in runs:
        a = build_traces(run)
        spec = case_spec(run, len(a["t"]) * sample_time(run))
        results.append(case_entry(a, spec, out if plots else None))
    return {"cases": results}


def report_controllers(runs: list[Run], out: Path, plots: bool) -> dict[str, Any]:
    """P6: protocols_control.run_case's document from one bag per controller."""
    from sma_controller.experiments import protocols_control as pc
    from sma_controller.nodes.reference_node import REFERENCE_SPECS, generator_from_values

    by: dict[str, Run] = {}
    for run in runs:
        if run.controller in by:
            raise SystemExit(f"report: two bags of the {run.controller} controller")
        by[run.controller] = run
    first = runs[0]
    params = _model(first)
    ref = generator_from_values(_defaults(REFERENCE_SPECS) | first.params("reference"))
    delay = float(ref.delay)
    plant = first.params("plant")
    est = first.params("estimator")
    h = float(plant.get("h", 15.0))
    sc = first.scenario
    name = str(sc.get("case") or sc.get("name") or "case")
    doc: dict[str, Any] = {
        "case": name, "reference": ref.to_dict(), "h": h,
        "sigma": float(plant.get("sigma", 200.0)), "delay_s": delay,
        "seed": int(plant.get("noise_seed", 1)),
        "estimator": {"sigma0": float(est.get("sigma0", 200.0)),
                      "h0": float(est.get("h0", 15.0))},
    }
    replays: dict[str, dict[str, Any]] = {}
    for c, run in by.items():
        replays[c] = replay_steps(run, build_traces(run))
        doc[c] = pc.controller_metrics(replays[c], delay, params)
        doc["duration_s"] = replays[c]["n"] * sample_time(run)
    if all(c in by for c in pc.CONTROLLERS):
        doc["comparison"] = pc.comparison(doc["variable"], doc["fixed"])
        if plots:
            title = (f"P6 {name} (graph, {first.clock}): variable vs fixed PID, "
                     f"{doc['sigma']:g} MPa, h = {h:g} W/(m^2 K), seed {doc['seed']}")
            doc["figure"] = pc.plot_case(name, replays, title, out, delay)
    elif plots:
        doc["figure"] = plot_overview(next(iter(by.values())),
                                      next(iter(replays.values()))["traces"], out)
    doc["tuning"] = {c: {"zone_selector": r.params("zone_selector"),
                         "controller": r.params("controller")} for c, r in by.items()}
    doc["seeds"] = {"noise": doc["seed"],
                    "reference": int(first.params("reference").get("seed", 0))
                    if ref.kind == "random" else None}
    doc["_replay_matches"] = {c: r["replay_matches"] for c, r in replays.items()}
    return doc


def report_generic(runs: list[Run], out: Path, plots: bool) -> dict[str, Any]:
    """Any other scenario: summary figures and an overview plot per bag."""
    cases = []
    for run in runs:
        a = build_traces(run)
        rep = replay_steps(run, a) if run.has("reference") else None
        act = run.scenario.get("case") or run.scenario.get("name") or run.path.name
        entry: dict[str, Any] = {
            "name": act, "controller": run.controller, "ticks": int(len(a["t"])),
            "duration_s": float(len(a["t"]) * sample_time(run)),
            "peak_T1": float(np.max(a["true_T1"])) if len(a["t"]) else None,
            "peak_T2": float(np.max(a["true_T2"])) if len(a["t"]) else None,
            "voltage_max": float(np.max(a["voltage"])) if len(a["t"]) else None,
        }
        if rep is not None:
            entry["energy_J"] = rep["energy_J"]
            on = a["reference_active"].astype(bool)
            entry["iae"] = float(np.sum(np.abs(a["reference"] - a["true_strain"])[on])
                                 * sample_time(run))
        if plots:
            entry["figure"] = plot_overview(run, a, out)
        cases.append(entry)
    return {"cases": cases}


def plot_overview(run: Run, a: dict[str, np.ndarray], out: Path) -> str:
    """Strain and reference, voltage, temperatures of one run."""
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    t = a["t"]
    axs[0].plot(t, a["true_strain"] * 100.0, "k-", lw=1.0, label="plant")
    axs[0].plot(t, a["est_strain"] * 100.0, "r--", lw=0.8, label="estimate")
    axs[0].plot(t, a["reference"] * 100.0, "b:", lw=1.0, label="reference")
    axs[0].set_ylabel("strain [%]")
    axs[1].plot(t, a["voltage"], "b-", lw=0.6)
    axs[1].set_ylabel("voltage [V]")
    axs[2].plot(t, a["true_T1"], "k-", lw=1.0, label="T1")
    axs[2].plot(t, a["true_T2"], "k--", lw=1.0, label="T2")
    axs[2].plot(t, a["est_T1"], "r:", lw=0.8, label="T1 estimate")
    axs[2].set_ylabel("T [degC]")
    axs[2].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    name = str(run.scenario.get("name") or run.path.parent.name)
    fig.suptitle(f"{name}: {run.controller}, {run.clock} (graph bag {run.path})")
    fig.tight_layout()
    f = out / f"{name}_{run.controller}_overview.png"
    fig.savefig(f, dpi=90)
    plt.close(fig)
    return f.name


# -------------------------------------------------------------------------------------
# Command line


def make_report(bags: list[str | Path], out: str | Path, plots: bool = True,
                argv: list[str] | None = None) -> dict[str, Any]:
    """Read the bags, write ``out/metrics.json`` (and the plots); return the document."""
    from sma_controller.experiments.runner import DESCRIPTIONS, jsonable, package_versions

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = [read_run(b) for b in bags]
    protocols = {str(r.scenario.get("protocol", "")) for r in runs}
    if len(protocols) > 1:
        raise SystemExit(f"report: bags of different protocols {sorted(protocols)}")
    protocol = protocols.pop()
    if protocol in ("p3", "p4", "p5"):
        metrics = report_estimator(runs, out, plots)
    elif protocol == "p6":
        metrics = report_controllers(runs, out, plots)
    else:
        metrics = report_generic(runs, out, plots)
    replay = metrics.pop("_replay_matches", None)
    seeds = metrics.pop("seeds", None) or {
        "seed": int(runs[0].params("plant").get("noise_seed", 1))}
    params = _model(runs[0])
    doc = {
        "protocol": protocol or "graph",
        "description": DESCRIPTIONS.get(protocol, str(runs[0].scenario.get("description",
                                                                            ""))),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": ["python", "-m", "sma_controller.report", *(argv or [])],
        "inputs": {"bags": [str(r.path) for r in runs], "out": str(out), "plots": plots},
        "model_parameters": {"set": runs[0].params("plant").get("model.parameter_set",
                                                                "thesis"),
                             "values": params.to_dict()},
        "versions": package_versions(),
        "seeds": seeds,
        "wall_time_s": time.perf_counter() - t0,
        "metrics": metrics,
        "figures": sorted(p.name for p in out.glob("*.png")),
        "source": {
            "graph": True,
            "runs": [{"bag": str(r.path), "scenario": r.scenario.get("name"),
                      "clock": r.clock, "controller": r.controller,
                      "ticks": len(trace_ticks(r)), "message_counts": r.counts,
                      "duplicates": r.duplicates} for r in runs],
            "reconstructed": ["estimator_zone_in"]
            + ([] if all(r.estimator_replayed for r in runs) else
               ["est_prediction_zone", "est_innovation_variance"])
            + (["energy_J", "bang_bang_s (plant replay)"] if protocol == "p6" else []),
            "estimator_replayed": {str(r.path): r.estimator_replayed for r in runs},
            "replay_matches": replay,
        },
    }
    doc = jsonable(doc)
    (out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return doc


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m sma_controller.report",
                                 description="metrics.json and plots from graph bags")
    ap.add_argument("bags", nargs="+", help="bag directories or bring-up run directories")
    ap.add_argument("--out", required=True, type=Path, help="output directory (created)")
    ap.add_argument("--no-plots", action="store_true", help="metrics.json only")
    ns = ap.parse_args(argv)
    try:
        doc = make_report(ns.bags, ns.out, not ns.no_plots, argv)
    except FileNotFoundError as exc:
        print(f"report: {exc}", file=sys.stderr)
        return 2
    print(f"report: wrote {ns.out / 'metrics.json'}"
          + (f" and {len(doc['figures'])} figure(s): "
             + ", ".join(str(ns.out / f) for f in doc["figures"]) if doc["figures"] else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = ["Run", "bag_path", "build_traces", "case_spec", "make_plant", "make_report",
           "read_run", "replay_steps", "trace_ticks"]
