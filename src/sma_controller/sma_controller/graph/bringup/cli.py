"""``python -m sma_controller.bringup``: the command line. (Part of the
``sma_controller.graph.bringup`` package.)
"""

from __future__ import annotations

import argparse
import os
import random
import sys
from pathlib import Path

from sma_controller.graph.bringup.scenario import (
    BringupError,
    DEFAULT_NAMESPACE,
    DEFAULT_SCENARIO,
    EXIT_OK,
    EXIT_USAGE,
    OPTIONAL_ROLES,
    PLANTS,
    ROLES,
    Scenario,
    excursion_overrides,
    parse_overrides,
    scenario_names,
)
from sma_controller.graph.bringup.processes import (
    AUTO_RT_PRIORITY,
    EXECUTORS,
    Bringup,
    RunOptions,
    parse_priority,
)

# -------------------------------------------------------------------------------------
# Command line


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sma_controller.bringup",
        description="Start the SMA node graph (plant, estimator, zone selector, controller, "
                    "reference) for one scenario as separate processes.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="installed scenarios: " + (", ".join(scenario_names()) or "(none found)"))
    ap.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                    help=f"scenario name or YAML file (default {DEFAULT_SCENARIO})")
    ap.add_argument("--clock", choices=("lockstep", "realtime"), default=None,
                    help="lockstep (deterministic, as fast as the graph) or realtime "
                         "(200 Hz wall clock); default: the scenario's")
    ap.add_argument("--controller", choices=("variable", "fixed"), default=None,
                    help="variable (zone-scheduled) or fixed PID; default: the scenario's")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time [s] after which the plant stops (default: the "
                         "scenario's; 0 = until Ctrl-C)")
    ap.add_argument("--excursion", type=float, default=0.0, metavar="S",
                    help="the calibration excursion (README 'Calibrating a wire from a "
                         "recorded bag'): after the reference's delay R (the rest), the "
                         "controller's excursion.voltage (1 V) open loop over [R, R + S), "
                         "the reference starts at R + S; without --duration the scenario's "
                         "duration grows by S (default 0: none)")
    ap.add_argument("--record", type=Path, default=None, metavar="DIR",
                    help="run directory: DIR/bag (rosbag2, MCAP), DIR/logs, DIR/params, "
                         "DIR/run.json")
    ap.add_argument("--plant", choices=tuple(PLANTS), default="sim",
                    help="sim: plant_node; serial: the hardware driver (with --port)")
    ap.add_argument("--port", default="", help="serial device of --plant serial")
    ap.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of the graph")
    ap.add_argument("--domain-id", default=None,
                    help="ROS_DOMAIN_ID of the run: a number 0..101 or 'auto' (random "
                         "1..100); default: $ROS_DOMAIN_ID or 0")
    ap.add_argument("--param", "-p", action="append", default=[], metavar="ROLE.NAME=VALUE",
                    help="override a node parameter, e.g. -p estimator.h0=20.0 "
                         "(roles: " + ", ".join((*ROLES, *OPTIONAL_ROLES, "common")) + ")")
    ap.add_argument("--log-dir", type=Path, default=None,
                    help="logs and params files without --record (default: a temp dir)")
    ap.add_argument("--record-clock", action="store_true", help="also record /clock")
    ap.add_argument("--stop-timeout", type=float, default=5.0,
                    help="seconds between SIGINT and SIGTERM when stopping (default 5)")
    ap.add_argument("--stall-timeout", type=float, default=30.0,
                    help="fail when the plant's tick does not move for this long [s]")
    ap.add_argument("--progress", type=float, default=2.0, metavar="S",
                    help="progress line every S seconds (default 2)")
    ap.add_argument("--settle", type=float, default=None, metavar="S",
                    help="wait S seconds after the graph is up before the plant starts "
                         "(default 1 in real time, 0 in lockstep)")
    ap.add_argument("--priority", default="auto", metavar="auto|normal|nice:N|rt:N",
                    help="scheduling of the nodes: auto (default: in real time SCHED_FIFO "
                         f"{AUTO_RT_PRIORITY} where permitted, else normal), normal, nice:N "
                         "(-20..19) or rt:N (SCHED_FIFO priority 1..99, needs CAP_SYS_NICE "
                         "or an rtprio limit)")
    ap.add_argument("--compose", action="store_true",
                    help="run the nodes in one process with one executor (composed_graph), "
                         "as a component container does: same names, parameters, topics "
                         "and QoS")
    ap.add_argument("--executor", choices=EXECUTORS, default="events",
                    help="the executor of every node (its 'executor' parameter; --compose: "
                         "of the one process): events (rclpy's EventsExecutor, default), "
                         "single or lean (sma_plant.ros.lean_executor)")
    ap.add_argument("--no-intra-process", dest="intra_process", action="store_false",
                    help="--compose: DDS only between the nodes of the one process (default: "
                         "intra-process delivery, composed_graph's docstring)")
    ap.add_argument("--dry-run", action="store_true",
                    help="resolve executables, write the params files, print the commands")
    ap.add_argument("--quiet", action="store_true", help="no progress and summary")
    return ap


