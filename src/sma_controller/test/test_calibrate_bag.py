"""The in-situ calibration from a recorded bag (``python -m sma_controller.calibrate``,
sma_controller.graph.calibrate; the data checks of sma_plant.identify.insitu.window_data).

The bags are written here with the recorder's BagWriter from a short simulated run of a
wire with a known parameter moved (A_S/A_F +1.5 degC, z = +2): 2 s at 0 V then 1 V for
11 s, a monotone heating into the austenite window (the short run of test_insitu),
published as the plant node does (tick 0 the rest state with 0 V, tick k the state
after step k with ``voltage_applied`` the voltage held over it). Checked: the bag's
samples line up with the replay (noise free: the data misfit at the truth is zero), the
fit from the bag moves A_S/A_F from its prior mean to the truth and the written file
loads back into Parameters with the fitted A_S, and the refusals (no strain topic, too
short or too long a window, a non-finite sample, missing ticks, a recording that does
not start at rest), with the gap fill as the alternative to refusing a short gap."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("sma_msgs.msg")

from sma_controller.graph import calibrate  # noqa: E402
from sma_controller.graph.recorder import SCENARIO_KEY, BagWriter, typestore  # noqa: E402
from sma_plant.identify import insitu  # noqa: E402
from sma_plant.identify.spreads import SPREADS, wire  # noqa: E402
from sma_plant.model import Actuator, Parameters  # noqa: E402

BASE = Parameters.thesis()
TRUTH_Z = {"A_S_A_F": 2.0}
TRUTH = wire(BASE, TRUTH_Z)
SIGMA, H = 200.0, 15.0
DT = 0.005
STRAIN_T, CMD_T = "/sma/strain", "/sma/voltage_cmd"
ARGS = ["--window", "13", "--min-window", "5", "--unknowns", "sigma,h,A_S_A_F",
        "--sigma-prior", "195,20", "--h-prior", "12,15", "--quiet"]


def _schedule(seconds: float = 13.5) -> np.ndarray:
    n = int(round(seconds / DT))
    v = np.zeros(n)
    v[int(round(2.0 / DT)):] = 1.0
    return v


def _run(noise: bool, seed: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ticks, measured strain, voltage_applied) as the plant node publishes them."""
    plant = Actuator(TRUTH, sigma=SIGMA, h=H, noise=noise, noise_seed=seed,
                     t_inf=TRUTH.T_inf)
    sched = _schedule()
    s0 = plant.state
    ticks, y, v = [0], [s0.strain_measured], [0.0]
    for k, volt in enumerate(sched, start=1):
        s = plant.step(float(volt), DT)
        ticks.append(k)
        y.append(s.strain_measured)
        v.append(float(volt))
    return np.asarray(ticks), np.asarray(y), np.asarray(v)


def _write_bag(path: Path, ticks, strain, volts, *, with_strain: bool = True,
               commands: bool = True, scenario: str | None = None) -> Path:
    store = typestore()
    types = store.types
    topics = ([(STRAIN_T, calibrate.STRAIN_TYPE)] if with_strain else []) + (
        [(CMD_T, calibrate.COMMAND_TYPE)] if commands else [])
    custom = {"sma.recorder": json.dumps({"namespace": "/sma"})}
    if scenario is not None:
        custom[SCENARIO_KEY] = scenario
    w = BagWriter(path, topics, custom_data=custom, store=store)

    def header(k: int):
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=int(k * DT),
                                                       nanosec=int(k * 5_000_000 % 10**9)),
            frame_id="sma_wire")

    for k, y, v in zip(ticks, strain, volts):
        k = int(k)
        if with_strain:
            m = types[calibrate.STRAIN_TYPE](
                header=header(k), tick=k, strain=float(y), voltage_applied=float(v),
                current=math.nan, resistance=math.nan, resistance_variance=math.nan)
            w.write(STRAIN_T, k * 5_000_000, store.serialize_cdr(m, calibrate.STRAIN_TYPE))
        if commands and k >= 1:
            # the command answering tick k-1 is the voltage held over [k-1, k)
            c = types[calibrate.COMMAND_TYPE](header=header(k - 1), tick=k - 1,
                                              voltage=float(v))
            w.write(CMD_T, k * 5_000_000 + 1, store.serialize_cdr(c, calibrate.COMMAND_TYPE))
    w.close()
    return path


@pytest.fixture(scope="module")
def noisy_run():
    return _run(noise=True)


def test_the_bag_lines_up_with_the_replay(tmp_path):
    """Noise free: the bag's window replayed at the true wire, load and h has no data
    misfit (a tick's shift between voltage and strain would leave one at the heating)."""
    t, y, v = _run(noise=False)
    bag = _write_bag(tmp_path / "bag", t, y, v)
    data = calibrate.read_samples(bag)
    assert data.topic == STRAIN_T and data.ticks[0] == 0 and len(data.commands) == t.size - 1
    win = insitu.window_data(data.ticks, data.voltage_applied, data.strain, 13.0, DT,
                             min_window=5.0)
    assert win.samples == 2600 and win.first_tick == 0 and not win.filled
    prob = insitu.Problem(win.voltages, win.strain, BASE, (195.0, 20.0), (12.0, 15.0),
                          ["sigma", "h", "A_S_A_F"])
    z_true = prob.z_of(TRUTH, SIGMA, H)
    assert prob.cost(z_true) == pytest.approx(float(z_true @ z_true), abs=1e-6)
    # the same with the strain one tick late: far from it
    late = insitu.Problem(win.voltages[1:], win.strain[:-1], BASE, (195.0, 20.0),
                          (12.0, 15.0), ["sigma", "h", "A_S_A_F"])
    assert late.cost(z_true) > float(z_true @ z_true) + 10.0


