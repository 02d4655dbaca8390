"""bench_graph: the real-time benchmark of the whole node graph (issue 7).

    python -m sma_controller.bench_graph --seconds N --plant sim|serial
        [--scenario p6_square] [--controller variable|fixed] [--port PATH]
        [--reference-delay S] [--warmup S] [--param ROLE.NAME=VALUE ...]
        [--priority auto|normal|nice:N|rt:N] [--stages] [--compose] [--json FILE]

Runs the graph in real time through the bring-up (:class:`sma_controller.graph.bringup.Bringup`:
the same executables, params files, start order and CPU accounting as
``python -m sma_controller.bringup --clock realtime``) for N seconds, with

* ``--plant sim``: plant_node (real-time 200 Hz loop);
* ``--plant serial``: serial_driver_node talking to the board emulator
  (``python -m sma_plant.emulator``, started here with the scenario's load, h and noise
  seed, on a pty behind a symlink, its CPU reported apart), or to a real board with
  ``--port PATH``.

A probe node in this process subscribes ``strain`` and ``voltage_cmd`` and stamps every
arrival; after a ``--warmup`` (default 1 s) it gives

* tick rate: strain samples per second of wall time, and ticks per second from the tick
  numbers;
* missed ticks: tick numbers never published (gaps), samples never answered by a
  voltage_cmd, and answers that arrived after the next sample (too late for their tick);
* strain-to-voltage latency: arrival of voltage_cmd(k) minus arrival of strain(k) at the
  probe, p50 / p99 / max (the graph's estimator -> zone selector -> controller chain;
  the plant's own figure, which includes one more DDS hop, is printed too);
* CPU per node (% of one core, utime + stime over the run, from the bring-up), and the
  bench process's own (probe + monitor: the instrument, outside the graph figure);
* machine wake-up latency (:class:`StallMonitor`): how often a 1 ms thread at the nodes'
  scheduling woke more than 5 / 2.5 / 1 ms late, the floor under the missed ticks;
* with ``--stages``: each node's share of the chain, from the DDS source timestamps
  (the write of its output minus the write of the last input it waits for).

The default scenario's 120 s parameter conditioning at 0 V is shortened to
``--reference-delay`` (default 5 s) so that a short run exercises the closed loop. Figures
are printed (and written with ``--json``), never asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from collections.abc import Callable
from typing import Any

from sma_plant.model import NOISE_VARIANCE

from sma_controller.graph.bringup import (
    EXIT_USAGE,
    Bringup,
    BringupError,
    RunOptions,
    Scenario,
    child_setup,
    cpu_seconds,
    domain_id,
    node_parameters,
    parse_overrides,
    parse_priority,
    priority_text,
)


class Probe:
    """Arrival times of strain(k) and voltage_cmd(k), in its own context and thread.

    With ``stages`` it also subscribes estimate, zone and reference and keeps the DDS
    source timestamp of every sample (:func:`stage_latencies`); that needs callbacks that
    take the MessageInfo, which only the SingleThreadedExecutor calls (rclpy 7.1's
    EventsExecutor raises SystemError), and costs about 25 % of a core more (measured:
    34 % of one core for five topics at 200 Hz), so it is off by default: the probe is
    the instrument and should load the 2-core machine as little as it can.
    """

    def __init__(self, namespace: str, stages: bool = False) -> None:
        import rclpy
        from sma_msgs.msg import (
            ControlZone,
            EstimatedState,
            StrainMeasurement,
            StrainReference,
            VoltageCommand,
        )

        from sma_plant.ros.node_util import control_qos

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("bench_probe", namespace=namespace,
                                      context=self.context, start_parameter_services=False)
        self.strain: dict[int, int] = {}  # tick -> monotonic ns of the first arrival
        self.strain_order: list[int] = []
        self.command: dict[int, int] = {}
        self.first_ns: int | None = None
        self.on_first = None
        #: topic -> tick -> DDS source timestamp [ns, system clock] of the first sample:
        #: the publisher's own write time, so stage latencies do not include the probe's
        #: scheduling
        self.source: dict[str, dict[int, int]] = {t: {} for t in STAGE_TOPICS}
        self.stages = stages
        qos = control_qos(1000)
        if stages:
            from rclpy.executors import SingleThreadedExecutor

            self.node.create_subscription(StrainMeasurement, "strain", self._on_strain_info,
                                          qos)
            self.node.create_subscription(VoltageCommand, "voltage_cmd", self._on_cmd_info,
                                          qos)
            for topic, mtype in (("estimate", EstimatedState), ("zone", ControlZone),
                                 ("reference", StrainReference)):
                self.node.create_subscription(mtype, topic, self._stamper(topic), qos)
            self.executor = SingleThreadedExecutor(context=self.context)
        else:
            from rclpy.experimental import EventsExecutor

            self.node.create_subscription(StrainMeasurement, "strain", self._on_strain, qos)
            self.node.create_subscription(VoltageCommand, "voltage_cmd", self._on_cmd, qos)
            self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="probe", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # context shut down while spinning
            pass

    def _stamper(self, topic: str):
        book = self.source[topic]

        def cb(m, info) -> None:
            book.setdefault(int(m.tick), int(info["source_timestamp"]))
        return cb

    def _on_strain_info(self, m, info) -> None:
        self.source["strain"].setdefault(int(m.tick), int(info["source_timestamp"]))
        self._on_strain(m)

    def _on_cmd_info(self, m, info) -> None:
        self.source["voltage_cmd"].setdefault(int(m.tick), int(info["source_timestamp"]))
        self._on_cmd(m)

    def _on_strain(self, m) -> None:
        now = time.monotonic_ns()
        k = int(m.tick)
        if k not in self.strain:
            self.strain[k] = now
            self.strain_order.append(k)
        if self.first_ns is None:
            self.first_ns = now
            if self.on_first is not None:
                self.on_first()

    def _on_cmd(self, m) -> None:
        self.command.setdefault(int(m.tick), time.monotonic_ns())

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        self._thread.join(2.0)

    def figures(self, warmup_s: float) -> dict[str, Any]:
        """The module docstring's figures, over the samples after the warm-up."""
        if self.first_ns is None:
            return {"samples": 0}
        t0 = self.first_ns + int(warmup_s * 1e9)
        ticks = [k for k in self.strain_order if self.strain[k] >= t0]
        if len(ticks) < 2:
            return {"samples": len(ticks)}
        times = [self.strain[k] for k in ticks]
        span = (times[-1] - times[0]) * 1e-9
        gaps = sum(max(0, b - a - 1) for a, b in zip(ticks, ticks[1:]))
        lat = []
        unanswered = late = 0
        for i, k in enumerate(ticks):
            c = self.command.get(k)
            if c is None:
                unanswered += 1
                continue
            lat.append((c - self.strain[k]) * 1e-9)
            nxt = ticks[i + 1] if i + 1 < len(ticks) else None
            if nxt is not None and c > self.strain[nxt]:
                late += 1
        lat.sort()

        def pct(q: float) -> float:
            return lat[min(len(lat) - 1, int(q * len(lat)))] if lat else math.nan

        return {
            "stages": stage_latencies(self.source, ticks) if self.stages else {},
            "samples": len(ticks), "window_s": span,
            "rate_hz": (len(ticks) - 1) / span if span > 0 else math.nan,
            "tick_rate_hz": (ticks[-1] - ticks[0]) / span if span > 0 else math.nan,
            "tick_gaps": gaps, "unanswered": unanswered, "late_answers": late,
            "missed_ticks": gaps + unanswered + late,
            "latency_n": len(lat), "latency_p50_ms": pct(0.5) * 1e3,
            "latency_p99_ms": pct(0.99) * 1e3,
            "latency_max_ms": lat[-1] * 1e3 if lat else math.nan,
        }


