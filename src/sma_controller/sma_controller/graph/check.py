"""graph_check: is a lockstep graph run the offline run, bitwise? (benchmark script)

    python -m sma_controller.graph_check SCENARIO [--controller variable|fixed]
        [--duration S] [-p ROLE.NAME=VALUE ...] [--excursion S] [--record DIR] [--bag DIR]

Runs SCENARIO on the node graph in lockstep with ``--record`` (:mod:`.bringup`; or reads
an existing run with ``--bag``), runs the same case with the offline runner
(:func:`offline_traces`), and compares every trace array
(:class:`sma_controller.experiments.loop.TraceRecorder` keys) bitwise (NaN equal to NaN), then the
protocol's metrics computed from both (:mod:`.report`). Prints the lockstep speed factor
(simulated time / wall time of the ticking) and exits 0 when everything is equal, 1
otherwise. The full-length P5 case 3 and P6 runs:

    python -m sma_controller.graph_check p5_case3
    python -m sma_controller.graph_check p6_square --controller fixed
    python -m sma_controller.graph_check p6_square --controller variable
    python -m sma_controller.graph_check p5_case3 --compose     # the composed graph
    python -m sma_controller.graph_check p5_case3 --excursion 25  # + the calibration excursion

A run with the controller's calibration excursion (the bring-up's ``--excursion S``:
V_SAT over the last S s of the reference's delay) is compared with the offline
``run_case`` of ``CaseSpec(excursion=S)``; an excursion of another form has no offline
equivalent (ValueError).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def offline_run(run: Any) -> tuple[dict[str, np.ndarray], Any]:
    """The offline runner's traces of the case a recorded run was made of (same model,
    load, h, seed, estimator initial values, reference, controller and duration), and its
    metrics (protocols_ekf.case_metrics / protocols_control.controller_metrics)."""
    from sma_plant.ros.node_util import memory_from_values

    from sma_controller.graph.report import (
        _model,
        case_spec,
        graph_excursion,
        sample_time,
        trace_ticks,
    )

    protocol = str(run.scenario.get("protocol", ""))
    duration = len(trace_ticks(run)) * sample_time(run)
    exc = graph_excursion(run)
    if exc is not None and (protocol not in ("p3", "p4", "p5")
                            or not case_spec(run, duration).excursion):
        raise ValueError(f"no offline equivalent of the controller's excursion {exc} "
                         f"(start [s], duration [s], voltage [V]) for protocol {protocol!r}: "
                         "the offline runner's is V_SAT over the last S s of the "
                         "reference's delay, P3-P5 (bring-up --excursion S)")
    if protocol in ("p3", "p4", "p5"):
        from sma_controller.experiments.protocols_ekf import case_metrics, run_case

        spec = case_spec(run, duration)
        a = run_case(spec, _model(run), memory=memory_from_values(run.params("plant")),
                     estimator_memory=memory_from_values(run.params("estimator")))
        return a, case_metrics(a, spec.transient)
    if protocol == "p6":
        from sma_controller.experiments import protocols_control as pc

        ref = run.params("reference")
        plant = run.params("plant")
        delay = float(ref.get("delay", pc.DELAY))
        reference = pc.make_reference(str(ref.get("kind", "square")), delay=delay,
                                      step_length=float(ref.get("step_length",
                                                                pc.RANDOM_STEP)),
                                      seed=int(ref.get("seed", 1)))
        res = pc.run_controller(run.controller, reference, float(plant.get("h", 35.0)),
                                duration, _model(run), int(plant.get("noise_seed", 1)),
                                memory=memory_from_values(plant))
        return res["traces"], pc.controller_metrics(res, delay, _model(run))
    raise ValueError(f"no offline equivalent for protocol {protocol!r}")


def compare_traces(graph: dict[str, np.ndarray], offline: dict[str, np.ndarray]
                   ) -> dict[str, Any]:
    """Per key: equal bitwise (NaN == NaN), or the first differing index and values."""
    out: dict[str, Any] = {}
    for key in sorted(set(graph) | set(offline)):
        if key not in graph or key not in offline:
            out[key] = {"equal": False, "why": "missing in " + ("graph" if key not in graph
                                                                 else "offline")}
            continue
        a, b = np.asarray(offline[key]), np.asarray(graph[key])
        if a.shape != b.shape:
            out[key] = {"equal": False, "why": f"shape offline {a.shape} graph {b.shape}"}
            continue
        if a.dtype.kind == "f" or b.dtype.kind == "f":
            a64, b64 = a.astype(float), b.astype(float)
            eq = (a64 == b64) | (np.isnan(a64) & np.isnan(b64))
        else:
            eq = a == b
        if eq.all():
            out[key] = {"equal": True}
        else:
            i = int(np.flatnonzero(~eq)[0])
            out[key] = {"equal": False, "first_index": i, "offline": a[i].item(),
                        "graph": b[i].item(), "n_different": int((~eq).sum())}
    return out


def compare_metrics(graph_doc: Any, offline_doc: Any, path: str = "") -> list[str]:
    """Paths where two JSON-like documents differ (floats compared exactly)."""
    diffs: list[str] = []
    if isinstance(graph_doc, dict) and isinstance(offline_doc, dict):
        for k in sorted(set(graph_doc) | set(offline_doc)):
            if k in ("plots", "figure", "wall_time_s"):
                continue
            if k not in graph_doc or k not in offline_doc:
                diffs.append(f"{path}/{k} missing")
            else:
                diffs += compare_metrics(graph_doc[k], offline_doc[k], f"{path}/{k}")
    elif isinstance(graph_doc, list) and isinstance(offline_doc, list):
        if len(graph_doc) != len(offline_doc):
            diffs.append(f"{path} length {len(graph_doc)} != {len(offline_doc)}")
        for i, (a, b) in enumerate(zip(graph_doc, offline_doc)):
            diffs += compare_metrics(a, b, f"{path}[{i}]")
    elif graph_doc != offline_doc and not (
            isinstance(graph_doc, float) and isinstance(offline_doc, float)
            and np.isnan(graph_doc) and np.isnan(offline_doc)):
        diffs.append(f"{path}: graph {graph_doc!r} offline {offline_doc!r}")
    return diffs


def graph_metrics(run: Any, graph: dict[str, np.ndarray]) -> Any:
    from sma_controller.graph.report import _model, case_spec, replay_steps, sample_time

    protocol = str(run.scenario.get("protocol", ""))
    if protocol in ("p3", "p4", "p5"):
        from sma_controller.experiments.protocols_ekf import case_metrics

        spec = case_spec(run, len(graph["t"]) * sample_time(run))
        return case_metrics(graph, spec.transient)
    from sma_controller.experiments import protocols_control as pc

    delay = float(run.params("reference").get("delay", pc.DELAY))
    return pc.controller_metrics(replay_steps(run, graph), delay, _model(run))


def check(bag: str | Path) -> dict[str, Any]:
    """Compare a recorded lockstep run with its offline equivalent."""
    from sma_controller.experiments.runner import jsonable
    from sma_controller.graph.report import build_traces, read_run

    run = read_run(bag)
    t0 = time.perf_counter()
    graph = build_traces(run)
    offline, offline_m = offline_run(run)
    traces = compare_traces(graph, offline)
    gm = jsonable(graph_metrics(run, graph))
    om = jsonable(offline_m)
    diffs = compare_metrics(gm, om)
    return {"bag": str(run.path), "scenario": run.scenario.get("name"),
            "controller": run.controller, "ticks": int(len(graph["t"])),
            "estimator_replayed": run.estimator_replayed,
            "traces_equal": all(v["equal"] for v in traces.values()),
            "different_traces": {k: v for k, v in traces.items() if not v["equal"]},
            "metrics_equal": not diffs, "metric_differences": diffs[:20],
            "check_wall_s": time.perf_counter() - t0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sma_controller.graph_check",
                                 description="lockstep graph run == offline run, bitwise?")
    ap.add_argument("scenario", nargs="?", default="p5_case3")
    ap.add_argument("--controller", choices=("variable", "fixed"), default=None)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--param", "-p", action="append", default=[])
    ap.add_argument("--excursion", type=float, default=None, metavar="S",
                    help="the bring-up's calibration excursion (P3-P5)")
    ap.add_argument("--record", type=Path, default=None, help="run directory (kept)")
    ap.add_argument("--bag", type=Path, default=None, help="check an existing run")
    ap.add_argument("--domain-id", default="auto")
    ap.add_argument("--priority", default="", help="passed to the bring-up")
    ap.add_argument("--compose", action="store_true",
                    help="the nodes in one process (bring-up --compose)")
    ns = ap.parse_args(argv)
    summary: dict[str, Any] = {}
    if ns.bag is None:
        from sma_controller.graph import bringup

        run_dir = ns.record or Path(tempfile.mkdtemp(prefix="sma_graph_check_")) / "run"
        args = [ns.scenario, "--clock", "lockstep", "--record", str(run_dir),
                "--domain-id", ns.domain_id, "--progress", "10"]
        if ns.controller:
            args += ["--controller", ns.controller]
        if ns.duration is not None:
            args += ["--duration", str(ns.duration)]
        for p in ns.param:
            args += ["-p", p]
        if ns.excursion is not None:
            args += ["--excursion", str(ns.excursion)]
        if ns.priority:
            args += ["--priority", ns.priority]
        if ns.compose:
            args.append("--compose")
        code = bringup.main(args)
        if code != 0:
            print(f"graph_check: the bring-up failed (exit {code})", file=sys.stderr)
            return 1
        summary = json.loads((run_dir / "run.json").read_text())
        bag = run_dir
    else:
        bag = ns.bag
    res = check(bag)
    if summary:
        res["speed_factor"] = summary.get("speed_factor")
        res["sim_s"] = summary.get("sim_s")
    print(json.dumps(res, indent=2))
    print(f"graph_check: {res['scenario']} ({res['controller']}), {res['ticks']} ticks: traces "
          f"{'EQUAL' if res['traces_equal'] else 'DIFFERENT'} bitwise, metrics "
          f"{'EQUAL' if res['metrics_equal'] else 'DIFFERENT'}"
          + (f"; lockstep {res['speed_factor']:.2f}x real time" if res.get("speed_factor")
             else ""))
    return 0 if res["traces_equal"] and res["metrics_equal"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