def test_calibrate_from_a_bag_moves_the_wire_to_the_truth(tmp_path, noisy_run, capsys):
    bag = _write_bag(tmp_path / "bag", *noisy_run)
    out = tmp_path / "wire.yaml"
    assert calibrate.main(["--bag", str(bag), "--out", str(out), *ARGS]) == 0
    rec = json.loads((tmp_path / "wire.yaml.json").read_text())
    z = dict(zip(rec["fit"]["names"], rec["fit"]["z"]))
    assert abs(z["A_S_A_F"] - TRUTH_Z["A_S_A_F"]) < 0.3  # from 0, the prior mean
    assert rec["fit"]["sigma"] == pytest.approx(SIGMA, abs=3.0)
    assert rec["samples"] == 2600 and rec["base"] == "thesis"
    p = Parameters.from_yaml(out)  # the file ekf_node / plant_node take
    step = SPREADS["A_S_A_F"][2]
    assert p.A_S == pytest.approx(BASE.A_S + z["A_S_A_F"] * step, abs=1e-9)
    assert p.A_F == pytest.approx(BASE.A_F + z["A_S_A_F"] * step, abs=1e-9)
    assert abs(p.A_S - TRUTH.A_S) < 0.15 * abs(BASE.A_S - TRUTH.A_S)
    assert p.M_S == BASE.M_S and p.eps_L == BASE.eps_L  # not among the unknowns
    printed = capsys.readouterr().out
    node = rec["ekf_node_parameters"]
    assert node["t_inf"] == BASE.T_inf  # T_inf is not among the unknowns here
    assert node["sigma0"] == pytest.approx(rec["fit"]["sigma"], abs=1e-3)
    assert f"-p sigma0:={node['sigma0']:g}" in printed and "-p t_inf:=25" in printed


def _refused(capsys, argv) -> str:
    assert calibrate.main(argv) == 2
    return capsys.readouterr().err


def test_refuses_a_bag_without_the_strain_topic(tmp_path, noisy_run, capsys):
    bag = _write_bag(tmp_path / "bag", *noisy_run, with_strain=False)
    err = _refused(capsys, ["--bag", str(bag), "--out", str(tmp_path / "w.yaml"), *ARGS])
    assert "no /sma/strain topic" in err and "/sma/voltage_cmd" in err
    assert not (tmp_path / "w.yaml").exists()
    err = _refused(capsys, ["--bag", str(tmp_path / "nothing"), "--out",
                            str(tmp_path / "w.yaml"), *ARGS])
    assert "not a rosbag2 bag" in err


def test_refuses_too_short_and_too_long_windows(tmp_path, noisy_run, capsys):
    bag = _write_bag(tmp_path / "bag", *noisy_run)
    argv = ["--bag", str(bag), "--out", str(tmp_path / "w.yaml"), *ARGS]
    assert "too short" in _refused(capsys, [*argv, "--window", "3"])
    assert "too short" in _refused(capsys, [*argv, "--window", "13", "--min-window", "60"])
    assert "longer than the recording" in _refused(capsys, [*argv, "--window", "20"])


def test_refuses_non_finite_samples(tmp_path, noisy_run, capsys):
    t, y, v = (np.array(a, copy=True) for a in noisy_run)
    y[1500] = math.nan
    bag = _write_bag(tmp_path / "bag", t, y, v)
    err = _refused(capsys, ["--bag", str(bag), "--out", str(tmp_path / "w.yaml"), *ARGS])
    assert "non-finite" in err and "tick 1500" in err


def test_refuses_gaps_or_fills_short_ones(tmp_path, noisy_run, capsys):
    t, y, v = noisy_run
    keep = (t < 1800) | (t > 1802)  # three ticks lost during the heating
    bag = _write_bag(tmp_path / "bag", t[keep], y[keep], v[keep])
    argv = ["--bag", str(bag), "--out", str(tmp_path / "w.yaml"), *ARGS]
    err = _refused(capsys, argv)
    assert "3 tick(s) missing" in err and "tick 1800" in err
    assert "missing" in _refused(capsys, [*argv, "--fill-gaps", "2"])
    assert calibrate.main([*argv, "--fill-gaps", "3"]) == 0
    rec = json.loads((tmp_path / "w.yaml.json").read_text())
    assert rec["gaps_filled"] == [[1800, 3]] and rec["samples"] == 2600
    z = dict(zip(rec["fit"]["names"], rec["fit"]["z"]))
    assert abs(z["A_S_A_F"] - TRUTH_Z["A_S_A_F"]) < 0.3


