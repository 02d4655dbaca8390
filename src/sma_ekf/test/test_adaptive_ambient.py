"""sma_ekf.filter.adaptive (issue 14): the ambient-temperature offset T_inf (the plant's
ambient minus the estimator's ``t_inf``). Its Jacobian column equals central differences
(alone and with the transformation-temperature offsets, both memory rules and
discretisations), a step with offset d equals the estimator built with ``t_inf + d``, the
wire starts at the unknown ambient (T1, T2 and the offset fully correlated), and the offset
is held where no law moves a fraction."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sma_ekf.filter import EST_ZONE_B, StateEstimator
from sma_ekf.filter.adaptive import AdaptiveEstimator
from sma_ekf.filter.zones import KINETICS
from sma_plant.model import Parameters, law_drivers

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_adaptive_offset import ZONES, _anchor, _fd  # noqa: E402

P = Parameters.thesis()
#: finite-difference steps and scales of the base state (7) and of each correction
STEP0 = [1e-4, 1e-4, 1e-6, 1e-6, 1e-3, 1e-4, 1e-8]
SCALE0 = [10.0, 10.0, 0.1, 0.1, 10.0, 5.0, 1e-4]
VALUES = {"dT": 0.4, "dT_A": 0.4, "dT_M": -0.7, "T_inf": 2.0}
ADAPTS = [("T_inf",), ("dT", "T_inf"), ("dT_A", "dT_M", "T_inf")]


def _law_offset(est: AdaptiveEstimator, x: np.ndarray, zone: int) -> float:
    i = est._offset_index(KINETICS[zone])
    return 0.0 if i is None else float(x[i])


def _args(est, x, zone, V, m, rule, p=P):
    d = _law_offset(est, x, zone) if isinstance(est, AdaptiveEstimator) else 0.0
    mem = _anchor(p, *m)
    kin = _anchor(p, m[0] - d, *m[1:])
    if rule == "zone_entry":
        return (V, zone, mem, kin)
    drv = law_drivers(p, KINETICS[zone], x[0] - d, x[4])[0]
    margin = 0.5 * (p.C_M if zone == EST_ZONE_B else 1.0)
    return (V, zone, mem, kin, (drv - margin, -math.inf))


def assert_jacobian_matches_central_differences(est, x, zone, V, m, rule, args=_args):
    """``est.transition`` at ``x`` (base states, then the corrections, each stepped by
    1e-4 of its unit) has the Jacobian of its central differences; returns (x', F)."""
    n = len(x) - len(STEP0)
    step = np.array(STEP0 + [1e-4] * n)
    scale = np.array(SCALE0 + [1.0] * n)
    targs = args(est, x, zone, V, m, rule)
    xn, F = est.transition(x, *targs)
    Fn = _fd(est, x, targs, step)
    atol = 1e-6 * np.outer(scale, 1.0 / scale)
    assert np.allclose(F, Fn, rtol=1e-3, atol=atol), np.max(np.abs(F - Fn) / (atol + np.abs(Fn)))
    return xn, F


def assert_same_transition(a, b, x, zone, V, m, rule, args=_args):
    """The augmented estimator ``a`` at ``x`` steps its 7 base states as the plain
    estimator ``b`` (the same model with the correction applied to its parameters) at
    x[:7]: the state to 1e-12, the base block of F to 1e-9 (relative)."""
    xa, Fa = a.transition(x, *args(a, x, zone, V, m, rule))
    xb, Fb = b.transition(x[:7], *args(b, x[:7], zone, V, m, rule))
    assert np.allclose(xa[:7], xb, rtol=0, atol=1e-12)
    assert np.allclose(Fa[:7, :7], Fb, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("adapt", ADAPTS)
@pytest.mark.parametrize("disc", ["heun", "euler"])
@pytest.mark.parametrize("rule", ["zone_entry", "return_point"])
@pytest.mark.parametrize("name", list(ZONES))
def test_ambient_jacobian_matches_central_differences(name, rule, disc, adapt):
    zone, V, x0, m = ZONES[name]
    est = AdaptiveEstimator(P, adapt=adapt, discretisation=disc, memory=rule)
    x = np.array(x0 + [VALUES[a] for a in est.adapt])
    xn, F = assert_jacobian_matches_central_differences(est, x, zone, V, m, rule)
    i = est.idx["T_inf"]
    # the ambient moves the coating temperature (and, through it, T1 on the Heun step)
    assert F[1, i] > 0.0 and xn[i] == x[i] and F[i, i] == 1.0


@settings(max_examples=25, deadline=None)
@given(dTi=st.floats(-6.0, 6.0), zone_name=st.sampled_from(list(ZONES)),
       rule=st.sampled_from(["zone_entry", "return_point"]),
       disc=st.sampled_from(["heun", "euler"]))
def test_ambient_offset_equals_the_estimator_at_the_shifted_ambient(dTi, zone_name, rule,
                                                                     disc):
    """A step with ambient offset d is the step of the estimator built with t_inf + d."""
    zone, V, x0, m = ZONES[zone_name]
    a = AdaptiveEstimator(P, adapt=("T_inf",), memory=rule, discretisation=disc)
    b = StateEstimator(P, t_inf=25.0 + dTi, memory=rule, discretisation=disc)
    x = np.array(x0 + [dTi])
    assert_same_transition(a, b, x, zone, V, m, rule)


def test_wire_starts_at_the_unknown_ambient():
    est = AdaptiveEstimator(P, adapt=("T_inf",), use_resistance=False)
    i = est.idx["T_inf"]
    Pm = est.P
    v = Pm[i, i]
    assert v == pytest.approx(9.0)
    # T1, T2 and the offset fully correlated (plus the known-ambient 1e-4 of T1 and T2)
    assert Pm[0, i] == Pm[1, i] == pytest.approx(v) and Pm[0, 1] == pytest.approx(v)
    assert Pm[0, 0] == pytest.approx(v + 1e-4)


def test_ambient_offset_is_held_at_rest_and_learns_in_a_transformation():
    """On a plant whose ambient is 3 degC warmer, the offset stays 0 through the rest (no
    law moves a fraction: its gain is zero) and moves towards +3 once heating through
    the austenite window ties T1 to the strain."""
    from sma_plant.model import Actuator

    plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=5, t_inf=28.0)
    est = AdaptiveEstimator(P, adapt=("T_inf",), use_resistance=False)
    i = est.idx["T_inf"]
    v, seen = 0.0, []
    for k in range(int(14.0 / P.t_s)):
        e = est.step(v, plant.state.strain_measured)
        seen.append((est.at_initial_rest, e.T_inf_correction))
        v = 1.0 if k * P.t_s >= 1.0 else 0.0
        plant.step(v)
    assert all(c == 0.0 for rest, c in seen if rest)
    assert e.T_inf_correction > 0.5
    assert e.T_inf_correction_std < 3.0 and est.P[i, i] < 9.0
