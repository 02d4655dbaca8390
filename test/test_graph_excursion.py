"""The calibration excursion on the node graph (issue 14): the bring-up's ``--excursion S``
(controller_node's ``excursion.*`` over [R, R + S) after the reference's delay R, the
reference starting at R + S), in lockstep, recorded, equal bitwise to the offline runner
with ``CaseSpec(excursion=S)`` (``ClosedLoop(rest_voltage=...)``), and calibrated from the
bag (``python -m sma_controller.calibrate``).

A shortened P5 case 3: a 5 s rest, 15 s at V_SAT (the simulated wire at h = 15 reaches
full austenite, xi = 0, after about 12 s of it), 25 s of the fixed PID (45 s simulated);
the full length is ``python -m sma_controller.graph_check p5_case3 --excursion 25``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from sma_controller.graph import bringup
from sma_controller.graph.check import check
from sma_controller.graph.report import build_traces, offline_excursion, read_run

REST, EXCURSION, DURATION = 5.0, 15.0, 45.0  # [s]
DT = 0.005


# ---- the option (no nodes started) ---------------------------------------------------
def _options(*args: str):
    return bringup.options_from_args(bringup.build_parser().parse_args(list(args)))


def test_excursion_option_sets_the_controller_and_the_reference(tmp_path):
    sc = bringup.Scenario.load("p5_case3")
    assert sc.sections["reference"]["delay"] == 120.0 and sc.duration == 600.0
    o = _options("p5_case3", "--excursion", "25")
    assert o.overrides["controller"] == {"excursion.start": 120.0, "excursion.duration": 25.0}
    assert o.overrides["reference"] == {"delay": 145.0}
    assert o.duration == 625.0  # the scenario's duration moves by S
    o = _options("p5_case3", "--excursion", "15", "-p", "reference.delay=5.0", "--duration",
                 "45", "--log-dir", str(tmp_path))
    assert o.overrides["controller"] == {"excursion.start": 5.0, "excursion.duration": 15.0}
    assert o.overrides["reference"] == {"delay": 20.0} and o.duration == 45.0  # as given
    b = bringup.Bringup(o)  # the params files the nodes get
    b.plan()
    ctrl = yaml.safe_load((b.params_dir / "controller.yaml").read_text())
    ref = yaml.safe_load((b.params_dir / "reference.yaml").read_text())
    assert ctrl["/**"]["ros__parameters"]["excursion"] == {"start": 5.0, "duration": 15.0}
    assert ref["/**"]["ros__parameters"]["delay"] == 20.0
    assert _options("p5_case3").overrides == {}  # default: none
    for args, match in ((["p5_case3", "--excursion", "-1"], "between 0"),
                        (["p5_case3", "--excursion", "nan"], "between 0"),
                        (["p5_case3", "--excursion", "10", "-p",
                          "controller.excursion.duration=3.0"], "one or the other"),
                        (["p3_h15", "--excursion", "10"], "controller and the reference")):
        with pytest.raises(bringup.BringupError, match=match):
            _options(*args)


def test_offline_form_of_an_excursion():
    """CaseSpec.excursion from a run's parameters: S for V_SAT over the last S s of the
    delay, else None (graph_check refuses it), 0 without one."""
    def run(**ctrl):
        nodes = {"controller": ctrl, "plant": {}, "reference": {"delay": 20.0}}
        return SimpleNamespace(params=lambda role: dict(nodes.get(role, {})))
    exc = {"excursion.start": 5.0, "excursion.duration": 15.0}
    assert offline_excursion(run(**exc), 20.0) == 15.0
    assert offline_excursion(run(), 20.0) == 0.0
    assert offline_excursion(run(**exc, **{"excursion.voltage": 0.0}), 20.0) == 0.0
    assert offline_excursion(run(**exc, **{"excursion.voltage": 0.8}), 20.0) is None
    assert offline_excursion(run(**{**exc, "excursion.start": 4.0}), 20.0) is None


# ---- the graph -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def excursion_run(ros2run, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("p5e") / "run"
    exe = ros2run.resolve("sma_controller", "bringup")
    cmd = [exe, "p5_case3", "--duration", str(DURATION), "-p", f"reference.delay={REST}",
           "--excursion", str(EXCURSION), "--record", str(run_dir), "--domain-id", "auto",
           "--progress", "10"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=150,
                          env=dict(os.environ), check=False)
    sys.stdout.write(proc.stdout)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return run_dir


@pytest.mark.timeout(200)
def test_excursion_graph_equals_offline_bitwise(excursion_run):
    res = check(excursion_run)
    assert res["estimator_replayed"], "the recorded estimates are the filter's, bitwise"
    assert res["traces_equal"], json.dumps(res["different_traces"], indent=1)[:3000]
    assert res["metrics_equal"], res["metric_differences"]
    a = build_traces(read_run(excursion_run), replay=False)  # the bag's messages as traces
    k = np.arange(len(a["t"]))
    first, end = int(round(REST / DT)), int(round((REST + EXCURSION) / DT))
    assert len(k) == int(round(DURATION / DT))
    # V_SAT exactly on the excursion's ticks, 0 V before, the reference inactive until
    # its end and the controller after it
    assert np.all(a["voltage"][first:end] == 1.0) and np.all(a["voltage"][:first] == 0.0)
    assert not a["reference_active"][:end].any() and a["reference_active"][end:].all()
    # it ends in full austenite (the point of it); then the wire, contracted to 0.4 %, is
    # too short for the reference's 3 %: the PID gives 0 V while it elongates
    assert np.all(a["true_xi"][end - 200:end] == 0.0) and a["true_strain"][end] < 0.005
    assert np.all(a["reference"][end:end + 100] == 0.03)
    assert np.all(a["voltage"][end:end + 100] == 0.0)


@pytest.mark.timeout(120)
def test_calibrate_fits_the_excursion_bag(excursion_run, tmp_path):
    """The calibration CLI takes the bag (nothing refused: at rest at the start, no gap)
    and fits the nominal wire with eps_L unknown: sigma, h and eps_L at the truth."""
    out = tmp_path / "wire.yaml"
    window = REST + EXCURSION + 20.0
    proc = subprocess.run(
        [sys.executable, "-m", "sma_controller.calibrate", "--bag", str(excursion_run),
         "--window", str(window), "--min-window", "30", "--unknowns", "sigma,h,eps_L",
         "--out", str(out), "--quiet"],
        capture_output=True, text=True, timeout=110, env=dict(os.environ), check=False)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    fit = json.loads(Path(str(out) + ".json").read_text())["fit"]
    assert out.is_file() and fit["converged"]
    z = dict(zip(fit["names"], fit["z"]))
    assert abs(fit["sigma"] - 200.0) < 1.0 and abs(fit["h"] - 15.0) < 0.2, fit
    assert abs(z["eps_L"]) < 0.1, z
