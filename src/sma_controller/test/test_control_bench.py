"""The control benchmark (issue 15): cases, run_one, cache, summary and the runner."""

from __future__ import annotations

import json

import pytest
from sma_controller.experiments import runner as experiment
from sma_controller.experiments import protocols_control_bench as cb


def test_cases_are_json_able_with_seeds_outermost():
    cs = cb.cases()
    assert len(cs) == 3 * 3 * 2 * 10 * 3
    assert json.loads(json.dumps(cs)) == cs
    assert [c["seed"] for c in cs[:54]] == [1] * 54 and cs[54]["seed"] == 2
    assert {c["controller"] for c in cs} == {"variable", "fixed", "ideal"}
    assert len({cb.case_key(c) for c in cs}) == len(cs)
    assert not set(cb.REPORT_SEEDS) & set(cb.TUNING_SEEDS)
    w = cb.cases(seeds=(1,), wires=cb.PERTURBED_WIRES)
    assert {c["wire"] for c in w} == set(cb.PERTURBED_WIRES)
    assert all(c["plant_overrides"] for c in w)


def test_step_length_covers_the_slowest_move():
    assert cb.step_length(5.0) == 100.0 and cb.step_length(20.0) == 35.0
    assert cb.step_length(35.0) == 25.0
    assert cb.step_length(5.0) > cb.step_length(10.0) > cb.step_length(20.0) > \
        cb.step_length(30.0) > cb.step_length(35.0)


def _result(ctl, e_per, tr=1.0, late=-1.0, over=5e-4, wire="nominal"):
    step = {"transition_ratio": tr, "transition_s": 1.0, "settling_late_s": late,
            "settling_time_s": 2.0, "overshoot": over, "steady_error": 1e-5,
            "bang_bang_s": 1.0}
    return {"case": {"controller": ctl, "wire": wire, "sigma": 200.0, "h": 35.0,
                     "reference": "square"},
            "steps": [step] * 4, "energy_ratio_periodic": e_per, "energy_ratio_all": e_per,
            "peak_T1": 80.0, "t_max": 110.0, "voltage_min": 0.0, "voltage_max": 1.0,
            "beats_ideal_steps": 0}


def test_summary_targets():
    res = [_result("variable", 1.05), _result("variable", 1.08),
           _result("fixed", 1.3, tr=1.5, late=12.0, over=3e-3)]
    rows = {(r["controller"], r["sigma"]): r for r in cb.summarize(res)["rows"]}
    v, f = rows[("variable", 200.0)], rows[("fixed", 200.0)]
    assert all(v["targets"].values()), v["targets"]
    assert v["energy_ratio_periodic"]["median"] == pytest.approx(1.065)
    assert not f["targets"]["transition"] and not f["targets"]["energy_max"]
    assert not f["targets"]["overshoot"] and not f["targets"]["never_10s_late"]
    assert f["settled_in_2bb_fraction"] == 0.0
    assert "variable" in cb.table(cb.summarize(res))
    # perturbed wires: energy up to 1.25 allowed
    w = cb.summarize([_result("variable", 1.2, wire="warm2")])["rows"]
    assert all(r["targets"]["energy_median"] for r in w)


def test_run_one_and_the_cache(tmp_path):
    case = cb.cases(loads=(200.0,), convections=(35.0,), references=("square",),
                    seeds=(4,), controllers=("fixed",), n_steps=2, delay=2.0)[0]
    case["cache"] = str(tmp_path)
    r = cb.run_one(case)
    assert len(r["steps"]) == 2 and r["energy_ratio_periodic"] > 0.9
    assert r["case"]["controller"] == "fixed" and "cache" not in r["case"]
    files = list(tmp_path.glob("*.json"))
    assert len(files) == 1
    assert cb.run_one(case) == r  # from the cache
    assert json.loads(files[0].read_text()) == r


def test_runner_writes_table_plot_and_metrics(tmp_path):
    args = ["control-bench", "--loads", "200", "--convections", "35", "--references",
            "square", "--seeds", "2", "--controllers", "fixed,ideal", "--steps", "2",
            "--bench-delay", "2", "--out", str(tmp_path)]
    assert experiment.main(args) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    m = doc["metrics"]
    assert m["cases_done"] == m["cases_total"] == 2
    assert m["report_seeds"] == [2] and m["tuning_seeds"] == list(cb.TUNING_SEEDS)
    assert (tmp_path / "summary.md").read_text().startswith("| controller")
    assert doc["figures"] == ["control_bench.png"]
    ideal_row = [r for r in m["summary"]["rows"] if r["controller"] == "ideal"][0]
    assert ideal_row["energy_ratio_periodic"]["median"] == pytest.approx(1.0, abs=1e-9)
    # --summarize reads the cache only
    assert experiment.main(args + ["--summarize", "--no-plots"]) == 0
    again = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    assert again["summary"] == m["summary"]


def test_plant_params_file(tmp_path):
    f = tmp_path / "wires.yaml"
    f.write_text("w1: {A_S: 50.0}\nw2: {C_A: 8.0, C_M: 7.0}\n")
    assert cb.load_wires(str(f)) == {"w1": {"A_S": 50.0}, "w2": {"C_A": 8.0, "C_M": 7.0}}
    f.write_text("A_S: 50.0\n")
    assert cb.load_wires(str(f)) == {"custom": {"A_S": 50.0}}
    f.write_text("w1: {A_Z: 50.0}\n")
    with pytest.raises(SystemExit, match="A_Z"):
        cb.load_wires(str(f))
    assert cb.load_wires(None) == cb.PERTURBED_WIRES


