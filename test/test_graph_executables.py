"""Every console script of every package, resolved as `ros2 run <pkg> <exe>` does (ament
index prefix + lib/<pkg>/<exe>, conftest.ros2run) and started as a process:

- a node runs until SIGINT and then exits 0 (spin()'s clean shutdown);
- the same node with an invalid parameter (``executor:=bogus``) refuses to start: exit 2
  and the reason on its output;
- the recorder needs ``output`` (without it: exit 2); with it, SIGINT closes a readable bag;
- the bring-up executable answers --help, refuses a bad option (exit 2) and plans a
  scenario with --dry-run.

All nodes of one check run at once (each in its own namespace of one private domain) so
that the Python start-up of the nodes overlaps.
"""

from __future__ import annotations

import importlib.metadata
import os
import random
import signal
import subprocess
import time
from pathlib import Path

import pytest

PACKAGES = ("sma_plant", "sma_ekf", "sma_controller")
# command-line tools, checked separately (composed_graph needs the nodes' params files:
# test_graph_composed.py, test_graph_lockstep.py)
NOT_NODES = {"bringup", "composed_graph"}


def _declared() -> list[tuple[str, str]]:
    out = []
    for pkg in PACKAGES:
        dist = importlib.metadata.distribution(pkg)
        out += [(pkg, e.name) for e in dist.entry_points if e.group == "console_scripts"]
    return sorted(out)


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _extra_args(exe: str, tmp: Path) -> list[str]:
    """Parameters a node needs to run at all."""
    if exe == "recorder_node":
        return ["-p", f"output:={tmp / 'bag'}"]
    return []


def test_every_declared_console_script_is_an_installed_executable(ros2run):
    declared = _declared()
    assert {exe for _, exe in declared} >= {"plant_node", "ekf_node", "zone_selector_node",
                                            "controller_node", "reference_node",
                                            "recorder_node", "open_loop_node", "bringup"}
    for pkg, exe in declared:
        path = Path(ros2run.resolve(pkg, exe))
        assert path.parent.name == pkg and path.parent.parent.name == "lib"
        assert os.access(path, os.X_OK)


@pytest.mark.timeout(90)
def test_nodes_run_until_sigint_and_exit_0(ros2run, tmp_path):
    env = _env()
    procs = {}
    for i, (pkg, exe) in enumerate(_declared()):
        if exe in NOT_NODES:
            continue
        work = tmp_path / exe
        work.mkdir()
        cmd = [ros2run.resolve(pkg, exe), "--ros-args", "-r", f"__ns:=/exe_check_{i}",
               *_extra_args(exe, work)]
        log = open(work / "log.txt", "wb")  # noqa: SIM115 - closed below
        procs[exe] = (subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL), log, work)
    try:
        # up and spinning: each logs its start line; give slow starts time
        deadline = time.monotonic() + 40.0
        for proc, _log, work in procs.values():
            while time.monotonic() < deadline and proc.poll() is None and \
                    not (work / "log.txt").read_text(errors="replace").strip():
                time.sleep(0.1)
        time.sleep(1.0)
        for exe, (proc, _log, work) in procs.items():
            assert proc.poll() is None, (
                f"{exe} exited early with {proc.returncode}: "
                + (work / "log.txt").read_text(errors="replace")[-2000:])
        for proc, _log, _work in procs.values():
            proc.send_signal(signal.SIGINT)
        for exe, (proc, _log, work) in procs.items():
            rc = proc.wait(timeout=20)
            assert rc == 0, f"{exe} exited with {rc} after SIGINT: " + \
                (work / "log.txt").read_text(errors="replace")[-2000:]
    finally:
        for proc, log, _work in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            log.close()
    # the recorder closed a readable bag on SIGINT
    bag = tmp_path / "recorder_node" / "bag"
    assert (bag / "metadata.yaml").is_file()
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        topics = {c.topic for c in reader.connections}
    ns = next(t for t in topics if t.endswith("/strain")).rsplit("/", 1)[0]
    assert ns.startswith("/exe_check_"), "the recorder follows its namespace remap"
    assert topics >= {f"{ns}/strain", f"{ns}/estimate", f"{ns}/plant/state", "/diagnostics"}


@pytest.mark.timeout(90)
def test_nodes_refuse_an_invalid_parameter_with_exit_2(ros2run, tmp_path):
    env = _env()
    procs = {}
    for pkg, exe in _declared():
        if exe in NOT_NODES:
            continue
        cmd = [ros2run.resolve(pkg, exe), "--ros-args", "-p", "executor:=bogus",
               *_extra_args(exe, tmp_path / exe)]
        procs[exe] = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                      stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    for exe, proc in procs.items():
        out, _ = proc.communicate(timeout=60)
        text = out.decode(errors="replace")
        assert proc.returncode == 2, f"{exe}: exit {proc.returncode}: {text[-1500:]}"
        assert "executor" in text, f"{exe} does not say why: {text[-1500:]}"
    # the recorder without its output directory
    proc = subprocess.run([ros2run.resolve("sma_controller", "recorder_node")], env=env,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "output" in proc.stdout + proc.stderr


def test_bringup_executable_cli(ros2run, tmp_path):
    exe = ros2run.resolve("sma_controller", "bringup")
    env = _env()
    run = subprocess.run([exe, "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "--clock" in run.stdout and "p5_case3" in run.stdout
    run = subprocess.run([exe, "p5_case3", "--clock", "sometimes"], env=env,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    run = subprocess.run([exe, "no_such_scenario"], env=env, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "unknown scenario" in run.stderr
    run = subprocess.run([exe, "p5_case3", "--dry-run", "--log-dir", str(tmp_path)], env=env,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    for pkg, name in (("sma_plant", "plant_node"), ("sma_ekf", "ekf_node"),
                      ("sma_controller", "controller_node")):
        assert ros2run.resolve(pkg, name) in run.stdout
