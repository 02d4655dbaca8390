"""The physical limits of a step (sma_controller.control.ideal): the ideal policy, the truth
estimator, the beat check, and their use in P6 (issue 15)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sma_controller.control import ideal
from sma_controller.experiments import protocols_control as pc
from sma_controller.control.pid import VariablePid, VariablePidOptions
from sma_controller.control.reference import Square
from sma_controller.control.zones import ControlZone, lowpass_alpha
from sma_plant.model import Actuator, Parameters

P = Parameters.thesis()
DT = P.t_s


def test_truth_estimator_gives_the_fixed_pid_bitwise_the_traces_of_the_ekf_loop():
    # the fixed PID reads the measured strain only: the estimate cannot change its voltage
    ref = Square(period=16.0, time_high=8.0, low=0.01, high=0.03, delay=1.0)
    runs = [pc.run_controller("fixed", ref, 35.0, 18.0, P, 2, estimator=e, bang_bang=False)
            for e in ("ekf", "truth")]
    for key in ("voltage", "true_strain", "true_T1", "reference"):
        assert np.array_equal(runs[0]["traces"][key], runs[1]["traces"][key]), key
    assert runs[0]["energy_J"] == runs[1]["energy_J"]
    with pytest.raises(ValueError, match="estimator"):
        pc.run_controller("fixed", ref, 35.0, 1.0, P, 2, estimator="kalman")


def test_hold_voltage_is_dead_beat_on_t1():
    plant = Actuator(P, sigma=200.0, h=20.0, noise=False)
    for _ in range(800):  # 4 s at 1 V: austenite, ~80 degC
        plant.step(1.0)
    target = plant.state.T1 - 0.5
    for _ in range(600):  # 0 V until T1 <= target, then the hold
        s = plant.step(ideal.hold_voltage(plant, target))
    assert s.T1 == pytest.approx(target, abs=0.01)
    assert 0.0 < s.voltage <= P.V_SAT
    # far below the target the law saturates, far above it gives 0 V
    assert ideal.hold_voltage(plant, target + 50.0) == P.V_SAT
    assert ideal.hold_voltage(plant, target - 50.0) == 0.0


@pytest.fixture(scope="module")
def ideal_run():
    ref = Square(period=24.0, time_high=12.0, low=0.01, high=0.03, delay=1.0)
    run = pc.run_controller("ideal", ref, 35.0, 37.0, P, 1, ideal=True)
    return run, pc.controller_metrics(run, 1.0, P)


def test_the_ideal_run_is_its_own_limit(ideal_run):
    run, m = ideal_run
    steps = m["steps"]
    assert [s["direction"] for s in steps] == ["contraction", "contraction", "elongation"]
    for s in steps:
        # the per-step limit from the same state is the run itself (same policy, same state)
        assert s["energy_J"] == pytest.approx(s["ideal_energy_J"], rel=1e-9, abs=1e-9)
        # reaches r with the bang-bang voltage: the same transition time
        assert s["transition_s"] == pytest.approx(s["bang_bang_s"], abs=DT + 1e-9)
        assert s["overshoot"] <= ideal.OVERSHOOT_MAX
        assert s["settling_time_s"] is not None
    # contractions use the overshoot allowance (cheaper hold on the martensite branch)
    assert [s["ideal_overshoot_delta"] for s in steps] == [0.0009, 0.0009, 0.0]
    assert m["energy_ratio_ideal"] == pytest.approx(1.0, abs=1e-9)
    a = run["traces"]
    assert a["voltage"].min() >= 0.0 and a["voltage"].max() <= P.V_SAT
    # the hold after the 3 -> 1 % contraction: below the martensite start (return branch)
    t_cool = P.martensite_window(200.0)[0]
    k = int(round(24.0 / DT))
    assert a["true_T1"][k] < t_cool


def test_ideal_step_tries_the_overshoot_candidates():
    plant = Actuator(P, sigma=200.0, h=35.0, noise=False)
    out = ideal.ideal_step(plant, 0.03, 15.0)
    assert set(out["candidates_J"]) == {"0.0", "0.0009"}
    assert out["energy_J"] == min(out["candidates_J"].values())
    assert plant.state.tick == 0  # the caller's plant is untouched
    fixed = ideal.ideal_step(plant, 0.03, 15.0, overshoot=0.0)
    assert fixed["candidates_J"] is None and fixed["delta"] == 0.0
    assert fixed["energy_J"] == pytest.approx(out["candidates_J"]["0.0"])
    # an elongation has no overshoot to choose
    assert ideal.ideal_step(plant, 0.06, 1.0)["delta"] == 0.0


def test_beats_ideal():
    assert not ideal.beats_ideal(100.0, 100.5)  # within the tolerance
    assert ideal.beats_ideal(95.0, 100.0)
    # a controller that overshoots beyond the target may hold colder: not a bound for it
    assert not ideal.beats_ideal(95.0, 100.0, overshoot=2e-3)


@pytest.mark.timeout(400)
def test_p6_reports_the_ideal_and_nothing_beats_it(tmp_path):
    from sma_controller.experiments import runner as experiment
    import json

    rc = experiment.main(["p6", "--reference", "square", "--delay", "5", "--duration", "50",
                          "--seed", "3", "--sigma", "250", "--h", "20",
                          "--controllers", "variable,ideal", "--no-plots",
                          "--out", str(tmp_path)])
    assert rc == 0
    m = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    assert m["sigma"] == 250.0 and m["h"] == 20.0 and "fixed" not in m
    assert "comparison" not in m
    for c in ("variable", "ideal"):
        r = m[c]
        assert r["energy_J"] > 0.0 and r["settling_band"] == pc.SETTLING_BAND
        for s in r["steps"]:
            for key in ("settling_time_s", "transition_s", "bang_bang_s", "overshoot",
                        "ideal_energy_J", "energy_ratio", "steady_error"):
                assert key in s
        assert r["beats_ideal_steps"] == 0
        assert r["energy_ratio_ideal"] >= 1.0 - ideal.BEAT_TOLERANCE
    with pytest.raises(SystemExit):
        experiment.main(["p6", "--controllers", "variable,pid", "--out", str(tmp_path)])


def test_return_across_zones_stops_the_elongation_at_r_in_zone_b():
    est = type("E", (), dict(T1=70.0, T2=60.0, sigma=200.0, h=35.0, xi=0.12, strain=0.0099,
                             r_el=0.29))
    H, B = ControlZone.H, ControlZone.B

    def run(options):
        pid = VariablePid(P, options=options)
        pid.update(ControlZone.A, -1e-3, est)
        # h entered at r - 9e-4 with the contraction overshoot of 8e-4 done: the return
        pid.update(H, 9e-4, est)
        assert pid.status().mode == "approach"
        out = [pid.update(B, 5e-4, est)]  # the selector leaves h for b during the return
        out.append(pid.update(B, 1e-5, est))  # r reached (within approach_tolerance)
        out.append(pid.update(B, 1e-5, est))
        modes = pid.status().mode
        out.append(pid.update(H, 0.0, est))  # back in h: the same hold
        return out, modes, pid

    (v0, v1, v2, v3), mode, pid = run(VariablePidOptions())
    assert v0 == 0.0 and v1 > 0.0 and mode == "hold"
    assert v2 == pytest.approx(v1) and v3 == pytest.approx(v1, rel=1e-6)
    # P6 tuning: zone b's PID (idle until e < 0)
    (w0, w1, _, _), mode, _ = run(VariablePidOptions.p6())
    assert w0 == 0.0 and w1 == 0.0 and mode == "idle"


def test_measured_guard_ends_the_approach_when_the_estimate_lags():
    est = type("E", (), dict(T1=80.0, T2=60.0, sigma=200.0, h=35.0, xi=0.2, strain=0.0105,
                             r_el=0.29))
    H = ControlZone.H

    def heat_after(options, measured_error):
        pid = VariablePid(P, options=options)
        pid.update(ControlZone.A, -5e-4, est)
        # in h, the estimate says 5e-4 short of r - 8e-4; the measurement says past it
        return pid.update(H, 3e-4, est, measured_error=measured_error)

    assert heat_after(VariablePidOptions(), 3e-4) == P.V_SAT  # both agree: go on
    assert heat_after(VariablePidOptions(), 1.2e-3) < P.V_SAT  # measured past: stop
    assert heat_after(VariablePidOptions(measured_guard=0.0, measured_clamp=0.0),
                      1.2e-3) == P.V_SAT
    assert heat_after(VariablePidOptions.p6(), 1.2e-3) == P.V_SAT
    with pytest.raises(ValueError, match="measured_guard"):
        VariablePidOptions(measured_guard=-1e-4)


def test_measured_guard_reads_the_low_passed_difference_to_the_estimate():
    est = type("E", (), dict(T1=80.0, T2=60.0, sigma=200.0, h=35.0, xi=0.2, strain=0.0105,
                             r_el=0.29))
    H, A = ControlZone.H, ControlZone.A
    dt = P.t_s

    def approach(options, measured):
        """Ticks at the ceiling in h while the estimate says 3e-4 short of r - 6e-4."""
        pid = VariablePid(P, options=options)
        pid.update(A, -5e-4, est, measured_error=-5e-4)  # the filter starts: no bias
        out = []
        for em in measured:
            out.append(pid.update(H, 3e-4, est, measured_error=em))
        return out

    # a noise spike of the measurement (1e-3 past the estimate for 3 ticks) does not end
    # the approach; with the raw measured error (cut-off inf) it does
    spike = [3e-4] * 5 + [1.3e-3] * 3 + [3e-4] * 5
    assert approach(VariablePidOptions(), spike) == [P.V_SAT] * len(spike)
    raw = approach(VariablePidOptions(measured_cutoff_hz=math.inf), spike)
    assert raw[:5] == [P.V_SAT] * 5 and raw[5] < P.V_SAT
    # a lasting bias of 1e-3 (the estimate lags) ends it once e + LP - g reaches
    # delta - tol (6e-4 - 2e-5), i.e. LP >= 4.3e-4 of the 1e-3
    n = int(math.ceil(math.log(1.0 - 4.3e-4 / 1e-3) / math.log(1.0 - lowpass_alpha(2.0, dt))))
    out = approach(VariablePidOptions(), [1.3e-3] * (n + 5))
    first_stop = next(i for i, v in enumerate(out) if v < P.V_SAT)
    assert abs(first_stop - (n - 1)) <= 1 and 0.03 < n * dt < 0.08
    with pytest.raises(ValueError, match="measured_cutoff_hz"):
        VariablePidOptions(measured_cutoff_hz=0.0)


def test_measured_clamp_keeps_the_error_within_g_of_the_measurement():
    # issue 15: a warm wire's estimate lags a fast contraction; in the hold the lagging
    # estimate says "too long" (e < 0) while the measurement says past r (e_m > 0)
    est = type("E", (), dict(T1=72.0, T2=60.0, sigma=200.0, h=5.0, xi=0.2, strain=0.0105,
                             r_el=0.29))
    H = ControlZone.H

    def hold(options, e, em, ticks=200):
        """``ticks`` in the hold with the estimated error ``e`` and the measured ``em``
        (a lasting bias: the guard's and the clamp's low-pass has passed it, 1 s at
        2 Hz)."""
        pid = VariablePid(P, options=options)
        pid.update(ControlZone.B, 0.0, est, measured_error=0.0)  # h entered from b, at r
        pid.update(H, 0.0, est, measured_error=0.0)
        for _ in range(ticks):
            v = pid.update(H, e, est, measured_error=em)
        return pid, v

    off = VariablePidOptions(measured_clamp=0.0)
    on = VariablePidOptions()
    assert on.measured_clamp == 4e-4
    pid_off, v_off = hold(off, -1e-3, 1e-3)
    pid_on, v_on = hold(on, -1e-3, 1e-3)
    assert v_off > 0.5  # the lagging estimate heats the wire on
    assert v_on < v_off and v_on < 0.2  # clamped to e_m - G = +6e-4: too short, cool
    assert pid_on._clamped_error(-1e-3) == pytest.approx(1e-3 - 4e-4, rel=1e-4)
    assert pid_on._clamped_error(2e-3) == pytest.approx(1e-3 + 4e-4, rel=1e-4)
    # within G of the measurement (the nominal wire): the estimate's error, unchanged
    assert hold(on, -1e-4, 1e-4)[1] == hold(off, -1e-4, 1e-4)[1]
    # a noise excursion of the measurement (one tick) is not a bias: barely clamped
    assert hold(on, -1e-3, 1e-3, ticks=1)[1] > 0.9 * v_off
    # no measured error (or a non-finite one): no clamp
    pid = VariablePid(P, options=on)
    pid.update(H, -1e-3, est, measured_error=math.nan)
    assert pid._clamped_error(-1e-3) == -1e-3
    assert VariablePidOptions.p6().measured_clamp == 0.0
    assert VariablePidOptions.thesis().measured_clamp == 0.0
    with pytest.raises(ValueError, match="measured_clamp"):
        VariablePidOptions(measured_clamp=-1e-4)
