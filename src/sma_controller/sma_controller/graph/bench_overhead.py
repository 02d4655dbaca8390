"""bench_overhead: what the ROS graph costs against the offline loop, in ONE run (issue 16).

    python -m sma_controller.bench_overhead [--scenario p6_square] [--controller variable]
        [--lockstep-seconds 30] [--realtime-seconds 30] [--reference-delay 5]
        [--modes processes,composed[,composed-dds,floor]] [--priority normal]
        [--executor events] [--json FILE]

On the same scenario and machine, one after the other in this command:

1. **offline**: the offline loop (:class:`sma_controller.experiments.loop.ClosedLoop`: plant,
   estimator, zone selector and PID objects of the P6 runner,
   :func:`sma_controller.experiments.protocols_control.run_controller`'s set-up) ticked for the
   lockstep duration, no trace recording: simulated seconds per wall second;
2. **lockstep**, per mode (``processes``: one process per node, ``composed``: every node
   in one process, ``bringup --compose``; ``composed-dds``: the same without intra-process
   delivery, to compare): the bring-up's lockstep run (no bag) of the
   same simulated time, its speed (simulated time / wall time of the ticking, from the
   plant's log), its wall time per tick, the **ratio to the offline loop**, and the CPU of
   the graph; ``floor``: the separate processes' topology (topics, message types, QoS,
   executor, handshake) with no science (:mod:`sma_controller.graph.floor`), what the
   middleware alone costs per tick, set against the time per tick the target of the
   separate processes allows (lockstep only);
3. **real time**, per mode: :func:`sma_controller.graph.bench.run_bench` (200 Hz, the
   probe, :class:`~sma_controller.graph.bench.StallMonitor` and CPU windows): tick rate,
   missed ticks, strain-to-voltage latency p50 / p99 (probe and the plant's own), CPU of
   the graph (% of one core), and the machine's wake-up floor measured during that run.

``--executor`` picks the nodes' executor in every graph run (default events, rclpy's
EventsExecutor; ``lean``: :class:`sma_plant.ros.lean_executor.LeanExecutor`; ``single``:
rclpy's SingleThreadedExecutor); a comma-separated list runs every lockstep mode with
each of them, in this command (the real-time runs use the first).

The speed figures are ratios measured in the same command (the machine is shared: the
absolute numbers move with the load, the ratios much less). Nothing is asserted; the
figures are printed (and written with ``--json``). The issue's targets are printed next
to the figures: lockstep composed >= 0.35x the offline loop, separate processes >= 0.15x,
real time composed < 35 % of one core with latency p99 < 2 ms at normal priority.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from sma_controller.graph.bringup import (
    EXECUTORS,
    EXIT_USAGE,
    Bringup,
    BringupError,
    RunOptions,
    Scenario,
    domain_id,
    node_parameters,
    parse_overrides,
    parse_priority,
    priority_text,
)

MODES = ("processes", "composed", "composed-dds", "floor")
#: the modes run by default (composed-dds: composed without intra-process delivery, to
#: compare; floor: the separate processes' topology without science, lockstep only)
DEFAULT_MODES = ("processes", "composed")
#: mode -> the bring-up's RunOptions of the mode
MODE_OPTIONS: dict[str, dict[str, bool]] = {
    "processes": {}, "composed": {"compose": True},
    "composed-dds": {"compose": True, "intra_process": False}, "floor": {"floor": True}}
#: the issue's targets (ratios to the offline loop; real time composed); the floor has
#: none of its own: it is set against the target of the separate processes
TARGET_LOCKSTEP = {"composed": 0.35, "processes": 0.15, "composed-dds": 0.35, "floor": 0.15}
TARGET_RT_CPU = 35.0  # [% of one core], composed
TARGET_RT_P99_MS = 2.0


def offline_speed(sc: Scenario, overrides: dict[str, dict[str, Any]], controller: str,
                  seconds: float) -> dict[str, Any]:
    """Simulated seconds per wall second of :class:`~sma_controller.experiments.loop.ClosedLoop` on
    the
    scenario's plant (load, h, seed), estimator (initial values, p0) and the P6 controller
    and zone selector (the tuning of :mod:`sma_controller.experiments.protocols_control`, which the
    lockstep graph reproduces bitwise), reference with the run's delay."""
    from sma_controller.experiments import protocols_control as pc
    from sma_controller.experiments.loop import ClosedLoop
    from sma_controller.control.zones import ZoneSelector
    from sma_ekf.filter import StateEstimator
    from sma_plant.model import Actuator
    from sma_plant.ros.node_util import model_from_values

    plant_p = node_parameters(sc, "plant", "lockstep", controller, seconds, overrides)
    ref_p = node_parameters(sc, "reference", "lockstep", controller, seconds, overrides)
    p = model_from_values(plant_p)
    h = float(plant_p.get("h", 35.0))
    sigma = float(plant_p.get("sigma", pc.SIGMA))
    reference = pc.make_reference(str(ref_p.get("kind", "square")),
                                  delay=float(ref_p.get("delay", pc.DELAY)),
                                  step_length=float(ref_p.get("step_length", pc.RANDOM_STEP)),
                                  seed=int(ref_p.get("seed", 1)))
    plant = Actuator(p, sigma=sigma, h=h, noise=True,
                     noise_seed=int(plant_p.get("noise_seed", 1)))
    est = StateEstimator(p, sigma0=sigma, h0=h, dt=p.t_s,
                         p0={"sigma": pc.P0_CORRECT[0], "h": pc.P0_CORRECT[1]})
    loop = ClosedLoop(plant, est, pc.make_controller(controller, p, None, None), reference,
                      ZoneSelector(p))
    n = int(round(seconds / p.t_s))
    t0 = time.perf_counter()
    for _ in range(n):
        loop.tick()
    wall = time.perf_counter() - t0
    return {"ticks": n, "sim_s": n * p.t_s, "wall_s": wall,
            "speed_factor": n * p.t_s / wall if wall > 0 else math.nan,
            "us_per_tick": wall / n * 1e6 if n else math.nan}


