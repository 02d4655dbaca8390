"""Tests of the in-situ calibration (sma_plant.identify.insitu, issue 14) and of the noise
model it shares with the plant (sma_plant.model.whiten): on a short synthetic noise-free
heating (2 s at 0 V, then 1 V: the austenite transformation starts after about 9 s, a
monotone heating, so that nothing on the martensite side is seen), the fit recovers a
moved parameter, its cost at the truth is below the start's, the prior holds what the
data do not see, and the whitening inverts the plant's coloured noise."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sma_plant.identify import insitu
from sma_plant.identify.spreads import SPREADS, offsets, wire
from sma_plant.model import NOISE_VARIANCE, Actuator, Parameters, whiten

BASE = Parameters.thesis()
SIGMA_PRIOR = (195.0, 20.0)
H_PRIOR = (12.0, 15.0)
TRUE_SIGMA, TRUE_H = 200.0, 15.0


def _voltages(seconds: float = 13.0) -> np.ndarray:
    return np.r_[np.zeros(400), np.ones(int(round((seconds - 2.0) / 0.005)))]


def _data(z: dict[str, float], seconds: float = 13.0) -> tuple[np.ndarray, np.ndarray]:
    v = _voltages(seconds)
    y, _t1 = insitu.replay(v, wire(BASE, z), TRUE_SIGMA, TRUE_H)
    return v, y


def test_spreads_wire_and_offsets_are_inverse() -> None:
    z = {name: 0.3 * (i - 6) for i, name in enumerate(SPREADS)}
    back = offsets(BASE, wire(BASE, z))
    for name in SPREADS:
        assert back[name] == pytest.approx(z[name], abs=1e-9)


def test_whiten_inverts_the_plant_noise() -> None:
    plant = Actuator(BASE, noise=True, noise_seed=3)
    e = np.array([(s := plant.step(0.0)).strain_measured - s.strain for _ in range(20000)])
    w = whiten(e)
    assert np.var(e) < 0.3 * NOISE_VARIANCE  # coloured: the low-pass removes most of it
    assert np.var(w) == pytest.approx(NOISE_VARIANCE, rel=0.03)
    assert abs(np.corrcoef(w[1:], w[:-1])[0, 1]) < 0.03
    assert abs(np.corrcoef(e[1:], e[:-1])[0, 1]) > 0.5


def test_fit_recovers_a_moved_transformation_window() -> None:
    truth = {"A_S_A_F": 1.5}
    v, y = _data(truth)
    fit = insitu.calibrate(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h", "A_S_A_F"],
                           strategy="plain", max_iter=15)
    z = dict(zip(fit.names, fit.z))
    assert z["A_S_A_F"] == pytest.approx(1.5, abs=0.05)
    assert fit.sigma == pytest.approx(TRUE_SIGMA, abs=1.0)
    assert fit.h == pytest.approx(TRUE_H, abs=0.3)
    assert fit.params.A_S == pytest.approx(BASE.A_S + 1.5 * SPREADS["A_S_A_F"][2], abs=0.05)
    # noise free: the MAP cost at the truth is |z_true|^2 (no data misfit); the fit gets
    # there from a start that is far worse, and its data misfit is near zero
    prob = insitu.Problem(v, y, BASE, SIGMA_PRIOR, H_PRIOR, fit.names)
    z_true = prob.z_of(wire(BASE, truth), TRUE_SIGMA, TRUE_H)
    c_true = prob.cost(z_true)
    assert c_true == pytest.approx(float(z_true @ z_true), rel=1e-9)
    assert prob.cost(np.zeros(3)) > 100.0 * c_true
    assert fit.cost_start == pytest.approx(prob.cost(np.zeros(3)))
    assert fit.cost <= c_true + 0.5  # the stopping rule: a chi^2 gain below 0.5
    assert fit.chi2 < 1.0
    assert fit.iterations >= 2 and fit.replays > 6 and fit.seconds > 0.0
    assert all(math.isfinite(fit.std[n]) and fit.std[n] > 0.0 for n in fit.names)


def test_prior_holds_what_the_data_do_not_see() -> None:
    """A monotone heating never enters a martensite zone: the M_S/M_F offset has no
    effect on the strain, so the fit returns it to its prior mean (0) from a start at
    1.5, with its posterior standard deviation the prior's."""
    v, y = _data({})
    prob = insitu.Problem(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h", "M_S_M_F"])
    assert np.max(np.abs(prob.simulate([0.25, 0.2, 1.5]) - prob.simulate([0.25, 0.2, 0.0]))
                  ) < 1e-12
    fit = insitu.levenberg_marquardt(prob, [0.0, 0.0, 1.5], max_iter=10)
    z = dict(zip(fit.names, fit.z))
    assert abs(z["M_S_M_F"]) < 0.02
    assert fit.z_std["M_S_M_F"] == pytest.approx(1.0, abs=1e-6)
    assert fit.sigma == pytest.approx(TRUE_SIGMA, abs=1.0)


def test_bounds_and_strategies() -> None:
    v, y = _data({"A_S_A_F": 1.0}, seconds=12.0)
    prob = insitu.Problem(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h", "A_S_A_F"],
                          z_bound=0.5)
    fit = insitu.levenberg_marquardt(prob, None, max_iter=8)
    assert fit.z[2] == pytest.approx(0.5)  # held on its bound, the others still fitted
    assert fit.h >= 0.5
    # on the h floor the sensitivities stay inside the bounds (h > 0 in every replay)
    wide = insitu.Problem(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h"])
    z_floor = np.array([0.0, wide.lower[1]])
    assert wide.point(z_floor)[2] == pytest.approx(0.5)
    assert np.all(np.isfinite(wide.sensitivities(z_floor)))
    with pytest.raises(ValueError, match="strategy"):
        insitu.calibrate(v, y, BASE, SIGMA_PRIOR, H_PRIOR, strategy="annealing")
    with pytest.raises(ValueError, match="SPREADS"):
        insitu.Problem(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "E_young"])
    staged = insitu.calibrate(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h", "A_S_A_F"],
                              strategy="staged", max_iter=10)
    multi = insitu.calibrate(v, y, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h", "A_S_A_F"],
                             strategy="multistart", starts=1, start_iter=2, max_iter=10)
    for f in (staged, multi):
        assert dict(zip(f.names, f.z))["A_S_A_F"] == pytest.approx(1.0, abs=0.05)
    assert len(staged.starts) == 1 and len(multi.starts) == 2


def test_unknowns_parse_from_a_list_or_all():
    assert insitu.parse_unknowns(" all ") == list(insitu.DEFAULT_UNKNOWNS)
    assert insitu.parse_unknowns("sigma, h,eps_L") == ["sigma", "h", "eps_L"]
    for bad in ("sigma,E", "", "all,sigma"):
        with pytest.raises(ValueError, match="calibration unknowns"):
            insitu.parse_unknowns(bad)


def test_the_replay_and_the_problem_follow_the_memory_rule() -> None:
    """``replay(memory=...)`` is the plant on that rule (MODEL.md 6): on a heating into
    the austenite window return_point_crossing anchors the law at the window's start,
    so its strain differs from return_point's there; the Problem replays with its rule
    and refuses an unknown one."""
    v = _voltages(13.0)
    y0, _ = insitu.replay(v, BASE, TRUE_SIGMA, TRUE_H)
    y1, _ = insitu.replay(v, BASE, TRUE_SIGMA, TRUE_H, memory="return_point_crossing")
    a = Actuator(BASE, sigma=TRUE_SIGMA, h=TRUE_H, noise=False, t_inf=BASE.T_inf,
                 memory="return_point_crossing")
    assert [a.step(float(x)).strain for x in v] == list(y1)
    assert 0.0 < np.max(np.abs(y1 - y0)) < 1e-3
    prob = insitu.Problem(v, y1, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma", "h"],
                          memory="return_point_crossing")
    assert prob.point([0.25, 0.2])[1:] == (TRUE_SIGMA, TRUE_H)
    assert np.array_equal(prob.simulate([0.25, 0.2]), y1)
    with pytest.raises(ValueError, match="memory"):
        insitu.Problem(v, y1, BASE, SIGMA_PRIOR, H_PRIOR, ["sigma"], memory="thesis")