class CpuWindow:
    """CPU of one process over a wall-clock window [% of one core]: ``read()`` gives its
    CPU seconds (``time.process_time`` here, ``/proc`` for a child)."""

    def __init__(self, read: Callable[[], float]) -> None:
        self._read = read
        self._start: tuple[float, float] | None = None
        self._end: tuple[float, float] | None = None

    def start(self) -> None:
        self._start = (time.monotonic(), self._read())

    def stop(self) -> None:
        if self._start is not None:
            self._end = (time.monotonic(), self._read())

    def percent(self) -> float | None:
        """None when the window never started or has no length."""
        if self._start is None or self._end is None or self._end[0] <= self._start[0]:
            return None
        return 100.0 * (self._end[1] - self._start[1]) / (self._end[0] - self._start[0])


class StallMonitor:
    """The machine's own wake-up latency during the run, as cyclictest measures it: a thread
    of this process, at the nodes' scheduling, sleeps ``period_s`` on absolute deadlines and
    records how late it wakes. A wake-up later than one 5 ms tick is a stall no node could
    have met its deadline through; counting them next to the missed ticks tells a slow
    graph from a machine that stops (a VM whose vCPUs the host deschedules)."""

    def __init__(self, priority: tuple[str, int] | None, period_s: float = 0.001) -> None:
        self.period_ns = int(period_s * 1e9)
        self.priority = priority
        self.late_ns: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="stall_monitor", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():  # never started when no sample came
            self._thread.join(2.0)

    def _run(self) -> None:
        if self.priority is not None and self.priority[0] == "rt":
            try:  # this thread only (Linux: pid 0 is the calling thread)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority[1]))
            except OSError:
                pass
        deadline = time.monotonic_ns()
        while not self._stop.is_set():
            deadline += self.period_ns
            wait = deadline - time.monotonic_ns()
            if wait > 0:
                time.sleep(wait * 1e-9)
            now = time.monotonic_ns()
            self.late_ns.append(now - deadline)
            if now - deadline > self.period_ns:  # resynchronise after a stall
                deadline = now

    def figures(self) -> dict[str, Any]:
        return stall_figures(self.late_ns, self.period_ns * 1e-9)


