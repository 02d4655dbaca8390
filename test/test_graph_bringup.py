"""The bring-up as a process supervisor: generated params files, Ctrl-C, a node that
dies, a short real-time run (the figures exist; their values are the benchmark's), and the
scenario files.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sma_controller.graph import bringup
from sma_controller.graph.bringup import Scenario, node_parameters, scenario_names


def _params(path: Path) -> dict:
    doc = yaml.safe_load(path.read_text())
    return doc["/**"]["ros__parameters"]


def _start(ros2run, *args: str) -> subprocess.Popen:
    exe = ros2run.resolve("sma_controller", "bringup")
    return subprocess.Popen([exe, *args, "--domain-id", "auto", "--progress", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ))


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _wait_for_sim_time(proc: subprocess.Popen, seconds: float, timeout: float) -> None:
    """Read the progress lines ('sim  t / d s ...') until the simulated time passes
    ``seconds``."""
    lines: list[str] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"\bsim\s+([\d.]+)", line)
        if m and float(m.group(1)) >= seconds:
            return
    raise AssertionError(f"the plant did not reach {seconds} s: {''.join(lines)[-2000:]}")


def test_scenarios_load_and_map_to_node_parameters():
    names = scenario_names()
    assert {"p1_cycle", "p2_coating", "p3_h15", "p4_h5", "p5_case3", "p6_square",
            "p6_random", "example_user"} <= set(names)
    for name in names:
        sc = Scenario.load(name)
        assert sc.duration > 0 and "plant" in sc.graph
        for role in sc.graph:
            node_parameters(sc, role, "lockstep", "fixed", 10.0)
    sc = Scenario.load("p5_case3")
    ekf = node_parameters(sc, "estimator", "lockstep", "fixed", 30.0)
    assert ekf["sigma0"] == 180.0 and ekf["h0"] == 5.0 and ekf["use_sim_time"] is True
    plant = node_parameters(sc, "plant", "lockstep", "fixed", 30.0)
    assert plant["use_sim_time"] is False and plant["duration"] == 30.0
    assert plant["clock"] == "lockstep" and plant["sample_time"] == 0.005
    rt = node_parameters(sc, "controller", "realtime", "variable", 0.0,
                         {"controller": {"kp": -150.0}})
    assert rt["use_sim_time"] is False and rt["controller"] == "variable"
    assert rt["kp"] == -150.0
    with pytest.raises(bringup.BringupError, match="unknown sections"):
        Scenario.from_text("scenario: {name: x}\nplnt: {h: 1.0}\n")
    with pytest.raises(bringup.BringupError, match="ROLE.NAME=VALUE"):
        bringup.parse_overrides(["h=5"])
    assert bringup.load_yaml("a: 5e-8")["a"] == 5e-8  # a float, as ROS reads it


def test_dry_run_writes_params_files(tmp_path, capsys):
    code = bringup.main(["p6_square", "--dry-run", "--controller", "fixed", "--clock",
                         "lockstep", "--duration", "12.5", "--record", str(tmp_path / "run"),
                         "--namespace", "/rig2", "-p", "estimator.h0=30.0"])
    assert code == 0
    out = capsys.readouterr().out
    params = tmp_path / "run" / "params"
    assert "-r __ns:=/rig2" in out
    plant = _params(params / "plant.yaml")
    assert plant["use_sim_time"] is False and plant["duration"] == 12.5
    assert plant["start_after_subscribers"] == 5  # 4 downstream nodes + the recorder
    assert plant["start_after_state_subscribers"] == 1
    for role in ("estimator", "zone_selector", "controller", "reference", "recorder"):
        assert _params(params / f"{role}.yaml")["use_sim_time"] is True, role
    assert _params(params / "estimator.yaml")["h0"] == 30.0
    assert _params(params / "controller.yaml")["controller"] == "fixed"
    assert _params(params / "controller.yaml")["variable"]["a_kp"] == -5000.0  # nested
    assert _params(params / "recorder.yaml")["output"] == str(tmp_path / "run" / "bag")
    stored = yaml.safe_load((params / "scenario.yaml").read_text())
    assert stored["run"]["nodes"]["estimator"]["h0"] == 30.0
    code = bringup.main(["p6_square", "--dry-run", "--clock", "realtime", "--log-dir",
                         str(tmp_path / "rt")])
    assert code == 0
    for role in ("plant", "estimator", "zone_selector", "controller", "reference"):
        assert _params(tmp_path / "rt" / "params" / f"{role}.yaml")["use_sim_time"] is False
    assert bringup.main(["p6_square", "--plant", "serial", "--clock", "realtime",
                         "--dry-run"]) == 2  # needs --port


@pytest.mark.timeout(90)
def test_ctrl_c_stops_every_node_cleanly_and_closes_the_bag(ros2run, tmp_path):
    run_dir = tmp_path / "run"
    proc = _start(ros2run, "p5_case3", "--duration", "0", "--record", str(run_dir))
    try:
        _wait_for_sim_time(proc, 1.0, 60.0)
        nodes = _children(proc.pid)
        assert len(nodes) == 6  # recorder + 4 downstream + plant
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err[-2000:]
    assert not any(_alive(pid) for pid in nodes)
    summary = json.loads((run_dir / "run.json").read_text())
    for role, node in summary["nodes"].items():
        assert node["exit_code"] == 0 and node["signals"] == ["SIGINT"], (role, node)
    from sma_controller.graph.report import read_run

    run = read_run(run_dir)
    ticks = sorted(run.messages["strain"])
    assert len(ticks) > 100 and ticks == list(range(len(ticks)))


@pytest.mark.timeout(60)
def test_a_node_that_refuses_to_start_is_named(ros2run):
    proc = _start(ros2run, "p5_case3", "--duration", "5", "-p", "estimator.h0=-1.0")
    out, err = proc.communicate(timeout=50)
    assert proc.returncode == 1
    assert "node estimator (sma_ekf/ekf_node" in err and "exited with code 2" in err, err
    assert "h0" in err  # the end of its log: the reason


@pytest.mark.timeout(90)
def test_a_node_that_dies_while_running_is_named(ros2run, tmp_path):
    proc = _start(ros2run, "p5_case3", "--duration", "0", "--log-dir", str(tmp_path))
    try:
        _wait_for_sim_time(proc, 0.5, 60.0)
        params = {pid: Path(f"/proc/{pid}/cmdline").read_bytes() for pid in
                  _children(proc.pid)}
        victim = next(pid for pid, cmd in params.items() if b"controller_node" in cmd)
        others = [pid for pid in params if pid != victim]
        os.kill(victim, signal.SIGKILL)
        out, err = proc.communicate(timeout=40)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1
    assert "node controller (sma_controller/controller_node" in err
    assert "killed by SIGKILL" in err
    assert not any(_alive(pid) for pid in others), "the other nodes were stopped"


@pytest.mark.timeout(90)
def test_realtime_run_reports_its_figures(ros2run, tmp_path):
    """5 s in real time: the plant's rate, misses and latency and the CPU per node are
    printed and stored (their targets are measured by the benchmark, not asserted)."""
    run_dir = tmp_path / "run"
    proc = _start(ros2run, "p6_square", "--clock", "realtime", "--duration", "5",
                  "--record", str(run_dir), "-p", "reference.delay=1.0")
    out, err = proc.communicate(timeout=80)
    sys.stdout.write(out)
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads((run_dir / "run.json").read_text())
    pl = summary["plant_log"]
    assert {"rate_hz", "missed_commands", "latency_p50_ms", "latency_p99_ms"} <= set(pl)
    assert 150.0 < pl["rate_hz"] < 250.0  # loose: the benchmark measures it precisely
    assert "plant: rate" in out and "latency" in out and "CPU over" in out
    for role in ("plant", "estimator", "zone_selector", "controller", "reference"):
        assert summary["nodes"][role]["cpu_percent"] >= 0.0
    from sma_controller.graph.report import read_run

    run = read_run(run_dir)
    ticks = sorted(run.messages["strain"])
    assert ticks == list(range(ticks[0], ticks[-1] + 1)), "no strain sample lost"
    assert len(ticks) == 1000
