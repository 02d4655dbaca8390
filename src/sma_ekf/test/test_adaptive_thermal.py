"""sma_ekf.filter.adaptive (issue 14): the thermal scale corrections ``c2`` (the coating's
heat capacity m2 c2 (1 + k_c2)) and ``P_in`` (the Joule heat (1 + k_P) V^2/R_el). Their
Jacobian columns equal central differences (alone and with the other corrections, every
zone, both memory rules and discretisations), a step with scale k equals the plain
estimator built on the wire with that parameter scaled, and each scale is held where no
law moves a fraction and learns once one does."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sma_ekf.filter import EST_ZONE_NONE, StateEstimator
from sma_ekf.filter.adaptive import AdaptiveEstimator
from sma_plant.model import Parameters

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_adaptive_ambient import (  # noqa: E402
    _args,
    assert_jacobian_matches_central_differences,
    assert_same_transition,
)
from test_adaptive_offset import _anchor  # noqa: E402
from test_filter import ZONE_CASES  # noqa: E402

P = Parameters.thesis()
VALUES = {"dT": 0.4, "dT_A": 0.4, "dT_M": -0.7, "T_inf": 2.0, "c2": 0.08, "P_in": -0.04}
ADAPTS = [("c2",), ("P_in",), ("dT_A", "dT_M", "c2"), ("dT", "T_inf", "c2", "P_in"),
          ("dT_A", "dT_M", "T_inf", "c2", "P_in")]


def _targs(est, x, zone, V, m, rule):
    if zone == EST_ZONE_NONE:
        mem = _anchor(P, *m)
        return (V, zone, mem, mem)
    return _args(est, x, zone, V, m, rule)


@pytest.mark.parametrize("adapt", ADAPTS)
@pytest.mark.parametrize("disc", ["heun", "euler"])
@pytest.mark.parametrize("rule", ["zone_entry", "return_point"])
@pytest.mark.parametrize("name", list(ZONE_CASES))
def test_thermal_scale_jacobian_matches_central_differences(name, rule, disc, adapt):
    zone, V, x0, m = ZONE_CASES[name]
    est = AdaptiveEstimator(P, adapt=adapt, discretisation=disc, memory=rule)
    x = np.array(x0 + [VALUES[a] for a in est.adapt])
    xn, F = assert_jacobian_matches_central_differences(est, x, zone, V, m, rule, _targs)
    if "c2" in est.idx:
        i = est.idx["c2"]
        # a larger heat capacity slows the coating: T2 here is rising (T1 > T2 heats it)
        assert F[1, i] != 0.0 and xn[i] == x[i] and F[i, i] == 1.0
    if "P_in" in est.idx:
        i = est.idx["P_in"]
        # more Joule heat warms the wire (V > 0); nothing at 0 V
        assert (F[0, i] > 0.0) if V > 0.0 else (F[0, i] == 0.0)


@settings(max_examples=25, deadline=None)
@given(k=st.floats(-0.25, 0.25), zone_name=st.sampled_from(list(ZONE_CASES)),
       rule=st.sampled_from(["zone_entry", "return_point"]),
       disc=st.sampled_from(["heun", "euler"]), which=st.sampled_from(["c2", "P_in"]))
def test_thermal_scale_equals_the_estimator_on_the_scaled_wire(k, zone_name, rule, disc,
                                                               which):
    """A step with k_c2 = k is the step of the plain estimator on the wire with
    c2 (1 + k); with k_P = k, on the wire whose resistivities are divided by 1 + k (the
    transition sees R_el only in the Joule heat V^2/R_el)."""
    zone, V, x0, m = ZONE_CASES[zone_name]
    a = AdaptiveEstimator(P, adapt=(which,), memory=rule, discretisation=disc)
    if which == "c2":
        ps = dataclasses.replace(P, c2=P.c2 * (1.0 + k))
    else:
        ps = dataclasses.replace(P, rho_A=P.rho_A / (1.0 + k), rho_M=P.rho_M / (1.0 + k))
    b = StateEstimator(ps, memory=rule, discretisation=disc)
    x = np.array(x0 + [k])
    assert_same_transition(a, b, x, zone, V, m, rule, _targs)


def test_no_thermal_scale_is_the_exact_model():
    """Without the scale states the transition is bitwise the plain filter's."""
    zone, V, x0, m = ZONE_CASES["a"]
    a = AdaptiveEstimator(P, adapt=("dT_A", "dT_M"))
    b = StateEstimator(P)
    x = np.array(x0 + [0.0, 0.0])
    xa, Fa = a.transition(x, *_targs(a, x, zone, V, m, "return_point"))
    xb, Fb = b.transition(x[:7], *_targs(b, x[:7], zone, V, m, "return_point"))
    assert np.array_equal(xa[:7], xb) and np.array_equal(Fa[:7, :7], Fb)


@pytest.mark.parametrize("which", ["c2", "P_in"])
def test_thermal_scale_is_held_at_rest_and_learns_in_a_transformation(which):
    """On a plant whose coating holds 10 % more heat (or whose wire takes 5 % more Joule
    heat), the scale stays 0 through the rest (no law moves: its gain is zero) and moves
    towards the plant's once the austenite transformation ties T1 to the strain."""
    from sma_plant.model import Actuator

    ps = (dataclasses.replace(P, c2=1.1 * P.c2) if which == "c2"
          else dataclasses.replace(P, rho_A=P.rho_A / 1.05, rho_M=P.rho_M / 1.05))
    plant = Actuator(ps, sigma=200.0, h=15.0, noise=True, noise_seed=5)
    est = AdaptiveEstimator(P, adapt=(which,), use_resistance=False)
    i = est.idx[which]
    key = f"{which}_correction"
    v, seen = 0.0, []
    for k in range(int(14.0 / P.t_s)):
        e = est.step(v, plant.state.strain_measured)
        seen.append((est.at_initial_rest, getattr(e, key)))
        v = 1.0 if k * P.t_s >= 1.0 else 0.0
        plant.step(v)
    assert all(c == 0.0 for rest, c in seen if rest)
    assert any(c != 0.0 for _rest, c in seen)
    assert est.P[i, i] < est._var_cap[which]
    assert math.isfinite(getattr(e, key + "_std"))