def stall_figures(late_ns: list[int], period_s: float) -> dict[str, Any]:
    """Wake-ups, how many were later than 1 ms / 2.5 ms / 5 ms, p99 and max [ms]."""
    if not late_ns:
        return {"wakeups": 0}
    v = sorted(late_ns)
    return {"wakeups": len(v), "period_ms": period_s * 1e3,
            "over_1ms": sum(1 for x in v if x > 1_000_000),
            "over_2_5ms": sum(1 for x in v if x > 2_500_000),
            "over_5ms": sum(1 for x in v if x > 5_000_000),
            "p99_ms": v[min(len(v) - 1, int(0.99 * len(v)))] * 1e-6, "max_ms": v[-1] * 1e-6}


#: the graph's topics in tick order (GRAPH.md "Rate and order of one 5 ms tick")
STAGE_TOPICS = ("strain", "reference", "estimate", "zone", "voltage_cmd")

#: stage -> (topic whose write ends it, topics whose latest write starts it)
STAGES = {
    "reference": ("reference", ("strain",)),
    "estimator": ("estimate", ("strain",)),
    "zone_selector": ("zone", ("estimate", "reference")),
    "controller": ("voltage_cmd", ("zone", "estimate", "reference")),
    "chain": ("voltage_cmd", ("strain",)),
}