def lockstep_speed(sc: Scenario, overrides: dict[str, dict[str, Any]], controller: str,
                   seconds: float, dom: int, workdir: Path, executor: str = "events",
                   **mode: Any) -> dict[str, Any]:
    """One lockstep bring-up (no bag) of ``seconds`` simulated, with the RunOptions
    ``mode`` (:data:`MODE_OPTIONS`, ``cpus``): its speed and CPU."""
    opts = RunOptions(scenario=sc, clock="lockstep", controller=controller,
                      duration=float(seconds), log_dir=workdir, domain_id=dom,
                      overrides=overrides, executor=executor, quiet=True, **mode)
    b = Bringup(opts)
    b.plan()
    code = b.run()
    r = b.result
    return {"exit_code": code, "cpus": mode.get("cpus"), "sim_s": r.get("sim_s"),
            "tick_wall_s": r.get("tick_wall_s"),
            "speed_factor": r.get("speed_factor"),
            "graph_cpu_percent": r.get("graph_cpu_percent"),
            "cpu_percent": {k: e.get("cpu_percent") for k, e in r.get("nodes", {}).items()},
            "logs": str(workdir / "logs")}


def ratio(a: float | None, b: float | None) -> float:
    if a is None or b is None or not b or not math.isfinite(a) or not math.isfinite(b):
        return math.nan
    return a / b


def ms_per_tick(ls: dict[str, Any], dt: float) -> float:
    """Wall time [ms] of one tick of a lockstep run of tick period ``dt`` [s]."""
    return 1e3 * dt / ls["speed_factor"] if ls.get("speed_factor") else math.nan


