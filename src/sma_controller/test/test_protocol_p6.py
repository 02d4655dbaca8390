"""Protocol P6 (variable vs fixed PID): step metrics, bang-bang limit, a shortened run, and
the variable PID options of its tuning (the library defaults; thesis 9.1 a preset)."""

from __future__ import annotations

import copy
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from sma_controller.experiments import runner as experiment
from sma_controller.experiments import protocols_control as pc
from sma_controller.control.pid import (
    SwitchedController,
    VariablePid,
    VariablePidGains,
    VariablePidOptions,
)
from sma_controller.control.zones import THESIS_ZONE_SELECTOR, ControlZone, ZoneSelector
from sma_plant.model import Actuator, Parameters

P = Parameters.thesis()
DT = 0.005
Z = ControlZone


# ---- step metrics on synthetic traces -----------------------------------------------------
def test_rise_time_of_a_ramp():
    t = np.arange(0.0, 5.0, 0.01)
    # contraction 3 % -> 1 % as a ramp from t = 1 to t = 3 s: 10 % at 1.2 s, 90 % at 2.8 s
    y = np.interp(t, [0.0, 1.0, 3.0, 5.0], [0.03, 0.03, 0.01, 0.01])
    assert pc.rise_time(t, y, 0.03, 0.01) == pytest.approx(1.6, abs=0.011)
    # elongation, same shape
    assert pc.rise_time(t, 0.04 - y, 0.01, 0.03) == pytest.approx(1.6, abs=0.011)
    # 90 % never reached
    assert pc.rise_time(t, np.full_like(t, 0.02), 0.03, 0.01) is None


def test_settling_time_needs_the_final_stay_in_the_band():
    t = np.arange(0.0, 10.0, 0.01)
    r = 0.01
    y = np.full_like(t, 0.03)
    y[t >= 3.0] = r + 0.0005  # inside the 0.001 band from 3 s ...
    y[(t >= 4.0) & (t < 5.0)] = r + 0.0015  # ... out again 4..5 s ...
    y[t >= 5.0] = r - 0.0009  # ... and in for good from 5 s
    assert pc.settling_time(t, y, r) == pytest.approx(5.0, abs=1e-9)
    assert pc.settling_time(t, np.full_like(t, r), r) == 0.0
    y[-1] = r + 0.002  # last sample outside: not settled
    assert pc.settling_time(t, y, r) is None
    assert pc.settling_time(t, y, r, band=0.003) == pytest.approx(3.0, abs=1e-9)


def test_overshoot_is_in_the_direction_of_the_step():
    # elongation 1 % -> 3 %, peak 3.15 %: overshoot 0.0015
    y = np.interp(np.linspace(0.0, 10.0, 1001), [0.0, 4.0, 6.0, 10.0],
                  [0.01, 0.0315, 0.03, 0.03])
    assert pc.overshoot(y, 0.01, 0.03) == pytest.approx(0.0015, rel=1e-9)
    assert pc.overshoot(np.array([0.01, 0.02, 0.029]), 0.01, 0.03) == 0.0
    # contraction 3 % -> 1 % dipping to 0.95 %: overshoot 0.0005 (a strain, not percent)
    assert pc.overshoot(np.array([0.03, 0.02, 0.0095, 0.0101]), 0.03, 0.01) == pytest.approx(
        0.0005)
    # going beyond r on the far side is no overshoot
    assert pc.overshoot(np.array([0.03, 0.0305, 0.02]), 0.03, 0.01) == 0.0


def test_reach_time_and_step_metrics():
    t = np.arange(0.0, 4.0, 0.005)
    y = np.interp(t, [0.0, 2.0, 4.0], [0.03, 0.01, 0.01])
    assert pc.reach_time(t, y, 0.03, 0.01, tolerance=0.0) == pytest.approx(2.0, abs=0.006)
    # within 1e-4: 1e-4 / (0.02 / 2 s) = 0.01 s earlier
    assert pc.reach_time(t, y, 0.03, 0.01) == pytest.approx(1.99, abs=0.006)
    assert pc.reach_time(t, np.full_like(t, 0.02), 0.03, 0.01) is None
    m = pc.step_metrics(t, y, 0.03, 0.01)
    assert m["direction"] == "contraction"
    assert m["rise_time_s"] == pytest.approx(1.6, abs=0.011)
    assert m["settling_time_s"] == pytest.approx(1.9, abs=0.006)  # within 0.001 at 1.9 s
    assert m["overshoot"] == 0.0


# ---- bang-bang limit from a copied plant ---------------------------------------------------
def _warm_plant():
    a = Actuator(P, sigma=200.0, h=35.0, noise=True, noise_seed=5)
    for _ in range(1200):  # 6 s at 1 V: not yet transforming much
        a.step(1.0, DT)
    return a


