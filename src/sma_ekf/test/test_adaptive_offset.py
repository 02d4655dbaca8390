"""sma_ekf.filter.adaptive (issue 14): the common transformation-temperature offset dT.
Its Jacobian column equals central differences on both memory rules, the shifted
kinetics equal the plant's functions with shifted parameters, the corrections' bounds are
a projection, the observability gate holds a correction where it cannot be seen."""

from __future__ import annotations

import dataclasses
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
from sma_plant.model import Memory, Parameters, law_drivers, strain

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_filter import ZONE_CASES  # noqa: E402

P = Parameters.thesis()
# state (T1, T2, xi_s, xi_t, sigma, h, noise), voltage, anchor (T1, sigma, xi_s, xi_t):
# test_filter.py's Jacobian cases of the transforming zones
ZONES = {k: v for k, v in ZONE_CASES.items() if k != "none"}
STEP = np.array([1e-4, 1e-4, 1e-6, 1e-6, 1e-3, 1e-4, 1e-8, 1e-4])
SCALE = np.array([10.0, 10.0, 0.1, 0.1, 10.0, 5.0, 1e-4, 1.0])
DT = 0.4


def _anchor(p: Parameters, T1: float, sigma: float, xs: float, xt: float) -> Memory:
    rest = Memory.at(p, 25.0, sigma, 1.0, 0.0, sigma / p.D_M + p.eps_L)
    return Memory.at(p, T1, sigma, xs, xt, strain(p, sigma, T1, xs, xt, rest))


def _shifted(dT: float) -> Parameters:
    return dataclasses.replace(P, A_S=P.A_S + dT, A_F=P.A_F + dT, M_S=P.M_S + dT,
                               M_F=P.M_F + dT)


def _steps_against_shifted(a, b, ps, x, d, zone, V, m, rule):
    """One step of the adaptive estimator ``a`` (its law for ``zone`` at the offset ``d``)
    and of the plain estimator ``b`` built on the shifted wire ``ps``, from the same
    state ``x`` (``b`` sees its first 7 entries) and anchor ``m``, for the memory ``rule``:
    ``(xa, Fa, xb, Fb, mem_a, mem_b)`` (shared by the adaptive-offset tests)."""
    mem_b = _anchor(ps, *m)
    kin_a = _anchor(P, m[0] - d, *m[1:])
    mem_a = _anchor(P, *m)
    if rule == "zone_entry":
        xa, Fa = a.transition(x, V, zone, mem_a, kin_a)
        xb, Fb = b.transition(x[:7], V, zone, mem_b)
    else:
        law = KINETICS[zone]
        off = 0.3 * (P.C_M if zone == EST_ZONE_B else 1.0)
        ra = (law_drivers(P, law, x[0] - d, x[4])[0] - off, -math.inf)
        rb = (law_drivers(ps, law, x[0], x[4])[0] - off, -math.inf)
        xa, Fa = a.transition(x, V, zone, mem_a, kin_a, ra)
        xb, Fb = b.transition(x[:7], V, zone, mem_b, mem_b, rb)
    return xa, Fa, xb, Fb, mem_a, mem_b


def _fd(est, x, args, step=STEP):
    """The state Jacobian of ``est.transition`` at ``x`` by central differences with the
    per-state steps ``step`` (shared by the adaptive-offset tests)."""
    Fn = np.zeros((len(x), len(x)))
    for j in range(len(x)):
        d = np.zeros(len(x))
        d[j] = step[j]
        Fn[:, j] = (est.transition(x + d, *args)[0] - est.transition(x - d, *args)[0]) / (
            2.0 * step[j])
    return Fn


@pytest.mark.parametrize("disc", ["heun", "euler"])
@pytest.mark.parametrize("rule", ["zone_entry", "return_point"])
@pytest.mark.parametrize("name", list(ZONES))
def test_offset_jacobian_matches_central_differences(name, rule, disc):
    zone, V, x0, m = ZONES[name]
    est = AdaptiveEstimator(P, adapt=("dT",), discretisation=disc, memory=rule)
    assert est.n == 8 and est.dT_index == 7
    x = np.array(x0 + [DT])
    mem = _anchor(P, *m)
    kin = _anchor(P, m[0] - DT, *m[1:])  # the kinetics' anchor, at T1 - dT
    if rule == "zone_entry":
        args = (V, zone, mem, kin)
    else:
        drv = law_drivers(P, KINETICS[zone], x[0] - DT, x[4])[0]
        margin = 0.5 * (P.C_M if zone == EST_ZONE_B else 1.0)
        args = (V, zone, mem, kin, (drv - margin, -math.inf))
    xn, F = est.transition(x, *args)
    Fn = _fd(est, x, args)
    atol = 1e-6 * np.outer(SCALE, 1.0 / SCALE)
    assert np.allclose(F, Fn, rtol=1e-3, atol=atol), np.max(np.abs(F - Fn) / (atol + np.abs(Fn)))
    # dT really moves the fractions (the column is not trivially zero) and is a random walk
    assert abs(F[2, 7]) + abs(F[3, 7]) > 1e-7
    assert xn[7] == DT and F[7, 7] == 1.0 and not F[7, :7].any()


