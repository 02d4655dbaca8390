"""The whole graph in lockstep, started by the installed `bringup` executable (separate
processes resolved like `ros2 run`), recorded into a bag, compared with the offline runner.

Shortened runs: 25-35 s of simulated time with the reference's conditioning delay cut
to 5 s, so that 20-30 s of closed-loop control are compared (the full-length comparison is
``python -m sma_controller.graph_check p5_case3`` and ``... p6_square --controller fixed``).

- P5 case 3 (fixed PID, wrong initial h and sigma), P6 square with the fixed PID and P3
  (open loop): every trace array of sma_controller.experiments.loop.TraceRecorder equal bitwise to
  the offline runner's, hence equal metrics (protocols_ekf.case_metrics,
  protocols_control.controller_metrics), and P6 with the variable PID; P6 (variable
  PID) and P3 also with the composed graph (``--compose``: one process, one executor);
  P6 also with the lean executor (``--executor lean``), in both modes, and with /clock
  published every 10 ticks (``-p plant.lockstep_clock_every=10``);
- the bag holds every message that was published: every tick 0..n on every loop topic,
  counts equal to the ticks plus the re-sends that the nodes count on /diagnostics, and
  the metadata's counts; it is a rosbag2 bag (metadata version 9, MCAP storage) that
  reads back with both rosbags and mcap (+ mcap-ros2-support), with equal contents (the
  estimate's parameter corrections too: NaN on the default graph);
- `python -m sma_controller.report` writes the offline runner's metrics.json and plots.
"""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sma_controller.graph.check import check
from sma_controller.graph.report import read_run

DURATION = 30.0  # [s] P5 run (its statistics start 140 s + (DELAY - 120 s) = 25 s in)
DELAY = 5.0  # [s] conditioning before the reference starts (120 s in the protocols)
P6_DURATION = 25.0