def stage_latencies(source: dict[str, dict[int, int]], ticks: list[int]
                    ) -> dict[str, dict[str, float]]:
    """Per-stage latency of tick k from the DDS source timestamps: the write of a node's
    output minus the write of the last input it waits for (TickSync), p50 / p99 / max
    [ms], and how many ticks took longer than 1 ms. ``chain`` is strain(k) to
    voltage_cmd(k), publisher to publisher; ``over_period`` counts the chains longer than
    one 5 ms tick (the plant's own missed-command count adds one more DDS hop)."""
    out: dict[str, dict[str, float]] = {}
    for name, (end, starts) in STAGES.items():
        lat = []
        for k in ticks:
            e = source[end].get(k)
            s = [source[t].get(k) for t in starts]
            if e is None or any(x is None for x in s):
                continue
            lat.append((e - max(s)) * 1e-6)
        lat.sort()
        if not lat:
            continue
        row = {"n": len(lat), "p50_ms": lat[len(lat) // 2],
               "p99_ms": lat[min(len(lat) - 1, int(0.99 * len(lat)))], "max_ms": lat[-1],
               "over_1ms": sum(1 for x in lat if x > 1.0)}
        if name == "chain":
            row["over_period"] = sum(1 for x in lat if x > 5.0)
        out[name] = row
    return out


def start_emulator(sc: Scenario, overrides: dict[str, dict[str, Any]], seconds: float,
                   workdir: Path, priority: tuple[str, int] | None = None
                   ) -> tuple[subprocess.Popen, str]:
    """The board emulator with the scenario's plant load, h and noise seed, at the nodes'
    scheduling priority (it stands for a board with its own processor)."""
    plant = node_parameters(sc, "plant", "realtime", "variable", seconds, overrides)
    link = workdir / "board"
    cmd = [sys.executable, "-m", "sma_plant.emulator", "--link", str(link),
           "--sigma", str(float(plant.get("sigma", 200.0))),
           "--h", str(float(plant.get("h", 15.0))),
           "--seed", str(int(plant.get("noise_seed", 1))),
           "--noise-variance", str(float(plant.get("noise_variance", NOISE_VARIANCE)))]
    if plant.get("coated") is False:
        cmd.append("--naked")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=child_setup(priority),
                            env=dict(os.environ, PYTHONUNBUFFERED="1"))
    first = proc.stdout.readline().strip()
    if not first.startswith("port "):
        proc.kill()
        raise BringupError(f"the emulator did not start: {first!r}")
    threading.Thread(target=lambda: [None for _ in proc.stdout], daemon=True).start()
    return proc, first[5:]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sma_controller.bench_graph",
                                 description="Real-time benchmark of the SMA node graph.")
    ap.add_argument("--seconds", type=float, default=30.0, help="run length [s] (wall)")
    ap.add_argument("--plant", choices=("sim", "serial"), default="sim")
    ap.add_argument("--port", default="", help="--plant serial: a real board's device "
                    "(default: start the emulator)")
    ap.add_argument("--scenario", default="p6_square")
    ap.add_argument("--controller", choices=("variable", "fixed"), default=None)
    ap.add_argument("--reference-delay", type=float, default=5.0, metavar="S",
                    help="reference start [s] (the scenario's conditioning delay is "
                         "shortened to this; default 5)")
    ap.add_argument("--warmup", type=float, default=1.0, metavar="S",
                    help="seconds of samples left out of the figures (default 1)")
    ap.add_argument("--param", "-p", action="append", default=[], metavar="ROLE.NAME=VALUE")
    ap.add_argument("--domain-id", default=None, help="ROS_DOMAIN_ID (number or 'auto')")
    ap.add_argument("--priority", default="auto", metavar="auto|normal|nice:N|rt:N",
                    help="scheduling of the nodes (and of the emulator), as the bring-up's: "
                         "auto = SCHED_FIFO 50 where permitted, else normal")
    ap.add_argument("--stages", action="store_true",
                    help="also time each node of the chain from the DDS source stamps "
                         "(probe subscribes 5 topics: about 25 %% of a core more)")
    ap.add_argument("--compose", action="store_true",
                    help="the composed graph (every node in one process, bringup --compose)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--log-dir", type=Path, default=None)
    return ap