def _manual(plant, v, target, contraction):
    sim = copy.deepcopy(plant)
    k = 0
    while True:
        k += 1
        s = sim.step(v, DT)
        if (s.strain <= target + 1e-4) if contraction else (s.strain >= target - 1e-4):
            return k * DT


def test_bang_bang_time_copies_the_plant_and_uses_full_or_zero_voltage():
    a = _warm_plant()
    before = (a.t, a.T1, a.T2, a.state.strain, a.energy.electrical, a.tick)
    tb = pc.bang_bang_time(a, 0.03)  # contraction: at V_SAT
    assert (a.t, a.T1, a.T2, a.state.strain, a.energy.electrical, a.tick) == before
    assert tb == pytest.approx(_manual(a, P.V_SAT, 0.03, True), abs=1e-12)
    assert 0.5 < tb < 20.0
    # a slower supply takes longer: the bang-bang time is the minimum
    assert _manual(a, 0.8, 0.03, True) > tb
    # from a contracted state, elongation at 0 V
    for _ in range(int(tb / DT) + 200):
        a.step(1.0, DT)
    y = a.state.strain
    te = pc.bang_bang_time(a, y + 0.01)
    assert te == pytest.approx(_manual(a, 0.0, y + 0.01, False), abs=1e-12)
    assert pc.bang_bang_time(a, y) == 0.0  # already there
    assert pc.bang_bang_time(a, 0.001, max_time=2.0) is None  # below full austenite


# ---- variable PID options (P6 tuning) -------------------------------------------------------
def est(T1=72.0, T2=60.0, sigma=200.0, h=35.0, xi=0.1, strain=0.01):
    return SimpleNamespace(T1=T1, T2=T2, sigma=sigma, h=h, xi=xi, strain=strain)


def test_options_validation_and_defaults():
    # the defaults are the "trim_contract_hold" tuning (issue 15, since session 10),
    # limits() the "limits" tuning (the defaults before), p6() the P6 tuning of issue 5;
    # thesis() switches every extension off
    assert VariablePidOptions() == VariablePidOptions("estimate", True, 2e-5, 6e-4, True,
                                                      1.5e-4, 4e-4, 2.0, True, True)
    assert VariablePidOptions.limits() == VariablePidOptions("estimate", True, 2e-5, 6e-4,
                                                             True, 1.5e-4, 4e-4, 2.0, False,
                                                             False)
    assert VariablePidOptions.p6() == VariablePidOptions("estimate", True, 2e-5, 8e-4, False,
                                                         0.0, 0.0, 2.0, False, False)
    assert VariablePidOptions.thesis() == VariablePidOptions("measured", False, 2e-5, 0.0,
                                                             False, 0.0, 0.0, 2.0, False,
                                                             False)
    for bad in (dict(error_source="truth"), dict(approach=1), dict(approach_tolerance=-1e-5),
                dict(return_across_zones=1),
                dict(contraction_overshoot=0.03), dict(contraction_overshoot=math.nan)):
        with pytest.raises(ValueError):
            VariablePidOptions(**bad)
    with pytest.raises(ValueError):
        VariablePid(P, options={"approach": True})


def test_error_source_estimate_in_the_switched_controller():
    sc = SwitchedController(P, "variable")  # default: error_source "estimate"
    measured = VariablePid(P, options=VariablePidOptions(error_source="measured"))
    e = est(strain=0.0202)
    assert sc.variable.error_for(0.02, 0.0199, e) == pytest.approx(-2e-4)
    assert measured.error_for(0.02, 0.0199, e) == pytest.approx(1e-4)
    assert sc.strain_used(0.0199, e) == 0.0202
    # zone d with e = -2e-4 from the estimate: Kp -10000 -> 1 V (the measured +1e-4 gives 0)
    assert sc.command(0.0, 0.02, 0.0199, Z.D, e) == 1.0
    assert SwitchedController(P, "variable", variable=measured).command(
        0.0, 0.02, 0.0199, Z.D, e) == 0.0
    assert math.isnan(sc.variable.error_for(0.02, 0.02, est(strain=math.nan)))
    assert sc.command(0.0, 0.02, 0.02, Z.D, est(strain=math.nan)) == 0.0