@settings(max_examples=25, deadline=None)
@given(dT=st.floats(-4.0, 4.0), zone_name=st.sampled_from(list(ZONES)),
       rule=st.sampled_from(["zone_entry", "return_point"]))
def test_offset_equals_the_plant_functions_with_shifted_temperatures(dT, zone_name, rule):
    """The estimator with offset dT and nominal parameters makes the same step as the
    estimator without an offset on a wire whose A_S, A_F, M_S, M_F are all + dT (the
    equations are the plant's, only the temperature they are given is shifted)."""
    zone, V, x0, m = ZONES[zone_name]
    a = AdaptiveEstimator(P, adapt=("dT",), memory=rule)
    ps = _shifted(dT)
    b = StateEstimator(ps, memory=rule)
    x = np.array(x0 + [dT])
    xa, Fa, xb, Fb, mem_a, mem_b = _steps_against_shifted(a, b, ps, x, dT, zone, V, m, rule)
    assert np.allclose(xa[:7], xb, rtol=0, atol=1e-9)
    assert np.allclose(Fa[:7, :7], Fb, rtol=1e-7, atol=1e-9)
    # the zone conditions shift with the temperatures too
    vals = a.outputs(x, mem_a)[0]
    assert a._zone_of(vals, V, dT) == b._zone_of(b.outputs(x[:7], mem_b)[0], V)


def test_no_offset_is_todays_filter_bitwise():
    """dT fixed at 0 (not estimated): the base filter's numbers, zone-entry rule too."""
    for rule in ("return_point", "zone_entry"):
        a = StateEstimator(P, memory=rule)
        b = AdaptiveEstimator(P, adapt=(), use_resistance=False, memory=rule)
        from sma_plant.model import Actuator

        plant = Actuator(P, sigma=200.0, h=15.0, noise=True, noise_seed=3, memory=rule)
        for k in range(2400):
            v = 1.0 if 200 <= k < 2000 else 0.0
            plant.step(v)
            ea = a.step(v, plant.state.strain_measured)
            eb = b.step(v, plant.state.strain_measured)
            assert (ea.T1, ea.sigma, ea.h, ea.xi, ea.nis) == (eb.T1, eb.sigma, eb.h, eb.xi,
                                                              eb.nis)


def test_bounds_are_a_projection_that_moves_the_correlated_states():
    est = AdaptiveEstimator(P, adapt=("dT",))
    i = est.idx["dT"]
    P0 = est._kf.P
    P0[i, i] = 4.0
    P0[0, 0] = 4.0
    P0[0, i] = P0[i, 0] = 3.0  # T1 and dT strongly correlated
    est._kf.x[i] = 7.0
    t1 = float(est._kf.x[0])
    est._guard()
    assert est.x[i] == pytest.approx(5.0, abs=1e-6)
    # the projection took the correlated T1 with it (a clamp would not)
    assert est.x[0] == pytest.approx(t1 - 2.0 * 3.0 / 4.0, rel=1e-6)
    assert est.P[i, i] < 1e-6


def test_offset_is_held_where_no_law_moves_and_learns_in_a_transformation():
    """Until a law moves a fraction the offset is not observable: its gain
    is zero (the Schmidt update), it stays exactly 0; heating through the austenite window
    on a wire whose transformation temperatures are +1.5 degC moves it towards +1.5."""
    from sma_plant.model import Actuator
    from sma_plant.model.self_sensing import ResistanceSensor

    plant = Actuator(_shifted(1.5), sigma=200.0, h=15.0, noise=True, noise_seed=5)
    sensor = ResistanceSensor(seed=6)
    est = AdaptiveEstimator(P, adapt=("dT",))
    v, seen = 0.0, []
    for k in range(int(14.0 / P.t_s)):
        s = plant.state
        r, var = sensor.measure(v, s.r_el)
        e = est.step(v, s.strain_measured, resistance=r, resistance_variance=var)
        seen.append((est.at_initial_rest, e.dT_correction))
        v = 1.0 if k * P.t_s >= 1.0 else 0.0
        plant.step(v)
    held = [c for rest, c in seen if rest]
    assert held and all(c == 0.0 for c in held)
    assert 0.5 < e.dT_correction < 3.0
    assert e.dT_correction_std < 1.5