def floor_lines(r: dict[str, Any], dt: float) -> list[str]:
    """What the floor says of the processes' target: its time per tick against the
    time per tick the target allows (the offline loop's / the target ratio), the floor
    plus the science itself (the offline loop's time per tick: plant, estimator, zone
    selector and controller run one after the other on the chain) against it, and what
    the real processes spend above the floor (the science and the nodes' own code)."""
    lines = []
    science = r["offline"]["us_per_tick"] * 1e-3
    allowed = science / TARGET_LOCKSTEP["processes"]
    for key, ls in r.get("lockstep", {}).items():
        if key.split(" ")[0] != "floor":
            continue
        floor = ms_per_tick(ls, dt)
        if floor > allowed:
            verdict = (f"the floor alone is {floor / allowed:.2f}x the budget: the target is "
                       "NOT reachable with this middleware and topology")
        elif floor + science > allowed:
            verdict = (f"with the science itself ({science:.3f} ms, serial on the chain) "
                       f"{floor + science:.3f} ms = {(floor + science) / allowed:.2f}x the "
                       "budget: the target is NOT reachable with this middleware and "
                       "topology")
        else:
            verdict = (f"floor and science ({science:.3f} ms) leave "
                       f"{allowed - floor - science:.3f} ms per tick for the nodes' own code")
        lines.append(f"{key}: the middleware alone costs {floor:.3f} ms per tick = "
                     f"{ls['ratio']:.3f}x the offline loop; the processes target "
                     f"(>= {TARGET_LOCKSTEP['processes']:g}x) allows {allowed:.3f} ms per "
                     f"tick: {verdict}")
        real_key = key.replace("floor", "processes", 1)
        real = r["lockstep"].get(real_key)
        if real is not None:
            lines.append(f"  {real_key}: {ms_per_tick(real, dt):.3f} ms per tick, "
                         f"{ms_per_tick(real, dt) - floor:.3f} ms above the floor")
    return lines


def summary_lines(r: dict[str, Any]) -> list[str]:
    """The report's lines (also what the test parses)."""
    off = r["offline"]
    lines = [f"scenario {r['scenario']} ({r['controller']}), scheduling {r['scheduling']}, "
             f"{r.get('cores', '?')} cores; load average before "
             f"{r.get('load_before', '?')}",
             f"offline ClosedLoop: {off['sim_s']:.1f} s simulated in {off['wall_s']:.2f} s: "
             f"{off['speed_factor']:.2f}x real time ({off['us_per_tick']:.0f} us per tick)"]
    dt = off["sim_s"] / off["ticks"] if off.get("ticks") else math.nan
    for key, ls in r.get("lockstep", {}).items():
        mode = key.split(" ")[0]
        target = TARGET_LOCKSTEP.get(mode)
        met = "met" if ls["ratio"] >= target else "NOT met"
        goal = (f"target >= {target:g}: {met}" if mode != "floor" else
                "no science: set against the processes' target below")
        lines.append(f"lockstep {key:9s}: {ls['speed_factor']:.2f}x real time = "
                     f"{ls['ratio']:.3f}x the offline loop ({goal}); "
                     f"{ms_per_tick(ls, dt):.3f} ms per tick; "
                     f"graph CPU {ls['graph_cpu_percent']:.1f} % of one core")
    lines += floor_lines(r, dt)
    for mode, rt in r.get("realtime", {}).items():
        p = rt["probe"]
        pl = rt.get("plant_log", {})
        ms = rt.get("machine_stalls", {})
        if p.get("samples", 0) < 2:
            lines.append(f"real time {mode:9s}: no samples (exit {rt['exit_code']})")
            continue
        cpu = rt.get("graph_cpu_percent") or math.nan
        lines.append(
            f"real time {mode:9s}: {p['rate_hz']:.3f} Hz; missed ticks {p['missed_ticks']} "
            f"(plant: missed commands {pl.get('missed_commands', '?')}, late ticks "
            f"{pl.get('late_ticks', '?')}); latency p50 {p['latency_p50_ms']:.3f} ms p99 "
            f"{p['latency_p99_ms']:.3f} ms (plant's own p50 "
            f"{pl.get('latency_p50_ms', math.nan):.3f} p99 "
            f"{pl.get('latency_p99_ms', math.nan):.3f}); graph CPU {cpu:.1f} % of one core")
        if ms.get("wakeups"):
            lines.append(f"  machine floor during it: {ms['wakeups']} wake-ups of a "
                         f"{ms['period_ms']:g} ms thread, later than 5 ms {ms['over_5ms']}, "
                         f"2.5 ms {ms['over_2_5ms']}, 1 ms {ms['over_1ms']}; p99 "
                         f"{ms['p99_ms']:.3f} ms, max {ms['max_ms']:.3f} ms")
        if mode.startswith("composed"):
            ok_cpu = cpu < TARGET_RT_CPU
            ok_lat = p["latency_p99_ms"] < TARGET_RT_P99_MS
            lines.append(f"  targets: CPU < {TARGET_RT_CPU:g} % {'met' if ok_cpu else 'NOT met'}"
                         f", latency p99 < {TARGET_RT_P99_MS:g} ms "
                         f"{'met' if ok_lat else 'NOT met'}")
    return lines