def run_bench(sc: Scenario, overrides: dict[str, dict[str, Any]], seconds: float,
              priority: tuple[str, int] | None, dom: int, workdir: Path, *,
              plant: str = "sim", port: str = "", controller: str | None = None,
              stages: bool = False, warmup: float = 1.0, compose: bool = False,
              quiet: bool = False, intra_process: bool = True,
              executor: str = "events") -> tuple[int, dict[str, Any]]:
    """One real-time run of the graph with the probe, the stall monitor and the CPU
    windows (module docstring); ``compose``: the composed graph (one process; with
    ``intra_process=False`` DDS only between its nodes); ``executor``: the nodes'
    executor (:func:`sma_plant.ros.node_util.make_executor`). Returns (exit code, the report
    of :func:`print_report`)."""
    overrides = {r: dict(v) for r, v in overrides.items()}
    # the plant (or driver) holds its first tick until the probe is matched too
    n_down = len([r for r in sc.graph if r != "plant"])
    overrides.setdefault("plant", {}).setdefault("start_after_subscribers", n_down + 1)
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    workdir.mkdir(parents=True, exist_ok=True)
    emu = None
    if plant == "serial" and not port:
        emu, port = start_emulator(sc, overrides, seconds, workdir, priority)
    probe = Probe("/sma", stages=stages)
    stalls = StallMonitor(priority)
    # the instrument's own load (probe + bring-up monitor), outside the graph figure
    own_cpu = CpuWindow(time.process_time)
    emu_cpu = CpuWindow(lambda: cpu_seconds(emu.pid) or 0.0) if emu is not None else None

    def _first_sample() -> None:
        stalls.start()
        own_cpu.start()
        if emu_cpu is not None:
            emu_cpu.start()

    probe.on_first = _first_sample
    opts = RunOptions(scenario=sc, clock="realtime",
                      controller=controller or sc.controller, duration=float(seconds),
                      plant=plant, port=port, log_dir=workdir, domain_id=dom,
                      overrides=overrides, settle=1.0, priority=priority,
                      progress_every=max(2.0, seconds / 10.0), compose=compose, quiet=quiet,
                      intra_process=intra_process, executor=executor)
    try:
        b = Bringup(opts)
        b.plan()
        code = b.run()
    except BringupError as exc:
        print(f"[bench] error: {exc}", file=sys.stderr)
        code = EXIT_USAGE
        b = None
    finally:
        own_cpu.stop()
        if emu is not None:
            emu_cpu.stop()
            emu.terminate()
            try:
                emu.wait(5)
            except subprocess.TimeoutExpired:
                emu.kill()
                emu.wait()
        stalls.stop()
        fig = probe.figures(warmup)
        probe.close()
    res = b.result if b is not None else {}
    report = {"scenario": sc.name, "plant": plant, "port": port,
              "mode": ("composed" if intra_process else "composed-dds") if compose
              else "processes",
              "scheduling": priority_text(priority),
              "seconds": seconds, "domain_id": dom, "exit_code": code,
              "probe": fig, "machine_stalls": stalls.figures(),
              "plant_log": res.get("plant_log", {}),
              "cpu_percent": {r: e.get("cpu_percent") for r, e in
                              res.get("nodes", {}).items()},
              "graph_cpu_percent": res.get("graph_cpu_percent"),
              "logs": str(workdir / "logs")}
    for name, window in (("board_emulator", emu_cpu), ("bench_probe", own_cpu)):
        pct = window.percent() if window is not None else None
        if pct is not None:
            report["cpu_percent"][name] = pct
    return code, report


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        sc = Scenario.load(ns.scenario)
        overrides = parse_overrides(ns.param)
        overrides.setdefault("reference", {}).setdefault("delay", float(ns.reference_delay))
        dom = domain_id(ns.domain_id)
        priority = parse_priority(ns.priority, "realtime")
        if not ns.seconds > 0:
            raise BringupError("--seconds must be > 0")
    except BringupError as exc:
        print(f"[bench] error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    workdir = Path(ns.log_dir) if ns.log_dir else Path(tempfile.mkdtemp(prefix="sma_bench_"))
    code, report = run_bench(sc, overrides, ns.seconds, priority, dom, workdir,
                             plant=ns.plant, port=ns.port, controller=ns.controller,
                             stages=ns.stages, warmup=ns.warmup, compose=ns.compose)
    print_report(report)
    if ns.json is not None:
        ns.json.write_text(json.dumps(report, indent=2) + "\n")
    return code


def print_report(r: dict[str, Any]) -> None:
    p = r["probe"]
    exe = "plant_node" if r["plant"] == "sim" else \
        f"serial_driver_node on {r['port']}"
    print(f"[bench] {r['scenario']}, plant {r['plant']} ({exe}), {r.get('mode', 'processes')},"
          f" {r['seconds']:g} s real time, scheduling {r.get('scheduling', 'normal')}, "
          f"exit {r['exit_code']}")
    if p.get("samples", 0) < 2:
        print("[bench]   no samples reached the probe")
        return
    print(f"[bench]   tick rate: {p['samples']} samples in {p['window_s']:.2f} s = "
          f"{p['rate_hz']:.3f} Hz (tick numbers: {p['tick_rate_hz']:.3f} Hz)")
    print(f"[bench]   missed ticks: {p['missed_ticks']} = {p['tick_gaps']} never published + "
          f"{p['unanswered']} unanswered + {p['late_answers']} answered after the next sample")
    biased = " (biased low: the probe runs at normal priority, behind the nodes)" \
        if str(r.get("scheduling", "")).startswith("SCHED_FIFO") else ""
    print(f"[bench]   strain-to-voltage latency (probe, n = {p['latency_n']}): "
          f"p50 {p['latency_p50_ms']:.3f} ms, p99 {p['latency_p99_ms']:.3f} ms, "
          f"max {p['latency_max_ms']:.3f} ms{biased}")
    for name, st in p.get("stages", {}).items():
        extra = f", over 5 ms {st['over_period']}" if "over_period" in st else ""
        print(f"[bench]   stage {name:13s} (source stamps, n = {st['n']}): p50 "
              f"{st['p50_ms']:.3f} ms, p99 {st['p99_ms']:.3f} ms, max {st['max_ms']:.3f} ms, "
              f"over 1 ms {st['over_1ms']}{extra}")
    pl = r.get("plant_log", {})
    if "rate_hz" in pl:
        print(f"[bench]   plant's own: rate {pl['rate_hz']:.3f} Hz, late ticks "
              f"{pl['late_ticks']}, missed commands {pl['missed_commands']}, latency p50 "
              f"{pl['latency_p50_ms']:.3f} ms p99 {pl['latency_p99_ms']:.3f} ms")
    ms = r.get("machine_stalls", {})
    if ms.get("wakeups"):
        print(f"[bench]   machine wake-up latency ({ms['wakeups']} wake-ups of a "
              f"{ms['period_ms']:g} ms thread at the nodes' scheduling): later than 5 ms "
              f"{ms['over_5ms']}, 2.5 ms {ms['over_2_5ms']}, 1 ms {ms['over_1ms']}; p99 "
              f"{ms['p99_ms']:.3f} ms, max {ms['max_ms']:.3f} ms")
    cpu = ", ".join(f"{k} {v:.1f}" for k, v in r["cpu_percent"].items() if v is not None)
    graph = r.get("graph_cpu_percent")
    print(f"[bench]   CPU (% of one core): {cpu}"
          + (f"; graph {graph:.1f}" if isinstance(graph, float) else ""))


if __name__ == "__main__":
    raise SystemExit(main())
