"""Tests of the closed-loop composition (sma_controller.experiments.loop) and of the P3-P5 protocol
tools (sma_controller.experiments.protocols_ekf) that the estimator's figures come from.

They live with the estimator's tests because they check the estimator's timing contract
(GRAPH.md: it predicts with voltage(k-1) and the zone of tick k-1, updates with strain(k));
they need sma_controller on the path (as the workspace's test command has it)."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest
from sma_controller.experiments.loop import ClosedLoop, ErrorController, TraceRecorder
from sma_controller.control.pid import FixedPid
from sma_controller.experiments.protocols_ekf import (
    _chi2_bounds_1,
    _chi2_bounds_mean,
    case_metrics,
    nis_statistics,
    p5_cases,
    pulse_schedule,
    run_cases,
)
from sma_controller.control.reference import Square
from sma_controller.control.zones import ZoneSelector
from sma_ekf.filter import StateEstimator
from sma_plant.model import Actuator, Parameters

P = Parameters.thesis()


class SpyPlant:
    """Sample k has strain 0.05 + k * 1e-6; records the voltages it is given."""

    def __init__(self):
        self.k = 0
        self.applied = []

    @property
    def state(self):
        return SimpleNamespace(strain_measured=0.05 + self.k * 1e-6, k=self.k)

    def step(self, v, dt=0.005):
        self.applied.append(v)
        self.k += 1


class SpyEstimator:
    dt = 0.005

    def __init__(self):
        self.calls = []

    def step(self, v, y, zone=None):
        self.calls.append((v, y, zone))
        return SimpleNamespace(T1=60.0, sigma=200.0, xi=0.5, xi_s=0.5, zone=len(self.calls) % 4,
                               strain=y)


class RampController:
    def __init__(self):
        self.n = 0

    def command(self, t, reference, strain, zone, estimate):
        self.n += 1
        return (self.n % 10) / 10.0


def test_tick_order_estimator_predicts_with_previous_voltage():
    plant, est, ctl = SpyPlant(), SpyEstimator(), RampController()
    loop = ClosedLoop(plant, est, ctl)
    recs = [loop.tick() for _ in range(25)]
    for k, rec in enumerate(recs):
        v_prev, y, zone = est.calls[k]
        assert y == pytest.approx(0.05 + k * 1e-6)  # strain(k), not strain(k-1)
        assert v_prev == (0.0 if k == 0 else recs[k - 1].voltage)  # voltage(k-1)
        assert zone is None  # the estimator picks its own zone by default
        assert plant.applied[k] == rec.voltage  # the plant holds voltage(k) over [k, k+1)
        assert rec.t == pytest.approx(k * 0.005)


def test_tick_order_zone_of_previous_tick_and_delay():
    plant, est, ctl = SpyPlant(), SpyEstimator(), RampController()
    zs = ZoneSelector(P)
    ref = Square(period=0.1, time_high=0.05, low=0.01, high=0.03, delay=0.05)
    loop = ClosedLoop(plant, est, ctl, ref, zs, estimator_zone_from_selector=True)
    tz = []
    recs = []
    for _ in range(40):
        recs.append(loop.tick())
        tz.append(int(zs.transformation_zone))
    for k in range(40):
        zone_in = est.calls[k][2]
        assert zone_in == (0 if k == 0 else tz[k - 1])  # the selector's zone of tick k-1
        # no voltage and no controller call before the reference's delay
        if recs[k].t < 0.05 - 1e-9:
            assert recs[k].voltage == 0.0 and not recs[k].reference_active
    assert ctl.n == sum(1 for r in recs if r.reference_active)


def test_loop_with_real_objects_is_deterministic():
    def run():
        plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=7)
        est = StateEstimator(P, sigma0=205.0)
        ref = Square(period=4.0, time_high=2.0, low=0.02, high=0.03, delay=1.0)
        loop = ClosedLoop(plant, est, ErrorController(FixedPid.from_params(P)), ref,
                          ZoneSelector(P))
        return loop.run(6.0, TraceRecorder()).arrays()

    a, b = run(), run()
    assert len(a["t"]) == 1200
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    assert np.all(a["voltage"][a["t"] < 1.0 - 1e-9] == 0.0)
    assert np.max(a["voltage"]) > 0.5


def test_chi2_bounds():
    lo, hi = _chi2_bounds_1(0.95)
    assert lo == pytest.approx(0.000982, rel=1e-3)
    assert hi == pytest.approx(5.0239, rel=1e-4)
    wlo, whi = _chi2_bounds_mean(200)
    # chi2(200) quantiles 162.728 and 241.058, divided by 200
    assert wlo == pytest.approx(0.81364, rel=2e-3)
    assert whi == pytest.approx(1.20529, rel=2e-3)


def test_nis_statistics_consistent_and_inconsistent():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(200_000) ** 2
    s = nis_statistics(x)
    assert s["inside_95"] == pytest.approx(0.95, abs=0.003)
    assert s["mean"] == pytest.approx(1.0, abs=0.01)
    assert s["window_inside_95"] > 0.9
    over = nis_statistics(4.0 * x)  # an overconfident filter: S four times too small
    assert over["inside_95"] < 0.8 and over["window_inside_95"] < 0.05
    with_nan = nis_statistics(np.concatenate([x[:1000], [math.nan] * 10]))
    assert with_nan["samples"] == 1000


def test_pulse_schedule_completes_each_transformation():
    pulses = pulse_schedule(P, 200.0, 35.0, start=5.0, duration=80.0)
    assert len(pulses) >= 2
    assert pulses[0][0] == pytest.approx(5.0)
    plant = Actuator(P, sigma=200.0, h=35.0, noise=False)
    xi_min, xi_max_after, T1_max = 1.0, 0.0, 0.0
    for k in range(int(80.0 / P.t_s)):
        t = k * P.t_s
        on = any(a - 1e-9 <= t < b - 1e-9 for a, b in pulses)
        s = plant.step(1.0 if on else 0.0)
        T1_max = max(T1_max, s.T1)
        if pulses[0][1] < t < pulses[1][0]:
            xi_max_after = max(xi_max_after, s.xi)
        if pulses[0][0] <= t < pulses[1][0]:
            xi_min = min(xi_min, s.xi)
    assert xi_min == 0.0  # fully austenitic
    assert xi_max_after == pytest.approx(1.0)  # back to fully martensitic before the next
    assert T1_max < P.austenite_window(200.0)[1] + 5.5  # no overheating


def test_shortened_p5_case_metrics(tmp_path):
    """A 40 s P5 case 3 (10 s conditioning) end to end: metrics.json, plots, keys."""
    spec = p5_cases(delay=10.0, duration=40.0)[2]
    doc = run_cases([spec], out=tmp_path, plots=True, progress=False)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    assert saved["cases"][0]["name"] == "p5_case3"
    c = doc["cases"][0]
    for key in ("sigma_err", "h_err"):
        assert set(c[key]) == {"mean", "std", "max_abs"}
    assert c["transient_s"] == pytest.approx(30.0)
    assert c["inputs"]["sigma0f"] == 180.0 and c["inputs"]["h0f"] == 5.0
    # the wrong initial load (-20 MPa) is corrected during the 10 s of conditioning
    assert abs(c["sigma_err"]["mean"]) < 0.5
    assert c["nis_inside_95"] > 0.9
    # finite, or None (NaN in plain JSON: no zone-1 sample after the transient)
    assert c["T1_err_zone_a_max_abs"] is None or math.isfinite(c["T1_err_zone_a_max_abs"])
    for f in c["plots"]:
        assert (tmp_path / f).stat().st_size > 10_000


def test_case_metrics_on_synthetic_traces():
    n = 1000
    t = np.arange(n) * 0.005
    a = {"t": t, "true_sigma": np.full(n, 200.0), "est_sigma": 200.0 + np.where(t < 1.0, 5.0, 0.1),
         "true_h": np.full(n, 15.0), "est_h": np.full(n, 15.5),
         "true_zone": np.where(t > 3.0, 1, 0), "est_prediction_zone": np.where(t > 3.0, 1, 0),
         "true_T1": np.full(n, 80.0), "est_T1": np.where(t > 4.0, 82.0, 80.5),
         "true_T2": np.full(n, 60.0), "est_T2": np.full(n, 60.25),
         "true_xi": np.zeros(n), "est_xi": np.zeros(n), "true_strain": np.zeros(n),
         "est_strain": np.zeros(n), "est_nis": np.ones(n)}
    m = case_metrics(a, transient=1.0)
    assert m["sigma_err"]["mean"] == pytest.approx(0.1)
    assert m["sigma_err"]["max_abs"] == pytest.approx(0.1)
    assert m["h_err"]["mean"] == pytest.approx(0.5)
    assert m["T1_err_zone_a_max_abs"] == pytest.approx(2.0)
    assert m["T2_err_zone_a_max_abs"] == pytest.approx(0.25)
    assert m["zone_agreement"] == 1.0


def test_wrong_start_at_low_h_stays_consistent_with_the_underweighting():
    """The P5 sweep case 200 MPa, h 5 started at h 20 / 220 MPa (noise seed 1), through
    the first actuation (120 s conditioning, then the square): with the plain EKF update
    h converged 6.7 standard deviations off after the first transformation and the
    silicone temperature error reached 0.53 K (the thesis: 0.38 K in zone a); the
    underweighting (the default) keeps h inside 3 standard deviations and T2 within the
    thesis there. (170 s of the 600 s case.)"""
    from sma_controller.experiments.protocols_ekf import run_case, sweep_cases

    spec = [c for c in sweep_cases(sigmas=(200.0,), hs=(5.0,))
            if c.name == "sweep_s200_h5_h+15_s+20"][0]
    spec.duration = 170.0
    a = run_case(spec, P)
    w = (a["t"] >= 140.0) & (a["t"] <= 170.0)
    z_h = np.abs(a["est_h"] - a["true_h"])[w] / np.sqrt(a["var_h"][w])
    assert z_h.max() < 3.0
    zone_a = w & (a["true_zone"] == 1)
    assert zone_a.any()
    assert np.abs(a["est_T2"] - a["true_T2"])[zone_a].max() < 0.38
