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
    args = ["bound", "--duration", "10", "--out", str(tmp_path), "--jobs", "1"]
    assert experiment.main(args) == 0
    doc = json.loads((tmp_path / "metrics.json").read_text())
    m = doc["metrics"]
    assert m["unknowns"][:2] == ["sigma", "h"] and set(m["bounds"]) >= {"all", "known_wire"}
    assert (tmp_path / "summary.md").read_text().count("| only_") == len(pb.SPREADS)