def parse_variant(text: str) -> tuple[str, dict[str, dict[str, Any]], tuple[int, ...] | None]:
    """``--variant LABEL:ITEM[;ITEM...]``, ITEM ``cpus=0[,1...]`` (the node processes' CPU
    affinity) or ``ROLE.NAME=VALUE`` (a parameter, as ``--param``): (label, parameter
    overrides, cpus or None)."""
    label, sep, items = text.partition(":")
    if not sep or not label.strip() or not items.strip():
        raise BringupError(f"--variant {text!r}: LABEL:ITEM[;ITEM...]")
    params, cpus = [], None
    for item in (i.strip() for i in items.split(";") if i.strip()):
        if item.startswith("cpus="):
            try:
                cpus = tuple(int(c) for c in item[5:].split(","))
            except ValueError:
                raise BringupError(f"--variant {text!r}: cpus=N[,N...]") from None
        else:
            params.append(item)
    return label.strip(), parse_overrides(params), cpus


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sma_controller.bench_overhead",
                                 description="offline loop vs lockstep and real-time graph "
                                             "(separate processes, composed), in one run")
    ap.add_argument("--scenario", default="p6_square")
    ap.add_argument("--controller", choices=("variable", "fixed"), default=None)
    ap.add_argument("--lockstep-seconds", type=float, default=30.0, metavar="S",
                    help="simulated time of the offline and lockstep runs (default 30)")
    ap.add_argument("--realtime-seconds", type=float, default=30.0, metavar="S",
                    help="wall time of each real-time run (default 30; 0: none)")
    ap.add_argument("--reference-delay", type=float, default=5.0, metavar="S",
                    help="reference start [s] (the scenario's conditioning is shortened "
                         "to this, so a short run is closed-loop control; default 5)")
    ap.add_argument("--modes", default=",".join(DEFAULT_MODES),
                    help="graph modes, comma separated: processes, composed, composed-dds "
                         "(composed without intra-process delivery), floor (the processes' "
                         "topology without science, lockstep only; default: processes,"
                         "composed)")
    ap.add_argument("--executor", default="events", metavar="events|lean|single[,...]",
                    help="the nodes' executor (default events); several, comma separated: "
                         "each lockstep mode runs with each (real time: the first)")
    ap.add_argument("--variant", action="append", default=[],
                    metavar="LABEL:cpus=N[,N]|ROLE.NAME=VALUE[;...]",
                    help="also run every lockstep mode with these settings, right after "
                         "the default (key 'MODE [LABEL]'); e.g. 'pin0:cpus=0', "
                         "'depth100:common.qos_depth=100'; repeatable")
    ap.add_argument("--priority", default="normal", metavar="normal|nice:N|rt:N|auto",
                    help="scheduling of the real-time runs (default normal: the target's)")
    ap.add_argument("--param", "-p", action="append", default=[], metavar="ROLE.NAME=VALUE")
    ap.add_argument("--domain-id", default=None, help="ROS_DOMAIN_ID (number or 'auto')")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--log-dir", type=Path, default=None)
    return ap