def test_metrics_recorder_and_the_bang_bang_time_from_the_ideal_run():
    # the benchmark's cheaper run (record="metrics", the bang-bang time taken from the ideal
    # run) gives the same metrics as the full recorder and the separate bang-bang run
    from sma_controller.control.reference import Square
    from sma_controller.experiments import protocols_control as pc
    from sma_plant.model import Parameters

    p = Parameters.thesis()
    ref = Square(period=16.0, time_high=8.0, low=pc.LOW, high=pc.HIGH, delay=2.0)
    kw = dict(sigma=200.0, estimator="truth")
    full = pc.run_controller("fixed", ref, 35.0, 18.0, p, 3, ideal=True, **kw)
    lean = pc.run_controller("fixed", ref, 35.0, 18.0, p, 3, ideal=True, record="metrics",
                             **kw)
    alone = pc.run_controller("fixed", ref, 35.0, 18.0, p, 3, ideal=False, record="metrics",
                              **kw)
    assert set(lean["traces"]) == set(pc.METRICS_COLUMNS)
    assert pc.controller_metrics(full, 2.0, p) == pc.controller_metrics(lean, 2.0, p)
    bb = [s["bang_bang_s"] for s in lean["steps"]]
    assert len(bb) == 2 and all(b is not None and b > 0.0 for b in bb)
    assert bb == [s["bang_bang_s"] for s in alone["steps"]]
    with pytest.raises(ValueError, match="record"):
        pc.run_controller("fixed", ref, 35.0, 1.0, p, 3, record="some", **kw)


def test_a_cached_variable_result_of_another_tuning_is_not_reused(tmp_path, monkeypatch):
    case = cb.cases(loads=(200.0,), convections=(35.0,), references=("square",),
                    seeds=(4,), controllers=("variable",), n_steps=1, delay=1.0)[0]
    case["cache"] = str(tmp_path)
    fp = cb.tuning_fingerprint("variable")
    assert fp and fp != cb.tuning_fingerprint("thesis") != cb.tuning_fingerprint("p6")
    assert cb.tuning_fingerprint("fixed") is None and cb.tuning_fingerprint("ideal") is None
    f = tmp_path / (cb.case_key({k: v for k, v in case.items() if k != "cache"}) + ".json")
    code = cb.code_fingerprint()
    assert len(code) == 10 and code == cb.code_fingerprint()
    stale = {"case": {}, "steps": [], "tuning_fingerprint": "0123456789",
             "code_fingerprint": code}
    f.write_text(json.dumps(stale))
    assert cb.cached(case) is None  # made with another tuning
    stale["tuning_fingerprint"] = fp
    f.write_text(json.dumps(stale))
    assert cb.cached(case) == stale  # the same tuning: reused
    stale["code_fingerprint"] = "0123456789"
    f.write_text(json.dumps(stale))
    assert cb.cached(case) is None  # made by other code (the model, the estimator, ...)
    stale["code_fingerprint"] = code
    f.write_text(json.dumps(stale))
    # another default tuning changes the fingerprint
    from sma_controller.experiments import protocols_control as pc

    orig = pc.tuning_kwargs

    def other(name="limits"):
        kw = orig(name)
        kw["options"] = kw["options"].__class__(measured_clamp=3e-4)
        return kw

    monkeypatch.setattr(pc, "tuning_kwargs", other)
    assert cb.tuning_fingerprint("variable") != fp and cb.cached(case) is None


def test_the_adaptive_controller_reads_the_estimator_with_the_corrections(monkeypatch):
    # "adaptive": the variable PID of the default tuning reading AdaptiveEstimator with the
    # dT_A, dT_M corrections (strain only); "variable" keeps the plain EKF
    from sma_ekf.filter.adaptive import AdaptiveEstimator
    from sma_controller.experiments import protocols_control as pc

    made = []
    real = AdaptiveEstimator.__init__

    def spy(self, *a, **kw):
        made.append((kw.get("adapt"), kw.get("use_resistance")))
        real(self, *a, **kw)

    monkeypatch.setattr(AdaptiveEstimator, "__init__", spy)
    # the adaptive estimator was measured with the "limits" tuning (the default then)
    assert cb._kind_and_tuning("adaptive") == ("variable", "limits")
    assert cb.tuning_fingerprint("adaptive") == cb.tuning_fingerprint("limits")
    assert cb.tuning_fingerprint("limits") != cb.tuning_fingerprint("variable")
    assert cb._kind_and_tuning("variable") == ("variable", pc.DEFAULT_TUNING)
    plain, adaptive = (cb.run_one(c) for c in cb.cases(
        loads=(200.0,), convections=(35.0,), references=("square",), seeds=(4,),
        controllers=("variable", "adaptive"), n_steps=1, delay=1.0,
        wires={"warm2": cb.PERTURBED_WIRES["warm2"]}))
    assert made == [(cb.ADAPTIVE_CORRECTIONS, False)]
    assert plain["case"]["controller"] == "variable"
    assert adaptive["case"]["controller"] == "adaptive"
    assert plain["key"] != adaptive["key"]
    # one full transition on each; the estimates differ, so the voltages do
    assert plain["steps"][0]["transition_s"] is not None
    assert adaptive["steps"][0]["transition_s"] is not None
    assert plain["energy_J"] != adaptive["energy_J"]