def test_hold_approach_after_a_contraction_with_overshoot():
    delta, tol = 8e-4, 2e-5
    pid = VariablePid(P, options=VariablePidOptions("estimate", True, tol, delta))
    # zone a aims at r - delta: at e = +1e-4 (past r) it still heats
    assert pid.update(Z.A, 1e-4, est(T1=80.0, T2=62.0)) > 0.5
    # h entered at e = 3e-4 < delta - tol: the ceiling voltage, mode approach
    assert pid.update(Z.H, 3e-4, est(T1=80.5, T2=62.0)) == 1.0
    assert pid.status().mode == "approach"
    # e reaches delta - tol: 0 V while the wire elongates back to r on the martensite branch
    assert pid.update(Z.H, delta, est(T1=81.0, T2=62.0)) == 0.0
    assert pid.update(Z.H, 2e-4, est(T1=71.0, T2=62.0)) == 0.0
    assert pid.status().mode == "approach"
    # back at r: held at the temperature reached + hold_cooling_margin
    T1 = 70.2
    v = pid.update(Z.H, 0.0, est(T1=T1, T2=62.0))
    assert pid.status().mode == "hold"
    g = pid.gains
    target = T1 + g.hold_cooling_margin
    power = (target - 62.0) / P.R_t1 + g.hold_kt * (target - T1)
    from sma_plant.model import resistance
    assert v == pytest.approx(math.sqrt(power * resistance(P, 0.01, 0.1)), rel=1e-9)


def test_hold_approach_after_an_elongation_and_defaults_unchanged():
    pid = VariablePid(P, options=VariablePidOptions("estimate", True))
    pid.update(Z.B, 5e-4, est(T1=66.0, T2=58.0, xi=0.5, strain=0.025))
    assert pid.update(Z.H, 1e-4, est(T1=65.5, T2=58.0, xi=0.5)) == 0.0  # not yet at r
    v = pid.update(Z.H, 0.0, est(T1=65.0, T2=58.0, xi=0.52))
    assert v > 0.0 and pid.status().mode == "hold"
    assert pid.hold_target(200.0, 0.0, pid._h_entry_T1) == pytest.approx(65.5)
    # without the options (thesis 9.1) the same sequence holds at once
    plain = VariablePid(P, options=VariablePidOptions.thesis())
    plain.update(Z.B, 5e-4, est(T1=66.0, T2=58.0, xi=0.5))
    assert plain.update(Z.H, 1e-4, est(T1=65.5, T2=58.0, xi=0.5)) > 0.0
    assert plain.status().mode == "hold"


def test_set_options_at_run_time_ends_an_approach():
    pid = VariablePid(P)
    pid.update(Z.A, -2e-3, est(T1=80.0, T2=62.0))
    assert pid.update(Z.H, 3e-4, est(T1=80.5, T2=62.0)) == 1.0  # approach at the ceiling
    assert pid.status().mode == "approach"
    with pytest.raises(ValueError):
        pid.set_options({"approach": False})
    pid.set_options(VariablePidOptions.thesis())
    assert pid.options == VariablePidOptions.thesis()
    v = pid.update(Z.H, 3e-4, est(T1=80.5, T2=62.0))
    assert pid.status().mode == "hold" and 0.0 <= v < 1.0  # the hold proper, at once
    # the error source follows the options
    assert pid.error_for(0.02, 0.0199, est(strain=0.0202)) == pytest.approx(1e-4)