def test_window_data_fills_from_the_commands_and_a_trailing_gap_counts():
    t = np.arange(0, 3000)
    v = np.where(t >= 400, 1.0, 0.0)
    y = 1e-3 * t
    keep = (t < 1000) | (t > 1001)
    cmds = {999: 0.7, 1000: 0.6}  # the commands answering ticks 999 and 1000
    win = insitu.window_data(t[keep], v[keep], y[keep], 10.0, DT, commands=cmds,
                             fill_gaps=2, min_window=5.0)
    assert win.filled == [(1000, 2)]
    assert win.voltages[1000] == 0.7 and win.voltages[1001] == 0.6
    assert win.strain[1000] == pytest.approx(1.0) and win.strain[1001] == pytest.approx(1.001)
    held = insitu.window_data(t[keep], v[keep], y[keep], 10.0, DT, fill_gaps=2,
                              min_window=5.0)
    assert held.voltages[1000] == 1.0 and held.voltages[1001] == 1.0
    # the window's last ticks missing (the next recorded sample lies past the window)
    keep = (t < 1998) | (t > 2005)
    with pytest.raises(insitu.CalibrationDataError, match="2 tick"):
        insitu.window_data(t[keep], v[keep], y[keep], 10.0, DT, min_window=5.0)
    # duplicates (a lockstep re-send) keep the first sample, order does not matter
    tt = np.r_[t[::-1], [5]]
    vv = np.r_[v[::-1], [9.0]]
    yy = np.r_[y[::-1], [9.0]]
    win = insitu.window_data(tt, vv, yy, 10.0, DT, min_window=5.0)
    assert win.samples == 2000 and win.voltages[5] == 0.0 and win.strain[5] == 5e-3


def test_refuses_a_recording_that_does_not_start_at_rest(tmp_path, noisy_run, capsys):
    t, y, v = noisy_run
    keep = t >= 600  # the recorder started 3 s in, 1 s into the heating
    bag = _write_bag(tmp_path / "bag", t[keep], y[keep], v[keep])
    argv = ["--bag", str(bag), "--out", str(tmp_path / "w.yaml"), *ARGS, "--window", "10"]
    assert "does not start at rest" in _refused(capsys, argv)
    flat = np.zeros_like(v)
    bag0 = _write_bag(tmp_path / "bag0", t, y, flat)
    argv0 = ["--bag", str(bag0), "--out", str(tmp_path / "w.yaml"), *ARGS]
    assert "no heating" in _refused(capsys, argv0)


def test_the_bags_estimator_gives_the_base_wire_and_the_priors(tmp_path, noisy_run):
    """A bring-up bag stores every node's parameters (custom data sma.scenario): the
    estimator's model.* is the base wire, its sigma0 / h0 the priors' means."""
    scenario = ("name: p5\n# --- added by bringup: the run ---\nrun:\n  nodes:\n"
                "    estimator:\n      sigma0: 205.0\n      h0: 13.0\n"
                "      model.A_S: 50.0\n      noise_variance: 5.0e-08\n")
    bag = _write_bag(tmp_path / "bag", *noisy_run, scenario=scenario)
    out = tmp_path / "w.yaml"
    argv = ["--bag", str(bag), "--out", str(out), "--window", "13", "--min-window", "5",
            "--unknowns", "sigma,h", "--max-iter", "1", "--quiet"]
    assert calibrate.main(argv) == 0
    rec = json.loads((tmp_path / "w.yaml.json").read_text())
    assert rec["sigma_prior"] == [205.0, calibrate.SIGMA_STD]
    assert rec["h_prior"] == [13.0, calibrate.H_STD]
    assert rec["base"].startswith("the bag's estimator")
    assert rec["memory"] == "return_point"
    assert Parameters.from_yaml(out).A_S == 50.0  # not fitted: the base's
    bag2 = _write_bag(tmp_path / "bag2", *noisy_run, scenario=scenario.replace(
        "      sigma0:", "      model.memory: return_point_crossing\n      sigma0:"))
    assert calibrate.main(["--bag", str(bag2), *argv[2:]]) == 0
    assert json.loads((tmp_path / "w.yaml.json").read_text())["memory"] == (
        "return_point_crossing")  # the bag's estimator rule
    assert calibrate.main([*argv, "--memory", "zone_entry"]) == 0
    assert json.loads((tmp_path / "w.yaml.json").read_text())["memory"] == "zone_entry"
    assert calibrate.main([*argv, "--base", "thesis", "--sigma-prior", "190,10"]) == 0
    rec = json.loads((tmp_path / "w.yaml.json").read_text())
    assert rec["sigma_prior"] == [190.0, 10.0] and rec["base"] == "thesis"
    assert Parameters.from_yaml(out).A_S == BASE.A_S


def test_refuses_unknowns_it_does_not_know(tmp_path):
    with pytest.raises(SystemExit, match="--unknowns: calibration unknowns: \\['E'\\]"):
        calibrate.main(["--bag", str(tmp_path), "--out", str(tmp_path / "w.yaml"),
                        "--unknowns", "sigma,E"])