def _bringup(ros2run, run_dir: Path, *args: str, timeout: float = 150.0
             ) -> subprocess.CompletedProcess:
    exe = ros2run.resolve("sma_controller", "bringup")
    cmd = [exe, *args, "--record", str(run_dir), "--domain-id", "auto", "--progress", "10"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ), check=False)
    sys.stdout.write(proc.stdout)  # the figures (speed factor, CPU) in the test log
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def p5_run(ros2run, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("p5") / "run"
    _bringup(ros2run, run_dir, "p5_case3", "--duration", str(DURATION),
             "-p", f"reference.delay={DELAY}")
    return run_dir


CORRECTIONS = ("eps_l_correction", "rho_correction", "dt_correction", "dt_a_correction",
               "dt_m_correction", "t_inf_correction")


def _corrections(m) -> bytes:
    """An EstimatedState's parameter corrections and their stds, packed (bitwise)."""
    return struct.pack("<12d", *(getattr(m, f + s) for f in CORRECTIONS
                                 for s in ("", "_std")))


def _assert_equal(res):
    assert res["estimator_replayed"], "the recorded estimates are the filter's, bitwise"
    assert res["traces_equal"], json.dumps(res["different_traces"], indent=1)[:3000]
    assert res["metrics_equal"], res["metric_differences"]


@pytest.mark.timeout(200)
def test_p5_case3_graph_equals_offline_bitwise(p5_run):
    summary = json.loads((p5_run / "run.json").read_text())
    print(f"P5 case 3 lockstep: {summary['sim_s']:.1f} s simulated in "
          f"{summary['tick_wall_s']:.1f} s: {summary['speed_factor']:.2f}x real time")
    res = check(p5_run)
    assert res["ticks"] == round(DURATION / 0.005)
    _assert_equal(res)
    # the controller acted (the comparison covers closed-loop control, not only 0 V)
    a = read_run(p5_run)
    assert max(m.voltage for m in a.messages["voltage_cmd"].values()) > 0.5


@pytest.mark.timeout(200)
@pytest.mark.parametrize(("controller", "mode"), [("fixed", "processes"),
                                                  ("variable", "processes"),
                                                  ("variable", "composed"),
                                                  ("variable", "processes lean"),
                                                  ("fixed", "composed lean"),
                                                  ("variable", "processes clock10")])
def test_p6_graph_equals_offline_bitwise(ros2run, tmp_path, controller, mode):
    """Separate processes and the composed graph (``--compose``: one process, one
    executor) alike, with rclpy's EventsExecutor (the default) and with the lean one
    (``--executor lean``, sma_plant.ros.lean_executor), and with /clock every 10 ticks
    (``plant.lockstep_clock_every``)."""
    run_dir = tmp_path / "run"
    mode, _, option = mode.partition(" ")
    extra = ("--compose",) if mode == "composed" else ()
    if option == "lean":
        extra += ("--executor", option)
    elif option == "clock10":
        extra += ("-p", "plant.lockstep_clock_every=10")
    _bringup(ros2run, run_dir, "p6_square", "--controller", controller, "--duration",
             str(P6_DURATION), "-p", f"reference.delay={DELAY}", *extra)
    summary = json.loads((run_dir / "run.json").read_text())
    assert summary["mode"] == mode
    assert set(summary["nodes"]) == ({"recorder", "graph"} if mode == "composed" else
                                     {"recorder", "plant", "estimator", "zone_selector",
                                      "controller", "reference"})
    _assert_equal(check(run_dir))


@pytest.mark.timeout(200)
@pytest.mark.parametrize("mode", ["processes", "composed"])
def test_p3_open_loop_graph_equals_offline_bitwise(ros2run, tmp_path, mode):
    """P3 with the pulse train starting at 2 s (scenario copy), 12 s simulated."""
    from sma_controller.graph.bringup import scenario_path

    doc = yaml.safe_load(scenario_path("p3_h15").read_text())
    doc["scenario"]["open_loop_schedule"]["start"] = 2.0
    doc["scenario"]["duration"] = 12.0
    sc = tmp_path / "p3_short.yaml"
    sc.write_text(yaml.safe_dump(doc))
    run_dir = tmp_path / "run"
    _bringup(ros2run, run_dir, str(sc), *(("--compose",) if mode == "composed" else ()))
    res = check(run_dir)
    _assert_equal(res)
    volts = [m.voltage for m in read_run(run_dir).messages["voltage_cmd"].values()]
    assert max(volts) == 1.0 and min(volts) == 0.0, "a pulse train was applied"


# ---- the bag ---------------------------------------------------------------------------

LOOP_TOPICS = ("strain", "plant/state", "estimate", "zone", "reference", "voltage_cmd",
               "controller/status")


def _last_diagnostics(run) -> dict[str, dict[str, str]]:
    last: dict[str, dict[str, str]] = {}
    for msg in run.diagnostics:
        for st in msg.status:
            last[st.name.split(":")[0]] = {kv.key: kv.value for kv in st.values}
    return last


def test_bag_holds_every_published_message(p5_run):
    run = read_run(p5_run)
    plant_log = (p5_run / "logs" / "plant.log").read_text()
    final = int(plant_log.split("reached at tick ")[1].split()[0])
    assert final == round(DURATION / 0.005)
    for topic in LOOP_TOPICS:
        ticks = sorted(run.messages[topic])
        assert ticks == list(range(final + 1)), f"{topic}: ticks missing from the bag"
    diag = _last_diagnostics(run)
    assert {"plant", "ekf", "zone_selector", "controller", "reference", "recorder"} <= set(diag)
    resends = int(diag["plant"].get("lockstep_resends", 0))
    counts = {t: run.counts[f"/sma/{t}"] for t in LOOP_TOPICS}
    # the plant publishes strain and state once per tick and once per re-send
    assert counts["strain"] == final + 1 + resends
    assert counts["plant/state"] == final + 1 + resends
    # the nodes answer a re-sent tick by re-publishing, and count it
    for topic, node in (("reference", "reference"), ("zone", "zone_selector"),
                        ("voltage_cmd", "controller")):
        dups = int(diag[node].get("duplicates_republished", 0))
        assert counts[topic] == final + 1 + dups, (topic, counts[topic], dups)
    assert counts["controller/status"] == final + 1  # one status per tick
    assert final + 1 <= counts["estimate"] <= final + 1 + resends
    # what the recorder wrote is what the metadata says
    meta = yaml.safe_load((run.path / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["message_count"] == sum(run.counts.values())
    for t in info["topics_with_message_count"]:
        assert t["message_count"] == run.counts.get(t["topic_metadata"]["name"], 0)


def test_bag_is_rosbag2_v9_mcap_and_reads_back_with_mcap(p5_run):
    run = read_run(p5_run)
    info = yaml.safe_load((run.path / "metadata.yaml").read_text())[
        "rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    files = info["relative_file_paths"]
    assert len(files) == 1 and files[0].endswith(".mcap")
    names = {t["topic_metadata"]["name"]: t["topic_metadata"] for t in
             info["topics_with_message_count"]}
    assert names["/sma/estimate"]["type"] == "sma_msgs/msg/EstimatedState"
    assert names["/sma/estimate"]["type_description_hash"].startswith("RIHS01_")
    scenario = yaml.safe_load(info["custom_data"]["sma.scenario"])
    assert scenario["scenario"]["name"] == "p5_case3"
    assert scenario["run"]["nodes"]["reference"]["delay"] == DELAY

    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts: dict[str, int] = {}
    strain: dict[int, float] = {}
    cov: dict[int, list[float]] = {}
    corr: dict[int, bytes] = {}  # the parameter corrections and stds (issue 14), packed
    with open(run.path / files[0], "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == info["message_count"]
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert schema.encoding == "ros2msg"
            if channel.topic == "/sma/strain":
                strain.setdefault(decoded.tick, decoded.strain)
            elif channel.topic == "/sma/estimate":
                cov.setdefault(decoded.tick, list(decoded.covariance))
                corr.setdefault(decoded.tick, _corrections(decoded))
    assert counts == run.counts
    # the same values, bitwise, through both readers
    assert strain == {k: m.strain for k, m in run.messages["strain"].items()}
    k = max(cov)
    assert np.array_equal(np.asarray(cov[k]), np.asarray(run.messages["estimate"][k].covariance))
    assert corr == {t: _corrections(m) for t, m in run.messages["estimate"].items()}
    # adapt: none on the default graph, every correction NaN
    assert corr[k] == struct.pack("<12d", *[math.nan] * 12)


@pytest.mark.timeout(120)
def test_report_writes_the_offline_metrics_and_plots(p5_run, tmp_path):
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "sma_controller.report", str(p5_run),
                           "--out", str(out)], capture_output=True, text=True, timeout=110)
    assert proc.returncode == 0, proc.stderr[-3000:]
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["protocol"] == "p5"
    case = doc["metrics"]["cases"][0]
    assert case["name"] == "p5_case3"
    assert case["inputs"]["sigma0f"] == 180.0 and case["inputs"]["h0f"] == 5.0
    # the offline runner's entry for the same case, computed by protocols_ekf.run_cases
    from dataclasses import replace

    from sma_controller.experiments.protocols_ekf import p5_cases, run_cases

    spec = next(c for c in p5_cases(delay=DELAY, duration=DURATION) if c.name == "p5_case3")
    offline = run_cases([replace(spec, thesis="p5_case3")], out=None, plots=False,
                        progress=False)["cases"][0]
    from sma_controller.experiments.runner import jsonable

    offline = jsonable(offline)  # NaN -> null, as in metrics.json
    for key in ("sigma_err", "h_err", "T1_err_zone_a_max_abs", "nis_inside_95", "nis",
                "zone_agreement", "peak_true_T1", "transient_s", "thesis"):
        assert case[key] == offline[key], key
    assert case["inputs"] == offline["inputs"]
    assert set(case["plots"]) == {"p5_case3_states.png", "p5_case3_parameters.png",
                                  "p5_case3_zones.png"}
    for name in case["plots"]:
        assert (out / name).stat().st_size > 10_000
    assert doc["source"]["estimator_replayed"] == {str(p5_run / "bag"): True}