def domain_id(value: str | None) -> int:
    if value is None:
        value = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
    if value == "auto":
        current = os.environ.get("ROS_DOMAIN_ID")
        choices = [d for d in range(1, 101) if str(d) != current]
        return random.SystemRandom().choice(choices)
    try:
        d = int(value)
    except ValueError:
        raise BringupError(f"--domain-id {value!r}: a number or 'auto'") from None
    if not 0 <= d <= 232:
        raise BringupError(f"--domain-id {d}: out of range")
    return d


def options_from_args(ns: argparse.Namespace) -> RunOptions:
    sc = Scenario.load(ns.scenario)
    overrides = parse_overrides(ns.param)
    excursion = excursion_overrides(sc, ns.excursion, overrides)
    for role, values in excursion.items():
        overrides.setdefault(role, {}).update(values)
    duration = sc.duration if ns.duration is None else float(ns.duration)
    if ns.duration is None and excursion and duration > 0.0:
        duration += float(ns.excursion)  # everything after the rest moves by S
    if not duration >= 0.0:
        raise BringupError("--duration must be >= 0 s")
    # a board has a wall clock only: --plant serial runs in real time unless told otherwise
    # (and an explicit --clock lockstep is refused by Bringup.plan with the reason)
    clock = ns.clock or ("realtime" if ns.plant == "serial" else sc.clock)
    return RunOptions(
        scenario=sc, clock=clock, controller=ns.controller or sc.controller,
        duration=duration, plant=ns.plant, port=ns.port, record=ns.record,
        log_dir=ns.log_dir, namespace="/" + ns.namespace.strip("/"),
        domain_id=domain_id(ns.domain_id), overrides=overrides,
        stop_timeout=ns.stop_timeout, stall_timeout=ns.stall_timeout,
        record_clock=ns.record_clock, progress_every=ns.progress, quiet=ns.quiet,
        settle=(ns.settle if ns.settle is not None
                else 1.0 if clock == "realtime" else 0.0),
        priority=parse_priority(ns.priority, clock), compose=ns.compose,
        executor=ns.executor, intra_process=ns.intra_process)


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        opts = options_from_args(ns)
        b = Bringup(opts)
        children = b.plan()
    except BringupError as exc:
        print(f"[bringup] error: {exc}", file=sys.stderr, flush=True)
        return EXIT_USAGE
    if ns.dry_run:
        for c in children:
            print(f"{c.role}: ROS_DOMAIN_ID={opts.domain_id} "
                  + " ".join(c.command(opts.namespace)))
        return EXIT_OK
    return b.run()


if __name__ == "__main__":
    raise SystemExit(main())
