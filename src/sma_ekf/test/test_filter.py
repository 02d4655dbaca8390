"""Tests of sma_ekf.filter: Jacobian, model identity with the plant, convergence,
covariance, input checks, NIS. Shortened protocols: the whole file runs in a few seconds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sma_ekf.filter import (
    EST_ZONE_A,
    EST_ZONE_B,
    EST_ZONE_C,
    EST_ZONE_NONE,
    INTERNAL_STATE,
    REPORTED_STATE,
    EstimatorDivergence,
    StateEstimator,
    estimator_zone,
    estimator_zone_of_plant_zone,
)
from sma_plant.model import (
    ZONE_AUSTENITE,
    ZONE_CONSTANT_STRESS_MARTENSITE,
    ZONE_NONE,
    ZONE_OVERLAP_COOLING_LOADING,
    ZONE_OVERLAP_COOLING_UNLOADING,
    ZONE_OVERLAP_HEATING_LOADING,
    ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE,
    Actuator,
    Memory,
    Parameters,
    strain,
)

P = Parameters.thesis()

# Representative states (x in INTERNAL_STATE order), voltage and memory per estimator zone:
# a: heating through the austenite transformation; b: cooling through the stress-induced
# martensite one; c: thermal martensite below sigma_F_cr; none: free heating.
ZONE_CASES = {
    "none": (EST_ZONE_NONE, 1.0, [60.0, 50.0, 1.0, 0.0, 200.0, 15.0, 1e-5],
             (60.0, 200.0, 1.0, 0.0)),
    "a": (EST_ZONE_A, 1.0, [80.0, 60.0, 0.6, 0.01, 200.0, 15.0, -2e-5],
          (77.0, 200.0, 0.98, 0.02)),
    "b": (EST_ZONE_B, 0.2, [65.0, 60.0, 0.4, 0.01, 200.0, 8.0, 3e-5],
          (71.0, 200.0, 0.02, 0.02)),
    "c": (EST_ZONE_C, 0.0, [40.0, 38.0, 0.3, 0.2, 120.0, 30.0, 0.0],
          (46.0, 120.0, 0.25, 0.1)),
}
# typical magnitudes of the internal states, to scale the finite-difference tolerances
SCALE = np.array([10.0, 10.0, 0.1, 0.1, 10.0, 5.0, 1e-4])
FD_STEP = np.array([1e-4, 1e-4, 1e-6, 1e-6, 1e-3, 1e-4, 1e-8])


def _memory(T1: float, sigma: float, xs: float, xt: float) -> Memory:
    # a memory that is a consistent state of the law (its strain from a rest state)
    rest = Memory.at(P, 25.0, sigma, 1.0, 0.0, sigma / P.D_M + P.eps_L)
    eps = strain(P, sigma, T1, xs, xt, rest)
    return Memory.at(P, T1, sigma, xs, xt, eps)


@pytest.mark.parametrize("disc", ["heun", "euler"])
@pytest.mark.parametrize("name", list(ZONE_CASES))
def test_jacobian_matches_central_differences(name, disc):
    zone, V, x, m = ZONE_CASES[name]
    est = StateEstimator(P, discretisation=disc)
    mem = _memory(*m)
    x = np.array(x)
    xn, F = est.transition(x, V, zone, mem)
    Fn = np.zeros_like(F)
    for j in range(len(x)):
        d = np.zeros(len(x))
        d[j] = FD_STEP[j]
        Fn[:, j] = (est.transition(x + d, V, zone, mem)[0]
                    - est.transition(x - d, V, zone, mem)[0]) / (2.0 * FD_STEP[j])
    # entries are compared relative to themselves and to the scale of their row/column
    atol = 1e-6 * np.outer(SCALE, 1.0 / SCALE)
    assert np.allclose(F, Fn, rtol=1e-3, atol=atol), np.max(np.abs(F - Fn) / (atol + np.abs(Fn)))
    # and the Jacobian is not trivially the identity where the zone transforms
    if zone != EST_ZONE_NONE:
        assert abs(F[2, 0]) + abs(F[3, 0]) > 1e-6


@pytest.mark.parametrize("name", list(ZONE_CASES))
def test_measurement_and_output_jacobians(name):
    zone, V, x, m = ZONE_CASES[name]
    est = StateEstimator(P)
    mem = _memory(*m)
    x = np.array(x)
    y, H = est.measurement(x, mem)
    vals, G = est.outputs(x, mem)
    assert len(vals) == len(REPORTED_STATE) == G.shape[0]
    for j in range(len(x)):
        d = np.zeros(len(x))
        d[j] = FD_STEP[j]
        dy = (est.measurement(x + d, mem)[0] - est.measurement(x - d, mem)[0]) / (2 * FD_STEP[j])
        assert dy == pytest.approx(H[0, j], rel=1e-5, abs=1e-12)
        dv = (np.array(est.outputs(x + d, mem)[0]) - np.array(est.outputs(x - d, mem)[0])) / (
            2 * FD_STEP[j])
        assert np.allclose(dv, G[:, j], rtol=1e-5, atol=1e-12)


def test_zone_mapping_is_model_md_8():
    assert estimator_zone_of_plant_zone(ZONE_AUSTENITE) == EST_ZONE_A
    assert estimator_zone_of_plant_zone(ZONE_STRESS_MARTENSITE) == EST_ZONE_B
    assert estimator_zone_of_plant_zone(ZONE_THERMAL_MARTENSITE) == EST_ZONE_C
    assert estimator_zone_of_plant_zone(ZONE_OVERLAP_COOLING_UNLOADING) == EST_ZONE_C
    for z in (ZONE_NONE, ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_OVERLAP_COOLING_LOADING,
              ZONE_OVERLAP_HEATING_LOADING):
        assert estimator_zone_of_plant_zone(z) == EST_ZONE_NONE
    # heating at 200 MPa inside the austenite window, cooling inside the martensite one
    assert estimator_zone(P, 80.0, 200.0, 1.0, 0.0, 1.0, 0.0) == EST_ZONE_A
    assert estimator_zone(P, 80.0, 200.0, -1.0, 0.0, 1.0, 0.0) == EST_ZONE_NONE
    assert estimator_zone(P, 65.0, 200.0, -1.0, 0.0, 0.2, 0.0) == EST_ZONE_B
    assert estimator_zone(P, 40.0, 100.0, -1.0, 0.0, 0.2, 0.0) == EST_ZONE_C


def _pulse(t: float) -> float:
    return 1.0 if 2.0 <= t < 15.0 else 0.0


def test_prediction_is_the_plant_model():
    """From the true state, with no measurement, the estimator's own prediction follows the
    plant exactly through a full heating and cooling cycle (same equations, same scheme,
    same zone logic and memory)."""
    plant = Actuator(P, sigma=200.0, h=15.0, noise=False)
    est = StateEstimator(P, sigma0=200.0, h0=15.0)
    v_prev = 0.0
    zones = set()
    for k in range(int(45.0 / P.t_s)):
        st = plant.state
        e = est.predict_only(v_prev)
        assert e.stale and math.isnan(e.nis)
        assert e.T1 == pytest.approx(st.T1, abs=1e-9)
        assert e.T2 == pytest.approx(st.T2, abs=1e-9)
        assert e.xi_s == pytest.approx(st.xi_s, abs=1e-9)
        assert e.strain == pytest.approx(st.strain, abs=1e-12)
        assert e.r_el == pytest.approx(st.r_el, abs=1e-12)
        assert e.prediction_zone == estimator_zone_of_plant_zone(st.zone)
        zones.add(e.prediction_zone)
        v_prev = _pulse(k * P.t_s)
        plant.step(v_prev)
    assert zones == {EST_ZONE_NONE, EST_ZONE_A, EST_ZONE_B}


def _run_open_loop(est: StateEstimator, plant: Actuator, seconds: float, pulse) -> list:
    out = []
    v_prev = 0.0
    for k in range(int(round(seconds / P.t_s))):
        st = plant.state
        e = est.step(v_prev, st.strain_measured)
        out.append((st, e))
        v_prev = pulse(k * P.t_s)
        plant.step(v_prev)
    return out


def test_open_loop_tracks_and_sigma_converges_from_offset():
    """Shortened P3: 10 s at rest, one 13 s pulse, cooling; the filter starts 10 MPa and
    5 W/(m^2 K) off."""
    plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=3)
    est = StateEstimator(P, sigma0=210.0, h0=20.0)
    run = _run_open_loop(est, plant, 45.0, lambda t: 1.0 if 10.0 <= t < 23.0 else 0.0)
    # sigma converges during the conditioning at rest (strain sees sigma / D_M)
    st, e = run[int(10.0 / P.t_s) - 1]
    assert abs(e.sigma - 200.0) < 0.2
    sig_err = np.array([e.sigma - 200.0 for _, e in run[int(10.0 / P.t_s):]])
    assert np.max(np.abs(sig_err)) < 0.5
    T1_err = np.array([e.T1 - st.T1 for st, e in run])
    assert np.max(np.abs(T1_err)) < 1.0
    xi_err = np.array([e.xi - st.xi for st, e in run])
    assert np.max(np.abs(xi_err)) < 0.03
    # h is corrected by the transformations
    assert abs(run[-1][1].h - 15.0) < 1.0
    # the filter's own uncertainty of sigma shrank from 20 MPa to well below 0.5 MPa
    assert run[-1][1].std["sigma"] < 0.5
    nis = np.array([e.nis for _, e in run])
    inside = np.mean((nis > 0.000982) & (nis < 5.024))
    assert inside > 0.9


def test_covariance_stays_symmetric_positive_definite():
    plant = Actuator(P, sigma=180.0, h=5.0, noise=True, noise_seed=5)
    est = StateEstimator(P, sigma0=195.0, h0=10.0)
    v_prev = 0.0
    for k in range(int(30.0 / P.t_s)):
        e = est.step(v_prev, plant.state.strain_measured)
        if k % 100 == 0:
            Pi = est.P
            assert np.array_equal(Pi, Pi.T)
            np.linalg.cholesky(Pi)  # raises if not positive definite
            d = 1.0 / np.sqrt(np.diag(Pi))  # scale-free test: the correlation matrix
            assert np.min(np.linalg.eigvalsh(Pi * np.outer(d, d))) > 0.0
            C = e.covariance
            assert C.shape == (9, 9)
            assert np.allclose(C, C.T)
            assert np.min(np.linalg.eigvalsh(C)) > -1e-12 * np.max(np.abs(C))
            assert 0.0 <= e.xi_s <= 1.0 and 0.0 <= e.xi_t <= 1.0 and e.xi <= 1.0
            assert e.h >= est.h_floor
        v_prev = 1.0 if 3.0 <= k * P.t_s < 16.0 else 0.0
        plant.step(v_prev)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_input_is_refused_and_changes_nothing(bad):
    est = StateEstimator(P)
    est.step(0.0, 0.0555)
    x, Pm, tick = est.x, est.P, est.tick
    with pytest.raises(ValueError):
        est.step(bad, 0.0555)
    with pytest.raises(ValueError):
        est.step(0.5, bad)
    with pytest.raises(ValueError):
        est.predict_only(bad)
    assert np.array_equal(est.x, x) and np.array_equal(est.P, Pm) and est.tick == tick
    with pytest.raises(ValueError):
        est.step(0.5, 0.0555, zone=7)
    e = est.step(0.0, 0.0555)
    assert all(math.isfinite(getattr(e, q)) for q in REPORTED_STATE)


def test_divergence_keeps_previous_estimate(monkeypatch):
    est = StateEstimator(P)
    est.step(0.0, 0.0555)
    x = est.x

    def broken(*a, **k):
        raise ZeroDivisionError("boom")

    monkeypatch.setattr(est, "transition", broken)
    with pytest.raises(EstimatorDivergence):
        est.step(0.0, 0.0555)
    assert np.array_equal(est.x, x)


def test_nis_is_innovation_squared_over_its_variance():
    est = StateEstimator(P, sigma0=205.0)
    plant = Actuator(P, sigma=200.0, noise=True, noise_seed=11)
    for _ in range(20):
        plant.step(0.0)
        est.step(0.0, plant.state.strain_measured)
    # one step by hand: prediction, then S = H P- H^T + R
    kf_x, kf_P, mem = est.x, est.P, est.memory.copy()
    x_pred, F = est.transition(kf_x, 0.0, EST_ZONE_NONE, mem)
    P_pred = F @ kf_P @ F.T + est.Q_none
    y_pred, H = est.measurement(x_pred, mem)
    plant.step(0.0)
    y = plant.state.strain_measured
    e = est.step(0.0, y)
    S = float((H @ P_pred @ H.T)[0, 0]) + est.R
    assert e.innovation == pytest.approx(y - y_pred, rel=1e-9, abs=1e-15)
    assert e.innovation_variance == pytest.approx(S, rel=1e-9)
    assert e.nis == pytest.approx((y - y_pred) ** 2 / S, rel=1e-9)


def test_filterpy_update_gives_the_same_numbers():
    plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=2)
    a = StateEstimator(P, sigma0=205.0)
    b = StateEstimator(P, sigma0=205.0, use_filterpy_update=True)
    v_prev = 0.0
    for k in range(int(12.0 / P.t_s)):
        y = plant.state.strain_measured
        ea, eb = a.step(v_prev, y), b.step(v_prev, y)
        v_prev = 1.0 if k * P.t_s >= 2.0 else 0.0
        plant.step(v_prev)
    assert np.allclose(a.x, b.x, rtol=1e-9, atol=1e-12)
    assert np.allclose(a.P, b.P, rtol=1e-6, atol=1e-18)
    assert ea.nis == pytest.approx(eb.nis, rel=1e-6)
    # both with the default underweighting; filterpy's own R is restored after each update
    assert a.underweighting > 0.0 and float(b._kf.R[0, 0]) == b.R


def test_covariance_arguments():
    n = len(INTERNAL_STATE)
    StateEstimator(P, q=np.ones(n) * 1e-9, p0=np.eye(n).ravel())
    StateEstimator(P, q={"sigma": 1e-6}, noise_cutoff_hz=None)  # 6 states, white noise
    with pytest.raises(ValueError):
        StateEstimator(P, q=np.ones(n + 1))
    with pytest.raises(ValueError):
        StateEstimator(P, p0={"bogus": 1.0})
    with pytest.raises(ValueError):
        StateEstimator(P, q=-np.ones(n))
    with pytest.raises(ValueError):
        StateEstimator(P, h0=0.0)
    white = StateEstimator(P, noise_cutoff_hz=None)
    assert white.n == 6 and white.R == pytest.approx(5e-8)


def test_predict_only_then_recovers():
    plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=4)
    est = StateEstimator(P)
    for k in range(400):
        v = 1.0 if k >= 200 else 0.0
        if 250 <= k < 350:
            e = est.predict_only(v)
            assert e.stale
        else:
            e = est.step(v, plant.state.strain_measured)
            assert not e.stale and math.isfinite(e.nis)
        plant.step(v)
    assert abs(e.T1 - plant.state.T1) < 1.0


def test_rest_phase_corrects_a_partly_twinned_initial_guess():
    """sigma0 = 130 MPa < sigma_F_cr for a 150 MPa wire: the guessed rest state is partly
    twinned (xi_s = 0.989); the rest-phase projection must let sigma converge instead of
    pinning the fraction error on it (5.5 MPa of bias without it)."""
    plant = Actuator(P, sigma=150.0, h=15.0, noise=True, noise_seed=8)
    est = StateEstimator(P, sigma0=130.0, h0=15.0)
    assert est.at_initial_rest and est.estimate.xi_s < 0.995
    for _ in range(int(15.0 / P.t_s)):
        e = est.step(0.0, plant.state.strain_measured)
        plant.step(0.0)
    assert est.at_initial_rest
    assert abs(e.sigma - 150.0) < 0.3
    assert e.xi_s == pytest.approx(1.0) and e.xi_t == pytest.approx(0.0)
    # at rest, away from the zones, the fractions get no process noise
    assert e.std["xi_s"] < 1e-5
    # the first transformation ends the rest phase
    for _ in range(int(12.0 / P.t_s)):
        est.step(1.0, plant.state.strain_measured)
        plant.step(1.0)
    assert not est.at_initial_rest


def test_bounds_are_enforced_by_projection_with_the_covariance():
    est = StateEstimator(P)
    kf = est._kf
    x = kf.x.copy()
    x[2], x[3] = 0.9, 0.2  # xi_s + xi_t = 1.1 > 1
    kf.x = x
    Pm = np.diag([0.01, 0.01, 1e-4, 1e-4, 1.0, 1.0, 1e-9])
    Pm[0, 3] = Pm[3, 0] = 5e-4  # T1 correlated with xi_t
    kf.P = Pm
    est._guard()
    xs, xt, T1 = kf.x[2], kf.x[3], kf.x[0]
    assert xs + xt == pytest.approx(1.0, abs=1e-9) and xs >= 0.0 and xt >= 0.0
    assert xs == pytest.approx(0.85, abs=1e-6) and xt == pytest.approx(0.15, abs=1e-6)
    assert T1 == pytest.approx(25.0 - 0.25, abs=1e-6)  # moved with its correlation
    Pn = kf.P
    assert Pn[2, 2] + Pn[3, 3] + 2 * Pn[2, 3] < 1e-12  # no variance left across the bound
    np.linalg.cholesky(Pn)
    # h below its floor is clamped, its variance kept (it must be able to leave the floor)
    x = kf.x.copy()
    x[5] = 0.1
    kf.x = x
    var_h = kf.P[5, 5]
    est._guard()
    assert kf.x[5] == est.h_floor and kf.P[5, 5] == pytest.approx(var_h)


# ---- return-point memory (MODEL.md 6, 8; issue 12) -------------------------------------------

_LAW = {EST_ZONE_A: ZONE_AUSTENITE, EST_ZONE_B: ZONE_STRESS_MARTENSITE,
        EST_ZONE_C: ZONE_THERMAL_MARTENSITE}


def _fd_jacobian(est, x, V, zone, mem, anchor, reach):
    Fn = np.zeros((len(x), len(x)))
    for j in range(len(x)):
        d = np.zeros(len(x))
        d[j] = FD_STEP[j]
        Fn[:, j] = (est.transition(x + d, V, zone, mem, anchor, reach)[0]
                    - est.transition(x - d, V, zone, mem, anchor, reach)[0]) / (2.0 * FD_STEP[j])
    return Fn


@pytest.mark.parametrize("disc", ["heun", "euler"])
@pytest.mark.parametrize("advancing", [True, False])
@pytest.mark.parametrize("name", ["a", "b", "c"])
def test_return_point_jacobian_matches_central_differences(name, advancing, disc):
    """The analytic Jacobian of the return-point transition (the law at max(driver, reach),
    applied as an increment, forward only) equals central differences in every zone, on an
    advancing step (the driver 0.5 K / 3.35 MPa past the law's reach) and on a step that
    does not advance (as far behind it: the fractions are held, no latent heat)."""
    from sma_plant.model import law_drivers

    zone, V, x, m = ZONE_CASES[name]
    est = StateEstimator(P, discretisation=disc)
    mem = _memory(*m)
    x = np.array(x)
    law = _LAW[zone]
    drv = law_drivers(P, law, x[0], x[4])[0]
    margin = 0.5 * (P.C_M if law == ZONE_STRESS_MARTENSITE else 1.0)
    reach = (drv - margin if advancing else drv + margin, -math.inf)
    xn, F = est.transition(x, V, zone, mem, mem, reach)
    Fn = _fd_jacobian(est, x, V, zone, mem, mem, reach)
    atol = 1e-6 * np.outer(SCALE, 1.0 / SCALE)
    assert np.allclose(F, Fn, rtol=1e-3, atol=atol), np.max(np.abs(F - Fn) / (atol + np.abs(Fn)))
    if advancing:
        # the same step as the zone-entry law's increment from the state
        xz, Fz = est.transition(x, V, zone, mem)
        assert np.allclose(xn, xz, rtol=0, atol=1e-12) and np.allclose(F, Fz, atol=1e-12)
        assert abs(F[2, 0]) + abs(F[3, 0]) > 1e-6
    else:
        assert xn[2] == x[2] and xn[3] == x[3]
        assert np.array_equal(F[2:4, :], np.eye(len(x))[2:4, :])
        # no latent heat: the temperature step is that of zone none
        xnone, _ = est.transition(x, V, EST_ZONE_NONE, mem)
        assert xn[0] == pytest.approx(xnone[0], abs=1e-12)


@pytest.mark.parametrize("memory", ["return_point", "return_point_crossing"])
def test_return_point_estimator_resumes_its_own_anchor(memory):
    """The estimator keeps the plant's rule on its own trajectory (both return-point
    rules; on return_point_crossing its anchor at the austenite window's start is the
    plant's: the prediction is the plant's to 1e-7 in xi and 1e-9 in strain, measured
    1.0e-8 / 6.7e-10, from the first step inside the window, whose small catch-up to the
    law the plant's Heun step and the estimator's transition heat differently): an
    interrupted heating
    (0.5 s at 0 V inside the austenite window) resumes the law (one anchor). Its
    prediction from the true state is the plant's until the pause; the step on which the
    reheating wire passes the law's reach again is not split by the estimator (the plant
    splits it where the latent heat starts), which leaves a difference of about 2e-3 in xi
    in pure prediction (no measurement); the measurement update removes it."""
    plant = Actuator(P, sigma=200.0, h=15.0, noise=False, memory=memory)
    est = StateEstimator(P, sigma0=200.0, h0=15.0, memory=memory)
    assert est.memory_rule == memory
    assert est.laws.crossing == (memory == "return_point_crossing")
    tol_xi, tol_strain = (1e-9, 1e-11) if memory == "return_point" else (1e-7, 1e-9)
    v_prev = 0.0
    anchors = []
    t_pause = None
    worst = 0.0
    for k in range(int(40.0 / P.t_s)):
        t = k * P.t_s
        e = est.predict_only(v_prev)
        st = plant.state
        if t_pause is None or t < t_pause + 0.5:
            assert e.xi == pytest.approx(st.xi, abs=tol_xi)
            assert e.strain == pytest.approx(st.strain, abs=tol_strain)
        else:
            worst = max(worst, abs(e.xi - st.xi))
        if est.laws.law == ZONE_AUSTENITE:
            anchors.append(est.laws.anchor)
        if t_pause is None and st.xi < 0.6:
            t_pause = t
        v_prev = 0.0 if t_pause is not None and t_pause <= t < t_pause + 0.5 else 0.8
        plant.step(v_prev)
    assert t_pause is not None
    assert len({id(a) for a in anchors}) == 1  # one anchor: resumed after the pause
    assert worst < 5e-3, worst




@pytest.mark.parametrize("memory", ["return_point", "zone_entry", "return_point_crossing"])
def test_estimator_under_dither_follows_the_plant(memory):
    """A +-50 % tick-by-tick dither of V^2 in the austenite window, 30 s, the filter with
    measurements: the estimated strain and xi stay on the plant's on both rules (the
    return-point estimator does not split a step at the law's reach as the plant does:
    the small energy difference of those steps is what its Q_T1 covers)."""
    plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=9, memory=memory)
    est = StateEstimator(P, sigma0=200.0, h0=15.0, memory=memory,
                         p0={"sigma": 0.01, "h": 0.01})
    v_prev = 0.0
    errs = []
    for k in range(int(60.0 / P.t_s)):
        st = plant.state
        e = est.step(v_prev, st.strain_measured)
        if k * P.t_s > 30.0:
            errs.append((e.xi - st.xi, e.T1 - st.T1, e.sigma - 200.0))
        if st.xi > 0.95:
            v_prev = 0.8
        else:
            v_prev = math.sqrt(0.17 * (1.5 if k % 2 else 0.5))
        plant.step(v_prev)
    errs = np.array(errs)
    assert np.max(np.abs(errs[:, 0])) < 0.02, np.max(np.abs(errs[:, 0]))
    assert np.max(np.abs(errs[:, 1])) < 0.5, np.max(np.abs(errs[:, 1]))
    assert np.max(np.abs(errs[:, 2])) < 0.5, np.max(np.abs(errs[:, 2]))