def test_tunings_trim_contract_hold_is_the_library_defaults_limits_p6_thesis_presets():
    assert pc.DEFAULT_TUNING == "trim_contract_hold"
    kw = pc.tuning_kwargs("trim_contract_hold")
    assert kw["gains"] == VariablePidGains() and kw["options"] == VariablePidOptions()
    assert kw["zone_selector"] == {"hold_after_free_cooling": True}
    zs, zd = ZoneSelector(P, **kw["zone_selector"]), ZoneSelector(P)
    assert ({k: getattr(zs, k) for k in THESIS_ZONE_SELECTOR}
            == {k: getattr(zd, k) for k in THESIS_ZONE_SELECTOR})
    # the defaults before session 10, explicit
    kw = pc.tuning_kwargs("limits")
    assert kw["gains"] == VariablePidGains.limits() != VariablePidGains()
    assert kw["gains"] == VariablePidGains().replace(hold_ki_trim=0.0)
    assert kw["options"] == VariablePidOptions.limits() != VariablePidOptions()
    assert kw["options"] == VariablePidOptions(return_after_free_heating=False,
                                               heat_pending_contraction=False)
    assert kw["zone_selector"] == {"hold_after_free_cooling": False}
    assert pc.tuning("limits")["zone_selector"]["hold_after_free_cooling"] is False
    kw = pc.tuning_kwargs("p6")
    assert kw["gains"] == VariablePidGains.p6() and kw["options"] == VariablePidOptions.p6()
    assert kw["gains"].hold_ki_trim == 0.0
    assert kw["zone_selector"] == {"heat_when_too_long": False, "leave_hold_beyond": 0.0,
                                   "hold_after_free_heating": False,
                                   "hold_after_free_cooling": False}
    th = pc.tuning_kwargs("thesis")
    assert th["gains"] == VariablePidGains.thesis()
    assert th["options"] == VariablePidOptions.thesis()
    assert th["zone_selector"] == dict(THESIS_ZONE_SELECTOR)
    zs = ZoneSelector(P, **th["zone_selector"])
    assert (zs.hold_after_cooling, zs.error_deadband) == (False, 0.0)
    # session 11: the default with the trim's window guard (not the default)
    kw = pc.tuning_kwargs("trim_window")
    assert kw["gains"] == VariablePidGains()
    assert kw["options"] == VariablePidOptions(trim_window_guard=True) != VariablePidOptions()
    assert kw["zone_selector"] == {"hold_after_free_cooling": True}
    with pytest.raises(ValueError, match="tuning"):
        pc.tuning_kwargs("defaults")
    rec = pc.tuning("p6")
    assert rec == {"name": "p6",
                   "zone_selector": {"hold_after_cooling": True, "error_deadband": 5e-4,
                                     "heat_when_too_long": False,
                                     "leave_hold_beyond": 0.0,
                                     "hold_after_free_heating": False,
                                     "hold_after_free_cooling": False},
                   "variable_gains_changed": {"a_kp": -5000.0, "hold_margin": 0.5},
                   "variable_options": {"error_source": "estimate", "approach": True,
                                        "approach_tolerance": 2e-5,
                                        "contraction_overshoot": 8e-4,
                                        "return_across_zones": False,
                                        "measured_guard": 0.0, "measured_clamp": 0.0,
                                        "measured_cutoff_hz": 2.0,
                                        "return_after_free_heating": False,
                                        "heat_pending_contraction": False,
                                        "trim_window_guard": False}}
    assert pc.tuning()["name"] == "trim_contract_hold"
    assert pc.tuning()["variable_options"]["return_across_zones"] is True
    assert pc.tuning()["variable_options"]["contraction_overshoot"] == 6e-4
    assert pc.tuning()["variable_options"]["measured_clamp"] == 4e-4
    rec = pc.tuning("thesis")
    assert rec["zone_selector"] == {"hold_after_cooling": False, "error_deadband": 0.0,
                                    "heat_when_too_long": False, "leave_hold_beyond": 0.0,
                                    "hold_after_free_heating": False,
                                    "hold_after_free_cooling": False}
    assert pc.tuning()["zone_selector"]["heat_when_too_long"] is True
    assert pc.tuning()["zone_selector"]["leave_hold_beyond"] == 0.0
    rrec = pc.tuning("recovery")
    assert rrec["zone_selector"]["leave_hold_beyond"] == 1e-3
    assert rrec["zone_selector"]["hold_after_free_heating"] is True
    assert rrec["variable_gains_changed"]["hold_ki_short"] == 5000.0
    kw = pc.tuning_kwargs("recovery")
    assert kw["gains"] == VariablePidGains.limits().replace(hold_short_deadband=5e-5,
                                                            hold_ki_short=5000.0)
    assert kw["options"] == VariablePidOptions.limits()
    assert rrec["zone_selector"]["hold_after_free_cooling"] is False
    trec = pc.tuning("trim")  # issue 15's measured trim (not the default)
    assert trec["zone_selector"]["hold_after_free_heating"] is True
    assert trec["zone_selector"]["leave_hold_beyond"] == 0.0
    assert trec["variable_gains_changed"]["hold_ki_trim"] == 3000.0
    assert trec["variable_options"]["return_after_free_heating"] is True
    assert trec["variable_options"]["heat_pending_contraction"] is False
    assert trec["zone_selector"]["hold_after_free_cooling"] is False
    assert VariablePidGains().hold_ki_trim == 3000.0
    assert VariablePidOptions().return_after_free_heating is True
    # trim_only: the trim without the zone selector's hold_after_free_heating;
    # trim_contract: that with heat_pending_contraction (neither the default; both without
    # the zone selector's hold_after_free_cooling)
    orec, crec = pc.tuning("trim_only"), pc.tuning("trim_contract")
    for r in (orec, crec):
        assert r["zone_selector"]["hold_after_free_heating"] is False
        assert r["variable_gains_changed"]["hold_ki_trim"] == 3000.0
        assert r["variable_options"]["return_after_free_heating"] is True
        assert r["zone_selector"]["hold_after_free_cooling"] is False
    assert orec["variable_options"]["heat_pending_contraction"] is False
    assert crec["variable_options"]["heat_pending_contraction"] is True
    assert VariablePidOptions().heat_pending_contraction is True
    hrec = pc.tuning("trim_contract_hold")
    assert hrec["zone_selector"]["hold_after_free_cooling"] is True
    assert hrec["zone_selector"]["hold_after_free_heating"] is False
    assert hrec["variable_options"]["heat_pending_contraction"] is True
    assert crec["zone_selector"]["hold_after_free_cooling"] is False
    assert rec["variable_gains_changed"] == {}
    assert rec["variable_options"]["error_source"] == "measured"


