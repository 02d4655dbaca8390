"""sma_ekf.filter.adaptive (issue 14): resistance channel, parameter corrections, NIS monitor.
Exact Jacobians (central differences), strain-only fallback, release of the eps_L
correction after the rest, mismatch alarm."""

from __future__ import annotations

import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest
from sma_ekf.filter.adaptive import AdaptiveEstimator, NisMonitor, chi2_mean_bounds
from sma_ekf.filter import StateEstimator
from sma_plant.model import Actuator, Memory, Parameters, strain
from sma_plant.model.self_sensing import ResistanceSensor

# states, voltages and memories per estimator zone: test_filter.py's Jacobian cases
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_filter import ZONE_CASES  # noqa: E402

P = Parameters.thesis()
FD_STEP = np.array([1e-4, 1e-4, 1e-6, 1e-6, 1e-3, 1e-4, 1e-8])


def _memory(T1: float, sigma: float, xs: float, xt: float) -> Memory:
    rest = Memory.at(P, 25.0, sigma, 1.0, 0.0, sigma / P.D_M + P.eps_L)
    eps = strain(P, sigma, T1, xs, xt, rest)
    return Memory.at(P, T1, sigma, xs, xt, eps)

CORR = {"eps_L": (-8e-4, 1e-6), "rho": (0.03, 1e-6)}


def _est(adapt=("eps_L", "rho")):
    return AdaptiveEstimator(P, adapt=adapt)


@pytest.mark.parametrize("name", list(ZONE_CASES))
def test_both_channel_and_output_jacobians_are_exact(name):
    zone, V, x0, m = ZONE_CASES[name]
    est = _est()
    mem = _memory(*m)
    x = np.array(list(x0) + [CORR["eps_L"][0], CORR["rho"][0]])
    step = np.array(list(FD_STEP) + [CORR["eps_L"][1], CORR["rho"][1]])
    for fn in (est.measurement, est.resistance_measurement):
        y, H = fn(x, mem)
        for j in range(len(x)):
            d = np.zeros(len(x))
            d[j] = step[j]
            dy = (fn(x + d, mem)[0] - fn(x - d, mem)[0]) / (2 * step[j])
            assert dy == pytest.approx(H[0, j], rel=1e-5, abs=1e-12), (fn.__name__, j)
    vals, G = est.outputs(x, mem)
    for j in range(len(x)):
        d = np.zeros(len(x))
        d[j] = step[j]
        dv = (np.array(est.outputs(x + d, mem)[0]) - np.array(est.outputs(x - d, mem)[0])) / (
            2 * step[j])
        assert np.allclose(dv, G[:, j], rtol=1e-5, atol=1e-9), j  # y - noise: rounding
    # the corrections are really in the model: strain + d xi_s, R scaled by 1 + k
    base = StateEstimator(P)
    y0 = base.measurement(np.array(x0), mem)[0]
    assert est.measurement(x, mem)[0] == pytest.approx(y0 + x[7] * x0[2], rel=1e-12)
    r0 = base.outputs(np.array(x0), mem)[0][6]
    assert est.resistance_measurement(x, mem)[0] == pytest.approx(r0 * 1.03, rel=2e-3)


@pytest.mark.parametrize("disc", ["heun", "euler"])
def test_transition_of_the_augmented_state_is_exact(disc):
    zone, V, x0, m = ZONE_CASES["a"]
    est = _est()
    est2 = AdaptiveEstimator(P, adapt=("eps_L", "rho"), discretisation=disc)
    mem = _memory(*m)
    x = np.array(list(x0) + [-5e-4, 0.02])
    xn, F = est2.transition(x, V, zone, mem)
    assert xn[7:].tolist() == x[7:].tolist()  # random walks
    assert np.all(F[7:, :7] == 0) and np.all(F[:7, 7:] == 0)
    assert np.array_equal(F[7:, 7:], np.eye(2))
    assert est.n == 9


def _record(seconds, plant_params=P, v_on=(5.0, 18.0), seed=1):
    plant = Actuator(plant_params, sigma=200.0, h=15.0, noise=True, noise_seed=seed)
    sensor = ResistanceSensor(seed=seed + 1)
    out, v_prev = [], 0.0
    for k in range(int(round(seconds / P.t_s))):
        s = plant.state
        out.append((v_prev, s.strain_measured) + sensor.measure(v_prev, s.r_el))
        v_prev = 1.0 if v_on[0] <= k * P.t_s < v_on[1] else 0.0
        plant.step(v_prev)
    return out


def test_strain_only_fallback_is_todays_filter_bitwise():
    """No correction and no resistance sample: the same numbers as StateEstimator."""
    data = _record(25.0)
    a = StateEstimator(P)
    b = AdaptiveEstimator(P, adapt=())
    c = AdaptiveEstimator(P, adapt=(), use_resistance=False)
    for v, y, r, var in data:
        ea = a.step(v, y)
        eb = b.step(v, y)
        ec = c.step(v, y, resistance=r, resistance_variance=var)
        assert (ea.sigma, ea.h, ea.T1, ea.nis) == (eb.sigma, eb.h, eb.T1, eb.nis)
        assert (ea.sigma, ea.h, ea.T1, ea.nis) == (ec.sigma, ec.h, ec.T1, ec.nis)
        assert math.isnan(eb.nis_resistance) and math.isnan(ec.nis_resistance)


