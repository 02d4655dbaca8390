"""The estimator's yardstick (issue 14): the linearised Bayesian Cramer-Rao bound."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from sma_controller.experiments import protocols_bound as pb
from sma_controller.experiments import runner as experiment
from sma_plant.model import Parameters


def test_whitening_of_the_coloured_noise_is_exact():
    # the information of a sensitivity equal to a low-passed white sequence is that of the
    # white sequence: the low-pass is inverted exactly
    rng = np.random.default_rng(3)
    a = 1.0 - math.exp(-2.0 * math.pi * pb.NOISE_CUTOFF_HZ * 0.005)
    w = rng.normal(size=(500, 2))
    y = np.zeros_like(w)
    prev = np.zeros(2)
    for k in range(len(w)):
        prev = prev + a * (w[k] - prev)
        y[k] = prev
    J = pb.information(y)
    assert J == pytest.approx(w.T @ w / pb.NOISE_VARIANCE, rel=1e-9)


def test_the_replay_reproduces_the_closed_loop_plant():
    a = pb.nominal_run({"duration": 125.0, "transient": 60.0})
    _t, v = pb.applied_voltages(a)
    r = pb.NOMINAL_RUN
    y, _t1 = pb.replay(v, Parameters.thesis(), r["sigma"], r["h"])
    assert np.max(v) > 0.5  # it heats after the 120 s rest
    assert np.array_equal(y, a["true_strain"])


def test_the_bound_follows_the_memory_rule():
    """``memory`` (the runner's ``--memory``) is the closed-loop run's and the replays'
    rule: on return_point_crossing the replay reproduces that plant, and it is recorded."""
    run = {"duration": 130.0, "transient": 60.0}  # the first heating enters at ~126 s
    a = pb.nominal_run(run, memory="return_point_crossing")
    _t, v = pb.applied_voltages(a)
    r = pb.NOMINAL_RUN
    y, _t1 = pb.replay(v, Parameters.thesis(), r["sigma"], r["h"],
                       memory="return_point_crossing")
    assert np.array_equal(y, a["true_strain"])
    y0, _ = pb.replay(v, Parameters.thesis(), r["sigma"], r["h"])
    assert np.max(np.abs(y - y0)) > 0.0  # the heating after the rest enters a window
    res = pb.information_bound(duration=20.0, frac=0.05, draws=0,
                               memory="return_point_crossing")
    assert res["memory"] == "return_point_crossing"


def test_at_rest_sigma_is_known_only_as_well_as_eps_L():
    # 20 s at 0 V: the strain is sigma/D_M + eps_L (+ the ambient's thermal strain); the
    # data fix that sum, so with eps_L unknown the sigma bound is the prior's combination
    # D_M * std(eps_L) against std(sigma), and with the wire known it is noise-limited
    res = pb.information_bound(duration=20.0, frac=0.05)
    b = res["bounds"]
    p = Parameters.thesis()
    s_eps = pb.prior_std("eps_L") * p.eps_L * p.D_M  # [MPa]: eps_L's spread as a load
    s_sig = pb.PRIOR_STD["sigma"]
    expect = 1.0 / math.sqrt(1.0 / s_sig ** 2 + 1.0 / s_eps ** 2)
    assert b["only_eps_L"]["sigma_std"] == pytest.approx(expect, rel=0.02)
    assert b["known_wire"]["sigma_std"] < 0.05 * expect
    # h does nothing at rest: its bound is its prior
    assert b["known_wire"]["h_std"] == pytest.approx(pb.PRIOR_STD["h"], rel=1e-3)
    # an unknown more never lowers a bound (information inequality)
    for name in pb.SPREADS:
        for q in ("sigma_std", "h_std"):
            assert b["only_" + name][q] >= b["known_wire"][q] * (1 - 1e-9)
            assert b["all"][q] >= b["all_but_" + name][q] * (1 - 1e-9)
            assert b["all"][q] >= b["only_" + name][q] * (1 - 1e-9)
    with pytest.raises(ValueError, match="step fraction"):
        pb.information_bound(duration=1.0, frac=0.0)


def test_runner_writes_the_bounds(tmp_path):
    assert "bound" in experiment.PROTOCOLS and "bound" in experiment.DESCRIPTIONS
    args = ["bound", "--duration", "10", "--out", str(tmp_path), "--jobs", "1",
            "--draws", "50"]
    assert experiment.main(args) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    m = doc["metrics"]
    assert m["unknowns"][:2] == ["sigma", "h"] and set(m["bounds"]) >= {"all", "known_wire"}
    text = (tmp_path / "summary.md").read_text()
    assert text.count("| only_") == len(pb.SPREADS)
    ideal = m["ideal_filter"]
    # 10 s: the window starts at 5 s, before the calibration schedules' first fit
    assert ideal["draws"] == 50 and set(ideal["cases"]) == {"nominal", "mc", *(
        f"{g}{s}" for g in pb.GRID for s in "+-")}
    assert all(0.0 <= v <= 1.0 for c in ideal["cases"].values() for v in c["share_met"].values())
    assert set(ideal["mc_with_known"]) == set(pb.SPREADS)
    assert "| T_inf |" in text
    # every case at once is met on no more draws than the hardest case alone
    assert ideal["share_every_grid_case_met"] <= min(
        c["share_met"]["all"] for k, c in ideal["cases"].items() if k != "mc")
    # the ideal filter's two grid rows and its known-spread row
    assert text.count("| eps_L") == 3 and text.count("| mc |") == 1


def test_ideal_filter_errors_are_the_batch_posterior_of_each_prefix():
    # a linear toy: y = S z + w (white), prior N(z - d, I). The cumulative form
    # A_b (n_b - d) is the batch posterior mean minus the truth on every prefix
    rng = np.random.default_rng(5)
    p, ticks, block, var = 3, 60, 7, 0.3
    S = rng.normal(size=(ticks, p))
    w = rng.normal(scale=math.sqrt(var), size=ticks)
    z, d = rng.normal(size=p), rng.normal(size=p)
    starts = range(0, ticks, block)
    dJ = np.stack([S[i:i + block].T @ S[i:i + block] / var for i in starts])
    dn = np.stack([(S[i:i + block].T @ w[i:i + block] / var)[:, None] for i in starts])
    seen = []
    for b, A, noise in pb.ideal_filter_errors(dJ, dn, np.arange(len(dJ))):
        k = min((b + 1) * block, ticks)
        Sk, yk = S[:k], S[:k] @ z + w[:k]
        m = np.linalg.solve(np.eye(p) + Sk.T @ Sk / var, (z - d) + Sk.T @ yk / var)
        assert (noise[:, 0] - A @ d) == pytest.approx(m - z, abs=1e-10)
        seen.append(b)
    assert seen == list(range(len(dJ)))


def test_sampled_information_noise_has_the_block_information_as_covariance():
    rng = np.random.default_rng(6)
    M = rng.normal(size=(4, 4))
    dJ = np.stack([M @ M.T, np.diag([1.0, 0.0, 2.0, 0.5])])  # the second one singular
    n = pb.sample_noise(dJ, 40000, np.random.default_rng(7))
    for b in range(2):
        assert np.cov(n[b]) == pytest.approx(dJ[b], abs=0.05 * np.max(dJ[b]))
    assert np.all(n[1][1] == 0.0)


def _synthetic_sensitivities(ticks: int, informative: bool):
    names = pb.unknowns()
    s_y = np.zeros((ticks, len(names)))
    if informative:  # sigma and h seen far better than their targets, the spreads not
        s_y[:, 0] = 1e-2
        s_y[:, 1] = 1e-2 * np.sin(np.arange(ticks) / 50.0)
    s_t1 = np.zeros((ticks, len(names)))
    s_t1[:, names.index("eps_L")] = 0.3  # [K per prior std]
    return names, s_y, s_t1


def _synthetic_run(informative: bool):
    """A 40 s run (statistics after 10 s) with :func:`_synthetic_sensitivities`."""
    t = np.arange(8000) * 0.005
    return (dict(pb.NOMINAL_RUN, duration=40.0, transient=10.0), t,
            *_synthetic_sensitivities(len(t), informative))


def test_ideal_filter_without_information_keeps_its_prior_offsets():
    # no information: every error is minus the truth's offset from the prior mean, on
    # every draw: sigma 190 for 200 (-10 MPa), h 10 for 15 (-5), eps_L's row 2 sigma
    run, t, names, s_y, s_t1 = _synthetic_run(informative=False)
    res = pb.ideal_filter(s_y, s_t1, t, names, run, draws=20, seed=1)["cases"]
    for case in ("nominal", "eps_L+", "mc"):
        assert res[case]["sigma_mean_abs"]["median"] == pytest.approx(10.0, rel=1e-12)
        assert res[case]["h_max_abs"]["median"] == pytest.approx(5.0, rel=1e-12)
        assert res[case]["share_met"]["sigma_mean_abs"] == 0.0
        assert res[case]["share_met"]["all"] == 0.0
    assert pb.ideal_filter(s_y, s_t1, t, names, run, draws=3)["share_every_grid_case_met"] == 0.0
    assert res["nominal"]["T1_max_abs"]["median"] == 0.0
    assert res["eps_L+"]["T1_max_abs"]["median"] == pytest.approx(0.6, rel=1e-12)
    assert res["eps_L-"]["T1_max_abs"]["p90"] == pytest.approx(0.6, rel=1e-12)
    # the Monte Carlo's eps_L is drawn within 2 sigma: its T1 error below 0.6 K
    assert 0.0 < res["mc"]["T1_max_abs"]["p90"] <= 0.6


def test_ideal_filter_with_information_meets_the_sigma_and_h_targets():
    run, t, names, s_y, s_t1 = _synthetic_run(informative=True)
    res = pb.ideal_filter(s_y, s_t1, t, names, run, draws=200, seed=2)["cases"]
    for case in ("nominal", "eps_L-", "mc"):
        sm = res[case]["share_met"]
        assert sm["sigma_mean_abs"] == 1.0 and sm["h_max_abs"] == 1.0
        assert res[case]["sigma_mean_abs"]["p90"] < 0.1
    with pytest.raises(ValueError, match="draws"):
        pb.ideal_filter(s_y, s_t1, t, names, run, draws=0)


def test_a_calibration_frozen_at_its_window_is_no_better_than_the_filter():
    # informative sensitivities that keep growing: the frozen fit's errors are the
    # filter's at the window's end, and on the nominal wire the running filter meets
    # the sigma target on at least as many draws
    t = np.arange(int(300.0 / 0.005)) * 0.005
    names, s_y, s_t1 = _synthetic_sensitivities(len(t), informative=False)
    s_y[:, 0] = 2e-6  # sigma seen weakly: its error shrinks over the window
    s_y[:, 1] = 1e-4
    run = dict(pb.NOMINAL_RUN, duration=300.0)
    res = pb.ideal_filter(s_y, s_t1, t, names, run, draws=400, seed=3)["cases"]
    assert {"nominal_cal140", "mc_cal140", "nominal_cal140_280"} <= set(res)
    run_f, once, twice = (res[k]["sigma_mean_abs"]["median"]
                          for k in ("nominal", "nominal_cal140", "nominal_cal140_280"))
    assert run_f < twice < once
    assert (res["nominal"]["share_met"]["sigma_mean_abs"]
            >= res["nominal_cal140"]["share_met"]["sigma_mean_abs"])


def test_a_spread_the_ideal_filter_knows_no_longer_costs():
    # eps_L unknown and unseen: its offset shows in T1 (0.3 K per prior std); known,
    # the Monte Carlo's T1 error is zero
    run, t, names, s_y, s_t1 = _synthetic_run(informative=True)
    cols = [j for j, n in enumerate(names) if n != "eps_L"]
    unknown = pb.ideal_filter(s_y, s_t1, t, names, run, draws=50, grid=False)["cases"]
    known = pb.ideal_filter(s_y[:, cols], s_t1[:, cols], t, [names[j] for j in cols], run,
                            draws=50, grid=False)["cases"]
    assert set(known) == {"nominal", "mc"}
    assert unknown["mc"]["T1_max_abs"]["median"] > 0.05
    assert known["mc"]["T1_max_abs"]["median"] == 0.0


def test_a_full_heating_after_the_rest_tightens_the_sigma_bound():
    """``excursion``: at xi = 0 the strain no longer involves eps_L, so 15 s at V_SAT after
    the rest (then 5 s of the reference) bound sigma, every spread unknown, well below the
    same 140 s of the plain run (rest, then 20 s of the reference; measured 2.06 vs 4.38
    MPa); the run, the transient and the record move by the excursion."""
    kw = dict(frac=0.05, draws=0, memory="return_point_crossing")
    plain = pb.information_bound(duration=140.0, **kw)
    exc = pb.information_bound(duration=125.0, excursion=15.0, **kw)
    assert (exc["run"]["delay"], exc["run"]["duration"], exc["run"]["excursion"]) == (
        135.0, 140.0, 15.0)
    assert exc["bounds"]["all"]["sigma_std"] < 0.6 * plain["bounds"]["all"]["sigma_std"]
    with pytest.raises(ValueError, match="excursion"):
        pb.information_bound(duration=20.0, excursion=-1.0, **kw)
