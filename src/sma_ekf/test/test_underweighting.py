"""Tests of the measurement underweighting of sma_ekf.filter.StateEstimator (Lear's
underweighting; Zanetti and D'Souza, JGCD 33(5), 2010): the update by hand, beta 0 = the
plain EKF update, the reported S unchanged, argument checks. The protocol-level effect
(h consistent after a wrong start) is tested in sma_controller's test_estimator_protocols."""

from __future__ import annotations

import math

import numpy as np
import pytest
from sma_ekf.filter import (
    DEFAULT_UNDERWEIGHTING,
    DEFAULT_UNDERWEIGHTING_RATIO,
    EST_ZONE_NONE,
    StateEstimator,
)
from sma_plant.model import Actuator, Parameters

P = Parameters.thesis()
I_N = 6


def _prior(est: StateEstimator, v: float):
    """The prediction of the next step by hand (zone none, as at rest)."""
    x_pred, F = est.transition(est.x, v, EST_ZONE_NONE, est.memory.copy())
    P_pred = F @ est.P @ F.T + est.Q_none
    y_pred, H = est.measurement(x_pred, est.memory)
    return x_pred, P_pred, y_pred, H[0]


@pytest.mark.parametrize("beta", [0.0, DEFAULT_UNDERWEIGHTING, 10.0])
def test_update_by_hand(beta):
    # a prior of the first steps at rest with the (20 MPa)^2 prior on sigma: S_x >> S_n
    plant = Actuator(P, sigma=200.0, noise=True, noise_seed=5)
    est = StateEstimator(P, sigma0=215.0, underweighting=beta)
    plant.step(0.0)
    est.step(0.0, plant.state.strain_measured)
    x_pred, P_pred, y_pred, h = _prior(est, 0.0)
    plant.step(0.0)
    y = plant.state.strain_measured
    S = float(h @ P_pred @ h) + est.R
    hx = h.copy()
    hx[I_N] = 0.0
    s_x = float(hx @ P_pred @ hx)
    assert s_x > DEFAULT_UNDERWEIGHTING_RATIO * (S - s_x)  # the case it is made for
    r = est.R + beta * s_x
    K = P_pred @ h / (S - est.R + r)
    A = np.eye(len(h)) - np.outer(K, h)
    # the update alone (StateEstimator.step adds the rest projection and the guards)
    est._kf.x, est._kf.P = x_pred.copy(), P_pred.copy()
    innov, S_ret = est._update(y)
    assert np.allclose(est._kf.x, x_pred + K * (y - y_pred), rtol=1e-12, atol=1e-15)
    # Joseph form with the true R: the covariance of the update with the gain used
    assert np.allclose(est._kf.P, A @ P_pred @ A.T + np.outer(K, K) * est.R, rtol=1e-9,
                       atol=1e-22)
    # the NIS keeps the true innovation variance
    assert innov == pytest.approx(y - y_pred, rel=1e-12)
    assert S_ret == pytest.approx(S, rel=1e-12)


def test_it_slows_a_large_prior_and_leaves_a_known_state_alone():
    plant = Actuator(P, sigma=200.0, noise=True, noise_seed=6)
    plain = StateEstimator(P, sigma0=215.0, underweighting=0.0)
    under = StateEstimator(P, sigma0=215.0)
    ys = []
    for _ in range(int(20.0 / P.t_s)):
        plant.step(0.0)
        ys.append(plant.state.strain_measured)
    plain.step(0.0, ys[0])
    under.step(0.0, ys[0])
    # one update with the large prior: the underweighted one moves sigma less and keeps
    # more of its variance
    assert abs(under.x[4] - 215.0) < abs(plain.x[4] - 215.0)
    assert under.P[4, 4] > plain.P[4, 4]
    for y in ys[1:]:
        plain.step(0.0, y)
        under.step(0.0, y)
    # once sigma is known (S_x << S_n) both filters agree and are consistent
    assert under.P[4, 4] == pytest.approx(plain.P[4, 4], rel=0.2)
    assert abs(under.x[4] - 200.0) < 3.0 * math.sqrt(under.P[4, 4]) + 0.05


@pytest.mark.parametrize("kw", [{"underweighting": -1.0}, {"underweighting": math.nan},
                                {"underweighting_ratio": -0.1}])
def test_bad_arguments_are_refused(kw):
    with pytest.raises(ValueError):
        StateEstimator(P, **kw)