def test_resistance_channel_is_fused_and_consistent_and_stops_cleanly():
    data = _record(30.0)
    est = AdaptiveEstimator(P, adapt=())
    nis_r, n_r = [], 0
    for k, (v, y, r, var) in enumerate(data):
        if k > 4000:  # the channel stops (board without current sensing from here)
            r = var = math.nan
        e = est.step(v, y, resistance=r, resistance_variance=var)
        if math.isfinite(e.nis_resistance):
            n_r += 1
            nis_r.append(e.nis_resistance)
        elif k > 4000:
            assert math.isnan(e.innovation_resistance)
    assert 2000 < n_r <= 2600  # 13 s at 1 V minus the samples after the stop
    assert 0.7 < float(np.mean(nis_r)) < 1.4  # consistent channel
    assert math.isfinite(e.sigma) and abs(e.sigma - 200.0) < 0.5
    d = e.as_dict()
    assert "nis_resistance" in d and "sigma" in d and len(d["covariance"]) == 9


def test_eps_L_correction_is_held_during_the_rest_then_released():
    est = AdaptiveEstimator(P, sigma0=190.0, h0=10.0, adapt=("eps_L",))
    for v, y, r, var in _record(4.0):
        e = est.step(v, y, resistance=r, resistance_variance=var)
    # the rest pinned sigma alone (no split of the sigma0 error onto d_eps_L)
    assert not est.eps_L_released
    assert abs(e.eps_L_correction) < 1e-8 and e.eps_L_correction_std < 1e-6
    assert abs(e.sigma - 200.0) < 0.5
    est2 = AdaptiveEstimator(P, adapt=("eps_L",), p0_adapt={"eps_L": 1e-6})
    for v, y, r, var in _record(14.0, v_on=(1.0, 14.0)):
        e = est2.step(v, y, resistance=r, resistance_variance=var)
    assert est2.eps_L_released
    # a complete austenite transformation (xi -> 0) makes d_eps_L observable: its std
    # falls from the prior's 1e-3 to ~2e-5, and on the nominal wire it stays small
    # (1 s of rest only, learnt only while the law moves at xi <= 0.3: 3.4e-4 measured,
    # 0.9 % of eps_L)
    assert e.xi < 0.01
    assert e.eps_L_correction_std < 1e-4
    assert abs(e.eps_L_correction) < 5e-4


def test_bounds_and_arguments():
    with pytest.raises(ValueError):
        AdaptiveEstimator(P, adapt=("nope",))
    with pytest.raises(ValueError):
        AdaptiveEstimator(P, adapt_bounds={"eps_L": (0.1, 0.2)})
    with pytest.raises(ValueError):
        AdaptiveEstimator(P, r_resistance_model=-1.0)
    est = AdaptiveEstimator(P, adapt=("rho",), adapt_bounds={"rho": (-0.01, 0.01)})
    est._kf.x[est.idx["rho"]] = 0.5
    est._guard()
    assert est.x[est.idx["rho"]] == 0.01


def test_nis_monitor_alarms_only_on_persistent_inconsistency():
    lo, hi = chi2_mean_bounds(200)
    assert lo == pytest.approx(0.814, abs=2e-3) and hi == pytest.approx(1.205, abs=2e-3)
    rng = random.Random(3)
    m = NisMonitor("strain", window=200, hold=1000)
    for _ in range(20000):
        assert not m.add(rng.gauss(0.0, 1.0) ** 2)  # consistent: never an alarm
    bad = NisMonitor("strain", window=200, hold=1000)
    states = [bad.add(4.0 * rng.gauss(0.0, 1.0) ** 2) for _ in range(1500)]
    assert not any(states[:1100]) and states[-1]
    assert "strain channel" in bad.reason(0.005) and "too large" in bad.reason(0.005)
    assert bad.add(math.nan)  # NaN is not a sample
    for _ in range(400):
        bad.add(rng.gauss(0.0, 1.0) ** 2)
    assert not bad.alarm


def test_mismatch_reported_by_the_estimator_on_a_wrong_noise_model():
    """The plant's noise 4x the estimator's variance: the strain channel's windowed test
    alarms within a few seconds and says why."""
    plant = Actuator(P, noise=True, noise_seed=4, noise_variance=2e-7)
    est = AdaptiveEstimator(P, adapt=(), nis_window=200, nis_hold=400)
    for _ in range(1200):
        e = est.step(0.0, plant.state.strain_measured)
        plant.step(0.0)
    assert "strain" in e.mismatch
    assert "strain channel" in est.mismatch_reasons()[0]