def main(argv: list[str] | None = None) -> int:
    from sma_controller.graph.bench import print_report, run_bench

    ns = build_parser().parse_args(argv)
    try:
        sc = Scenario.load(ns.scenario)
        controller = ns.controller or sc.controller
        overrides = parse_overrides(ns.param)
        overrides.setdefault("reference", {}).setdefault("delay", float(ns.reference_delay))
        dom = domain_id(ns.domain_id)
        priority = parse_priority(ns.priority, "realtime")
        modes = [m.strip() for m in ns.modes.split(",") if m.strip()]
        bad = [m for m in modes if m not in MODES]
        if bad or not modes:
            raise BringupError(f"--modes {ns.modes!r}: {', '.join(MODES)}")
        executors = [e.strip() for e in ns.executor.split(",") if e.strip()]
        if not executors or any(e not in EXECUTORS for e in executors):
            raise BringupError(f"--executor {ns.executor!r}: {', '.join(EXECUTORS)}")
        if not ns.lockstep_seconds > 0 or ns.realtime_seconds < 0:
            raise BringupError("--lockstep-seconds must be > 0, --realtime-seconds >= 0")
        variants = [("", {}, None)] + [parse_variant(v) for v in ns.variant]
        texts = dict(zip((v[0] for v in variants[1:]), ns.variant))
    except BringupError as exc:
        print(f"[overhead] error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    workdir = Path(ns.log_dir) if ns.log_dir else Path(tempfile.mkdtemp(prefix="sma_ovh_"))
    report: dict[str, Any] = {
        "scenario": sc.name, "controller": controller, "scheduling": priority_text(priority),
        "cores": os.cpu_count(), "load_before": round(os.getloadavg()[0], 2),
        "lockstep_seconds": ns.lockstep_seconds, "realtime_seconds": ns.realtime_seconds,
        "domain_id": dom, "executors": executors, "lockstep": {}, "realtime": {}}
    code = 0
    print(f"[overhead] offline loop, {ns.lockstep_seconds:g} s simulated", flush=True)
    report["offline"] = offline_speed(sc, overrides, controller, ns.lockstep_seconds)
    for mode in modes:
        for ex in executors:
            for label, extra, cpus in variants:
                # the key: the mode, with the executor when it is not the only, default
                # one, and the variant's label
                key = (mode if executors == ["events"] else f"{mode} ({ex})") + (
                    f" [{label}]" if label else "")
                run = f"lockstep_{mode}_{ex}" + (f"_{label}" if label else "")
                print(f"[overhead] lockstep, {key}", flush=True)
                ov = {r: {**overrides.get(r, {}), **extra.get(r, {})}
                      for r in {*overrides, *extra}}
                ls = lockstep_speed(sc, ov, controller, ns.lockstep_seconds, dom,
                                    workdir / run,
                                    executor=ex, cpus=cpus, **MODE_OPTIONS[mode])
                ls["ratio"] = ratio(ls["speed_factor"], report["offline"]["speed_factor"])
                ls["variant"] = texts.get(label)
                report["lockstep"][key] = ls
                code = code or ls["exit_code"]
    if ns.realtime_seconds > 0:
        for mode in (m for m in modes if m != "floor"):  # the floor: lockstep only
            print(f"[overhead] real time, {mode}, {ns.realtime_seconds:g} s", flush=True)
            c, rt = run_bench(sc, overrides, ns.realtime_seconds, priority, dom,
                              workdir / f"realtime_{mode}", controller=controller,
                              quiet=True, executor=executors[0], **MODE_OPTIONS[mode])
            print_report(rt)
            report["realtime"][mode] = rt
            code = code or c
    report["load_after"] = round(os.getloadavg()[0], 2)
    print("[overhead] ---- summary (same command, same machine) ----")
    for line in summary_lines(report):
        print(f"[overhead] {line}", flush=True)
    if ns.json is not None:
        ns.json.write_text(json.dumps(report, indent=2) + "\n")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