# ---- a shortened P6 run through the experiment runner ---------------------------------------
@pytest.fixture(scope="module")
def p6_doc(tmp_path_factory):
    out = tmp_path_factory.mktemp("p6")
    rc = experiment.main(["p6", "--reference", "square", "--delay", "5", "--duration", "80",
                          "--seed", "3", "--controllers", "variable,fixed", "--out", str(out)])
    assert rc == 0
    return out, json.loads((out / "metrics.json").read_text())


STEP_KEYS = {"t_start_s", "duration_s", "reference", "strain_start", "direction",
             "rise_time_s", "settling_time_s", "overshoot", "transition_s", "bang_bang_s",
             "transition_ratio", "energy_J"}
RUN_KEYS = {"steps", "iae", "energy_J", "peak_T1", "peak_T2", "est_T1_max", "voltage_min",
            "voltage_max", "mean_settling_s", "overshoot_max", "transition_ratio_mean",
            "transition_ratio_max", "unreached_steps", "unsettled_steps",
            "plant_zone_changes"}


@pytest.mark.timeout(400)  # the fixture: two 80 s runs with the EKF and per-step limits
def test_p6_metrics_json_has_both_controllers_and_the_comparison(p6_doc):
    out, doc = p6_doc
    assert doc["protocol"] == "p6" and doc["seeds"]["noise"] == 3
    m = doc["metrics"]
    assert m["h"] == 35.0 and m["reference"]["kind"] == "square"
    assert m["reference"]["period"] == 60.0 and m["reference"]["time_high"] == 20.0
    for c in ("variable", "fixed"):
        assert RUN_KEYS <= set(m[c]), c
        steps = m[c]["steps"]
        # steps at 5 s (to 3 %), 25 s (to 1 %), 65 s (back to 3 %)
        assert [s["t_start_s"] for s in steps] == pytest.approx([5.0, 25.0, 65.0])
        assert [s["reference"] for s in steps] == pytest.approx([0.03, 0.01, 0.03])
        assert [s["direction"] for s in steps] == ["contraction", "contraction",
                                                   "elongation"]
        for s in steps:
            assert STEP_KEYS <= set(s)
            assert s["bang_bang_s"] > 0.0 and s["overshoot"] >= 0.0
            # nothing beats the plant at full / zero voltage from the same state
            assert s["transition_s"] is None or s["transition_ratio"] >= 0.99
    cmp = m["comparison"]
    for key in ("energy_ratio", "mean_settling_ratio", "overshoot_max", "transition_ratio",
                "targets"):
        assert key in cmp
    assert cmp["energy_ratio"] == pytest.approx(m["variable"]["energy_J"]
                                                / m["fixed"]["energy_J"])
    assert m["tuning"]["zone_selector"]["hold_after_cooling"] is True
    assert doc["figures"] == ["p6_square.png"]
    assert (out / "p6_square.png").stat().st_size > 10000


def test_p6_values_are_sane(p6_doc):
    _, doc = p6_doc
    m = doc["metrics"]
    for c in ("variable", "fixed"):
        r = m[c]
        assert 0.0 <= r["voltage_min"] <= r["voltage_max"] <= P.V_SAT
        assert r["est_T1_max"] <= r["t_max"] and r["peak_T1"] < 100.0
        assert 25.0 < r["peak_T2"] < r["peak_T1"]
        assert 50.0 < r["energy_J"] < 400.0  # about 1-2.5 W for 75 s
        assert sum(s["energy_J"] for s in r["steps"]) == pytest.approx(r["energy_J"])
        assert 0.0 < r["iae"] < 0.02 * 80.0
    # the tuned variable PID: no larger overshoot, faster settling, near bang-bang
    v, f = m["variable"], m["fixed"]
    assert v["overshoot_max"] <= f["overshoot_max"]
    assert v["mean_settling_s"] < f["mean_settling_s"]
    assert v["unreached_steps"] == 0 and v["transition_ratio_max"] <= 1.2
    assert v["overshoot_max"] < 1e-3  # inside the settling band
