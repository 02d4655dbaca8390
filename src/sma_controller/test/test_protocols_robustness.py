"""Robustness benchmark (issue 14): cases, one short run, targets, --plant-params."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
from sma_plant.model import Parameters

from sma_controller.experiments import runner as experiment
from sma_controller.experiments import protocols_robustness as rb
from sma_controller.experiments.protocols_ekf import load_plant_overrides

P = Parameters.thesis()
SHORT = dict(rb.NOMINAL_RUN, duration=24.0, delay=4.0, transient=8.0)


def test_grid_has_both_signs_of_every_row_and_the_noise_cases():
    cases = rb.grid_cases(seed=3)
    names = [c["name"] for c in cases]
    assert names[0] == "nominal"
    for g in rb.GRID:
        assert f"{g}+" in names and f"{g}-" in names
    for nm in rb.NOISE_CASES:
        assert nm in names
    assert len(names) == 1 + 2 * len(rb.GRID) + len(rb.NOISE_CASES) == len(set(names))
    by = {c["name"]: c for c in cases}
    assert by["eps_L-"]["overrides"] == {"eps_L": pytest.approx(0.97 * P.eps_L)}
    assert by["A_S_A_F+"]["overrides"] == {"A_S": P.A_S + 1.5, "A_F": P.A_F + 1.5}
    assert by["T_inf-"]["overrides"] == {"T_inf": 22.0}
    assert by["k_Si+"]["overrides"] == {"k_si": pytest.approx(0.22)}
    assert by["noise_white"]["plant_noise"]["noise_cutoff_hz"] > 1e6
    json.dumps(cases)  # JSON-able
    assert [c["name"] for c in rb.grid_cases(names=["eps_L", "nominal"])] == [
        "nominal", "eps_L+", "eps_L-"]


def test_monte_carlo_is_reproducible_and_inside_two_sigma():
    a = rb.monte_carlo_cases(30, seed=5)
    b = rb.monte_carlo_cases(30, seed=5)
    assert a == b
    assert a != rb.monte_carlo_cases(30, seed=6)
    base = P.to_dict()
    for c in a:
        for params, kind, std, _ in rb.SPREADS.values():
            for n in params:
                d = c["overrides"][n] - base[n]
                z = d / std if kind == "abs" else d / (base[n] * std)
                assert abs(z) <= 2.0 + 1e-9
        Parameters.from_dict(c["overrides"])  # a valid wire
    # the spreads are used: every parameter moves, with both signs
    dev = np.array([[c["overrides"]["eps_L"] - P.eps_L] for c in a])
    assert dev.min() < 0 < dev.max()
    assert len({c["seed"] for c in a}) == 30


def test_targets_verdict():
    m = {"sigma_err": {"mean": -1.9, "std": 0.1, "max_abs": 3.0},
         "h_err": {"mean": 0.5, "std": 0.4, "max_abs": 2.9},
         "T1_err": {"mean": 0.0, "std": 0.2, "max_abs": 1.4}}
    assert rb.targets(m)["all"]
    m["T1_err"]["max_abs"] = 1.6
    v = rb.targets(m)
    assert not v["all"] and not v["T1_max_abs"] and v["h_std"]
    m["T1_err"]["max_abs"] = math.nan
    assert not rb.targets(m)["T1_max_abs"]


def test_run_one_short_case_sees_the_eps_L_bias():
    """A short run (the conditioning at 0 V only): on the nominal wire sigma is right, on
    eps_L -3 % the strain pins the missing eps_L xi_s on sigma (D_M 0.03 eps_L =
    -14.8 MPa), which is the bias the issue reports."""
    cases = rb.grid_cases(seed=1, names=["nominal", "eps_L-"], run=SHORT)
    res = [rb.run_one(c) for c in cases]
    nom, eps = res
    for r in res:
        for q in ("sigma_err", "h_err", "T1_err"):
            assert set(r[q]) == {"mean", "std", "max_abs"}
        assert "targets" in r and r["run"]["duration"] == 24.0
        json.dumps(r)
    assert abs(nom["sigma_err"]["mean"]) < 0.3
    assert eps["sigma_err"]["mean"] == pytest.approx(-P.D_M * 0.03 * P.eps_L, abs=1.0)
    assert not eps["targets"]["sigma_mean_abs"]


def test_strain_calibrated_removes_the_eps_L_bias_on_unseen_data():
    """eps_L -3 % on the short run: calibrated on [0, 16 s] (sigma, h, eps_L unknown), the
    strain-only filter on the calibrated wire has no eps_L bias after 16 s; the filter
    re-ran over the same data; the schedule of two windows splices the second fit's
    trace from its window on."""
    case = rb.grid_cases(seed=1, names=["eps_L-"], run=SHORT,
                         estimator="strain_calibrated")[0]
    case["calibration"] = {"window": [16.0], "unknowns": "sigma,h,eps_L", "max_iter": 10}
    r = rb.run_one(case)
    cal = r["calibration"]
    assert r["statistics_from_s"] == 16.0 and cal["same_data"]
    fit = cal["fits"][0]
    assert fit["names"] == ["sigma", "h", "eps_L"] and fit["window_s"] == 16.0
    assert fit["z"][2] == pytest.approx(cal["z_true"]["eps_L"], abs=0.1)
    assert cal["z_true"]["eps_L"] == pytest.approx(-2.0)
    assert abs(cal["before"]["sigma_err"]["mean"]) > 10.0  # the thesis-parameter filter
    assert abs(r["sigma_err"]["mean"]) < 1.0
    assert fit["cost"] < fit["cost_start"]
    json.dumps(r)
    case["calibration"] = {"window": [12.0, 16.0], "unknowns": "sigma,h,eps_L",
                           "max_iter": 10}
    r2 = rb.run_one(case)
    assert r2["statistics_from_s"] == 12.0
    assert [f["window_s"] for f in r2["calibration"]["fits"]] == [12.0, 16.0]
    assert [f["strategy"] for f in r2["calibration"]["fits"]] == ["plain", "plain"]


def test_calibration_options_are_checked():
    ns = dict(cases="eps_L-", estimator="strain_calibrated", wires=0, duration=100.0,
              seed=1, plant_params=None)
    cases = rb.build_cases(argparse.Namespace(**ns, calibration_window="40,80",
                                              calibration_strategy="staged",
                                              calibration_unknowns="sigma,h,eps_L"))
    assert cases[0]["calibration"] == {"window": [40.0, 80.0], "strategy": "staged",
                                       "unknowns": "sigma,h,eps_L"}
    assert "calibration" not in rb.build_cases(argparse.Namespace(
        **dict(ns, estimator="strain")))[0]
    for kw, why in (({"calibration_window": "80,40"}, "increasing"),
                    ({"calibration_window": "140"}, "within the run"),
                    ({"calibration_strategy": "anneal"}, "strategy"),
                    ({"calibration_unknowns": "sigma,E"}, "unknowns")):
        with pytest.raises(ValueError, match=why):
            rb.build_cases(argparse.Namespace(**ns, **kw))


def test_cli_writes_summary_tornado_and_metrics(tmp_path):
    out = tmp_path / "r"
    rc = experiment.main(["robustness", "--out", str(out), "--cases", "eps_L,nominal",
                          "--duration", "6", "--wires", "1"])
    assert rc == 0
    doc = json.loads((out / "metrics.json").read_text())
    m = doc["metrics"]
    assert [c["name"] for c in m["cases"]] == ["nominal", "eps_L+", "eps_L-", "mc1_000"]
    assert m["summary"]["strain"]["mc_wires"] == 1
    assert "eps_L" in m["spreads"] and m["spreads"]["eps_L"]["source"]
    assert (out / "summary.md").read_text().count("| eps_L") == 2
    assert (out / "tornado_sigma_mean_strain.png").exists()
    with pytest.raises(ValueError):
        rb.build_cases(argparse.Namespace(cases="grid", estimator="nope", wires=0,
                                          duration=None, seed=1, plant_params=None))


def test_estimator_kwargs_reach_the_estimator_and_are_recorded(tmp_path, monkeypatch):
    ns = dict(cases="nominal", estimator="strain", wires=0, duration=6.0, seed=1,
              plant_params=None)
    cases = rb.build_cases(argparse.Namespace(**ns, estimator_kwargs='{"underweighting": 0}'))
    assert [c["estimator_kwargs"] for c in cases] == [{"underweighting": 0}]
    assert "estimator_kwargs" not in rb.build_cases(argparse.Namespace(**ns))[0]
    for bad, why in (("{", "not JSON"), ("[1]", "JSON object"),
                     ('{"underweight": 1}', "underweight")):
        with pytest.raises(ValueError, match=why):
            rb.build_cases(argparse.Namespace(**ns, estimator_kwargs=bad))
    seen = {}
    real = rb.run_case

    def spy(spec, params, ekw, **kw):
        seen.update(ekw)
        return real(spec, params, ekw, **kw)

    monkeypatch.setattr(rb, "run_case", spy)
    entry = rb.run_one(cases[0])
    assert seen["underweighting"] == 0 and entry["estimator_kwargs"] == {"underweighting": 0}
    # through the command line, into metrics.json
    out = tmp_path / "r"
    assert experiment.main(["robustness", "--out", str(out), "--cases", "nominal",
                            "--duration", "6", "--no-plots", "--estimator-kwargs",
                            '{"underweighting": 0}']) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["metrics"]["cases"][0]["estimator_kwargs"] == {"underweighting": 0}


def test_plant_params_file(tmp_path):
    f = tmp_path / "wire.yaml"
    f.write_text("eps_L: 0.0383\nk_Si: 0.25\nT_inf: 22.0\n")
    pp = load_plant_overrides(f)
    assert (pp.eps_L, pp.k_si, pp.T_inf, pp.A_S) == (0.0383, 0.25, 22.0, P.A_S)
    bad = tmp_path / "bad.yaml"
    bad.write_text("eps_l: 0.03\n")
    with pytest.raises(ValueError, match="eps_l"):
        load_plant_overrides(bad)
    # p5 with the plant's wire differing, the estimator keeping the thesis set: the
    # eps_L bias appears in the run's metrics (with T1_err beside sigma_err and h_err)
    out = tmp_path / "p5"
    rc = experiment.main(["p5", "--out", str(out), "--no-plots", "--h0f", "15",
                          "--sigma0f", "200", "--delay", "5", "--duration", "28",
                          "--plant-params", str(f)])
    assert rc == 0
    doc = json.loads((out / "metrics.json").read_text())
    case = doc["metrics"]["cases"][0]
    assert set(case["T1_err"]) == {"mean", "std", "max_abs"}
    assert case["sigma_err"]["mean"] < -5.0
    assert doc["model_parameters"]["values"]["eps_L"] == P.eps_L  # the estimator's set


def test_memory_rule_reaches_plant_estimator_and_calibration(monkeypatch):
    """``--memory`` (the runner's, MODEL.md 6) is each case's plant, estimator and
    in-situ calibration rule, and is recorded per case."""
    ns = dict(cases="nominal", estimator="strain_calibrated", wires=0, duration=20.0,
              seed=1, plant_params=None, calibration_window="12")
    assert rb.build_cases(argparse.Namespace(**ns))[0]["memory"] == "return_point"
    case = rb.build_cases(argparse.Namespace(**ns, memory="return_point_crossing"))[0]
    assert case["memory"] == "return_point_crossing"
    seen = {"run": set(), "fit": set()}
    real_run = rb.run_case
    from sma_plant.identify import insitu

    real_fit = insitu.calibrate

    def run_case(*a, memory="return_point", **kw):
        seen["run"].add(memory)
        return real_run(*a, memory=memory, **kw)

    def calibrate(*a, memory="return_point", **kw):
        seen["fit"].add(memory)
        return real_fit(*a, memory=memory, **dict(kw, max_iter=1))

    monkeypatch.setattr(rb, "run_case", run_case)
    monkeypatch.setattr(insitu, "calibrate", calibrate)
    entry = rb.run_one(dict(case, calibration=dict(case["calibration"], unknowns="sigma,h")))
    assert entry["memory"] == "return_point_crossing"
    assert seen == {"run": {"return_point_crossing"}, "fit": {"return_point_crossing"}}


def test_excursion_is_inserted_after_the_rest_and_moves_what_follows():
    """``--excursion S``: V_SAT open loop over [120, 120 + S) with the reference idle, then
    the fixed PID on the square reference from 120 + S; the run, the transient and the
    calibration's default window move by S; refused outside [0, 120 s]."""
    ns = dict(cases="nominal", estimator="strain_calibrated", wires=0, duration=None,
              seed=1, plant_params=None)
    plain = rb.build_cases(argparse.Namespace(**ns))[0]
    case = rb.build_cases(argparse.Namespace(**ns, excursion=25.0))[0]
    assert plain["excursion"] == 0.0 and plain["calibration"]["window"] == [140.0]
    assert (case["excursion"], case["delay"], case["duration"], case["transient"]) == (
        25.0, 145.0, 625.0, 165.0)
    assert case["calibration"]["window"] == [165.0]
    given = rb.build_cases(argparse.Namespace(**ns, excursion=25.0,
                                              calibration_window="200"))[0]
    assert given["calibration"]["window"] == [200.0]
    for bad in (-1.0, 121.0, math.nan):
        with pytest.raises(ValueError, match="excursion"):
            rb.build_cases(argparse.Namespace(**ns, excursion=bad))
    run = dict(SHORT, delay=19.0, excursion=15.0, duration=30.0, transient=20.0)
    r = rb.run_one(rb.grid_cases(seed=1, names=["nominal"], run=run)[0])
    assert r["run"]["excursion"] == 15.0
    spec = rb.case_spec("x", run, 1)
    a = rb.run_case(spec, P, {})
    t, v = a["t"], a["voltage"]
    assert np.all(v[t < 4.0 - 1e-9] == 0.0)
    assert np.all(v[(t >= 4.0 - 1e-9) & (t < 19.0 - 1e-9)] == P.V_SAT)
    assert not np.any(a["reference_active"][t < 19.0 - 1e-9])
    assert np.all(a["reference_active"][t >= 19.0 - 1e-9])
    assert a["true_xi"][int(round(19.0 / P.t_s)) - 1] < 1e-6  # a complete transformation
