"""bench_overhead on a short run: one command runs the offline loop, the lockstep graph as
separate processes and composed, and both in real time, and reports the figures and the
ratios to the offline loop consistently (figures are checked for consistency, never
against a speed: speed targets are the benchmark's business, not a test's)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from sma_controller.graph import bench_overhead


def _synthetic(ratio_composed: float, cpu: float, p99: float) -> dict:
    rt = {"probe": {"samples": 400, "rate_hz": 200.0, "missed_ticks": 1,
                    "latency_p50_ms": 0.7, "latency_p99_ms": p99},
          "plant_log": {"missed_commands": 2, "late_ticks": 0, "latency_p50_ms": 1.0,
                        "latency_p99_ms": 2.5},
          "machine_stalls": {"wakeups": 1000, "period_ms": 1.0, "over_5ms": 1,
                             "over_2_5ms": 2, "over_1ms": 3, "p99_ms": 0.5, "max_ms": 6.0},
          "graph_cpu_percent": cpu, "exit_code": 0}
    return {"scenario": "p6_square", "controller": "variable", "scheduling": "normal",
            "cores": 2, "load_before": 1.0,
            "offline": {"ticks": 2000, "sim_s": 10.0, "wall_s": 0.5, "speed_factor": 20.0,
                        "us_per_tick": 250.0},
            "lockstep": {"processes": {"speed_factor": 2.0, "ratio": 0.1,
                                       "graph_cpu_percent": 90.0},
                         "composed": {"speed_factor": 20.0 * ratio_composed,
                                      "ratio": ratio_composed, "graph_cpu_percent": 60.0}},
            "realtime": {"processes": rt, "composed": rt}}


def test_summary_says_which_targets_are_met():
    lines = bench_overhead.summary_lines(_synthetic(0.4, 30.0, 1.5))
    text = "\n".join(lines)
    assert "20.00x real time (250 us per tick)" in text
    assert "lockstep processes: 2.00x real time = 0.100x the offline loop (target >= 0.15: " \
           "NOT met)" in text
    assert "lockstep composed : 8.00x real time = 0.400x the offline loop (target >= 0.35: " \
           "met)" in text
    assert "CPU < 35 % met, latency p99 < 2 ms met" in text
    assert "later than 5 ms 1, 2.5 ms 2, 1 ms 3" in text
    lines = bench_overhead.summary_lines(_synthetic(0.2, 50.0, 3.0))
    assert "CPU < 35 % NOT met, latency p99 < 2 ms NOT met" in "\n".join(lines)
    assert "(target >= 0.35: NOT met)" in "\n".join(lines)


@pytest.mark.timeout(300)
def test_one_short_run_reports_every_mode(tmp_path):
    # 80 s in lockstep: the composed graph (about 20x real time since its intra-process
    # delivery) runs it in about 4 s of wall time, long enough for the plant's 1 Hz
    # diagnostics to start the CPU window (20 s ended in 1 s, before the first report,
    # leaving the CPU figure undefined)
    out = tmp_path / "overhead.json"
    proc = subprocess.run(
        [sys.executable, "-m", "sma_controller.bench_overhead", "--lockstep-seconds", "80",
         "--realtime-seconds", "3", "--reference-delay", "1", "--json", str(out),
         "--log-dir", str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=280, env=dict(os.environ), check=False)
    sys.stdout.write(proc.stdout[-4000:])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    r = json.loads(out.read_text())
    off = r["offline"]
    assert off["ticks"] == 16000 and off["speed_factor"] > 0
    assert math.isclose(off["speed_factor"], off["sim_s"] / off["wall_s"])
    for mode in ("processes", "composed"):
        ls = r["lockstep"][mode]
        assert ls["exit_code"] == 0 and ls["sim_s"] == pytest.approx(80.0)
        assert math.isclose(ls["ratio"], ls["speed_factor"] / off["speed_factor"])
        assert ls["graph_cpu_percent"] > 0
        rt = r["realtime"][mode]
        assert rt["mode"] == mode and rt["exit_code"] == 0
        assert rt["probe"]["samples"] > 100  # about 2 s at 200 Hz after the warm-up
        assert rt["probe"]["latency_p50_ms"] <= rt["probe"]["latency_p99_ms"]
        assert rt["machine_stalls"]["wakeups"] > 0
        assert rt["graph_cpu_percent"] > 0
    assert set(r["lockstep"]["composed"]["cpu_percent"]) == {"graph"}
    assert {"plant", "estimator", "controller"} <= set(r["lockstep"]["processes"]["cpu_percent"])
    # the printed summary carries the same figures
    text = proc.stdout
    for line in bench_overhead.summary_lines(r):
        assert f"[overhead] {line}" in text


def test_floor_is_set_against_the_budget_of_the_processes():
    """The floor's time per tick (5 ms / speed) against the time the processes' target
    allows (the offline loop's 250 us / 0.15 = 1.667 ms), both ways."""
    r = _synthetic(0.4, 30.0, 1.5)
    r["lockstep"]["floor"] = {"speed_factor": 4.0, "ratio": 0.2, "graph_cpu_percent": 80.0}
    text = "\n".join(bench_overhead.summary_lines(r))
    assert "lockstep processes: 2.00x real time = 0.100x the offline loop (target >= 0.15: " \
           "NOT met); 2.500 ms per tick" in text
    assert "floor: the middleware alone costs 1.250 ms per tick = 0.200x the offline loop; " \
           "the processes target (>= 0.15x) allows 1.667 ms per tick: floor and science " \
           "(0.250 ms) leave 0.167 ms per tick for the nodes' own code" in text
    assert "  processes: 2.500 ms per tick, 1.250 ms above the floor" in text
    # a variant's floor is set against the processes of the same variant
    r["lockstep"]["floor [pin0]"] = dict(r["lockstep"]["floor"])
    r["lockstep"]["processes [pin0]"] = {"speed_factor": 2.5, "ratio": 0.125,
                                         "graph_cpu_percent": 90.0}
    text = "\n".join(bench_overhead.summary_lines(r))
    assert "floor [pin0]: the middleware alone costs 1.250 ms per tick" in text
    assert "  processes [pin0]: 2.000 ms per tick, 0.750 ms above the floor" in text
    r["lockstep"]["floor"].update(speed_factor=3.5, ratio=0.175)  # 1.429 ms
    text = "\n".join(bench_overhead.summary_lines(r))
    assert "allows 1.667 ms per tick: with the science itself (0.250 ms, serial on the " \
           "chain) 1.679 ms = 1.01x the budget: the target is NOT reachable" in text
    r["lockstep"]["floor"].update(speed_factor=2.0, ratio=0.1)
    text = "\n".join(bench_overhead.summary_lines(r))
    assert "floor: the middleware alone costs 2.500 ms per tick = 0.100x the offline loop; " \
           "the processes target (>= 0.15x) allows 1.667 ms per tick: the floor alone is " \
           "1.50x the budget: the target is NOT reachable" in text


def test_floor_plan(tmp_path):
    """RunOptions(floor=True): every role's process is ``python -m
    sma_controller.graph.floor ROLE`` with the role's params file and namespace (CPU
    affinity from RunOptions.cpus); not composed, recorded or in real time."""
    from sma_controller.graph.bringup import Bringup, BringupError, RunOptions, Scenario

    sc = Scenario.load("p6_square")
    opts = dict(scenario=sc, clock="lockstep", controller="variable", duration=1.0,
                log_dir=tmp_path / "run", floor=True)
    children = Bringup(RunOptions(**opts)).plan()
    assert {c.role for c in children} == {"plant", "estimator", "zone_selector",
                                          "controller", "reference"}
    for c in children:
        assert c.command("/sma") == [sys.executable, "-m", "sma_controller.graph.floor",
                                     c.role, "--ros-args", "--params-file",
                                     str(c.params_file), "-r", "__ns:=/sma"]
    for bad in ({"compose": True}, {"clock": "realtime"}, {"record": tmp_path / "rec"}):
        with pytest.raises(BringupError, match="floor"):
            Bringup(RunOptions(**{**opts, **bad})).plan()


@pytest.mark.timeout(200)
def test_floor_mode_runs_the_handshake(tmp_path):
    """--modes floor: the five processes without science tick 600 lockstep handshakes
    (the plant stops at 3 s only if every voltage_cmd(k) came back) and the figures are
    finite and consistent with the offline loop's."""
    out = tmp_path / "floor.json"
    proc = subprocess.run(
        [sys.executable, "-m", "sma_controller.bench_overhead", "--modes", "floor",
         "--lockstep-seconds", "3", "--realtime-seconds", "0", "--reference-delay", "1",
         "--json", str(out), "--log-dir", str(tmp_path / "logs")],
        capture_output=True, text=True, timeout=180, env=dict(os.environ), check=False)
    sys.stdout.write(proc.stdout[-3000:])
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    r = json.loads(out.read_text())
    ls = r["lockstep"]["floor"]
    assert ls["exit_code"] == 0 and ls["sim_s"] == pytest.approx(3.0)
    assert math.isfinite(ls["speed_factor"]) and ls["speed_factor"] > 0
    assert math.isclose(ls["ratio"], ls["speed_factor"] / r["offline"]["speed_factor"])
    assert r["realtime"] == {}
    # every role ran as the floor's node, none of the real executables
    assert {"plant", "estimator", "zone_selector", "controller", "reference"} == set(
        ls["cpu_percent"])
    logs = tmp_path / "logs" / "lockstep_floor_events" / "logs"
    for role in ls["cpu_percent"]:
        assert f"floor {role}: the topics and handshake of" in (logs / f"{role}.log").read_text()
    text = proc.stdout
    assert f"the middleware alone costs {5.0 / ls['speed_factor']:.3f} ms per tick" in text
    for line in bench_overhead.summary_lines(r):
        assert f"[overhead] {line}" in text


def test_variant_settings():
    assert bench_overhead.parse_variant("pin0:cpus=0") == ("pin0", {}, (0,))
    assert bench_overhead.parse_variant("d:common.qos_depth=100; cpus=0,1") == (
        "d", {"common": {"qos_depth": 100}}, (0, 1))
    for bad in ("nolabel", ":cpus=0", "x:", "x:cpus=a"):
        with pytest.raises(bench_overhead.BringupError):
            bench_overhead.parse_variant(bad)
    assert bench_overhead.main(["--variant", "x:"]) == 2


def test_executor_choices_and_keys():
    """--executor: the bring-up's choices are the nodes' (node_util.make_executor); a run
    with several executors reports one lockstep line per mode and executor."""
    from sma_controller.graph.bringup import EXECUTORS
    from sma_plant.ros.node_util import EXECUTORS as NODE_EXECUTORS

    assert EXECUTORS == NODE_EXECUTORS
    r = _synthetic(0.4, 30.0, 1.5)
    r["lockstep"] = {"processes (events)": {"speed_factor": 2.0, "ratio": 0.1,
                                            "graph_cpu_percent": 90.0},
                     "processes (lean)": {"speed_factor": 3.2, "ratio": 0.16,
                                          "graph_cpu_percent": 80.0}}
    text = "\n".join(bench_overhead.summary_lines(r))
    assert "lockstep processes (events): 2.00x real time = 0.100x the offline loop " \
           "(target >= 0.15: NOT met)" in text
    assert "lockstep processes (lean): 3.20x real time = 0.160x the offline loop " \
           "(target >= 0.15: met)" in text
    assert bench_overhead.main(["--executor", "nope"]) == 2
