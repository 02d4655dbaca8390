"""Transformation memory of the plant (MODEL.md section 6, revised; issue 12).

(a) Dither invariance: the same mean V^2 as a constant voltage, a tick-by-tick alternation
    of +-10 % and +-50 % of V^2, and a 20 Hz PWM of the same mean give strains within
    2e-4 (PWM 5e-4) after 300 s in the middle of a transformation window (austenite on
    heating, stress-induced martensite on cooling) at 150, 200 and 250 MPa, h = 15, on the
    return-point rule; the thesis's zone-entry rule fails the same test.
(b) Return-point memory: heat into the window, cool a few kelvin without reaching the
    other window, heat again: the fractions stay put until the previous extreme and the
    strain then resumes the uninterrupted curve (within 1e-5); the zone-entry rule misses.
(c) The major loop (P1 windows) is the same on both rules; the zone-entry rule is the
    model before issue 12 (its figures are those of the thesis comparison).

The mean V^2 of a window is computed, not guessed: the steady power of the lumped model
(:func:`steady_temperatures`) that holds T1 at the middle of the window, times R_el at the
fractions of the window's middle (xi = 0.5 on the major loop's law). No-noise plant.
"""

from __future__ import annotations


import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sma_plant.model.dither import (
    INPUTS,
    dither_run,
    dither_voltage,
    enter_austenite_window,
    heat_to_austenite,
    mid_window_v2,
    minor_loop,
)
from sma_plant.model import (
    MEMORY_RETURN_POINT,
    MEMORY_RETURN_POINT_CROSSING,
    MEMORY_RULES,
    MEMORY_ZONE_ENTRY,
    RETURN_POINT_RULES,
    ZONE_AUSTENITE,
    ZONE_NONE,
    ZONE_STRESS_MARTENSITE,
    Actuator,
    LawMemory,
    Memory,
    Parameters,
    check_memory,
    forward_fractions,
    fractions,
    law_drivers,
    rest_fractions,
)

P = Parameters.thesis()
DT = 0.005
H = 15.0
SECONDS = 300.0
TOL = INPUTS


def mid_window_v2_of(sigma: float, window: str) -> float:
    return mid_window_v2(P, sigma, window, H)[0]


def test_memory_rules_and_default():
    assert MEMORY_RULES == (MEMORY_RETURN_POINT, MEMORY_ZONE_ENTRY,
                            MEMORY_RETURN_POINT_CROSSING)
    assert RETURN_POINT_RULES == (MEMORY_RETURN_POINT, MEMORY_RETURN_POINT_CROSSING)
    assert Actuator(P).memory_rule == MEMORY_RETURN_POINT
    for bad in ("thesis", "", None, 1):
        with pytest.raises(ValueError, match="memory"):
            Actuator(P, memory=bad)
        with pytest.raises(ValueError, match="return_point, zone_entry"):
            check_memory(bad)


#: (sigma, window, memory) of the dither test: both windows at three loads on the
#: return-point and thesis rules, at 200 MPa on return_point_crossing (the same law but for
#: the anchor of a law entered across its window's start)
DITHER_CASES = [(s, w, m) for m in (MEMORY_RETURN_POINT, MEMORY_ZONE_ENTRY)
                for w in ("austenite", "martensite") for s in (150.0, 200.0, 250.0)] + [
    (200.0, w, MEMORY_RETURN_POINT_CROSSING) for w in ("austenite", "martensite")]


@pytest.mark.timeout(900)  # 4 x 60000 steps: 5-10 s here, minutes on a loaded machine
@pytest.mark.parametrize(("sigma", "window", "memory"), DITHER_CASES)
def test_dither_invariance_mid_window(sigma, window, memory):
    """MODEL.md 6 (a): constant, +-10 %, +-50 % tick-by-tick and 20 Hz PWM of the same
    mean V^2, 300 s: strains within 2e-4 (PWM 5e-4) on the return-point rule; the
    zone-entry rule fails the same test."""
    runs = {kind: dither_run(sigma, window, kind, memory, SECONDS, H) for kind in TOL}
    eps0, xi0, T0 = (runs["const"][k] for k in ("strain", "xi", "T1"))
    # the constant input sits inside the window (mid-transformation), not at an end
    assert 0.1 < xi0 < 0.9, (xi0, T0)
    dev = {kind: abs(runs[kind]["strain"] - eps0) for kind in TOL}
    if memory in RETURN_POINT_RULES:
        for kind, tol in TOL.items():
            assert dev[kind] <= tol, (kind, dev, runs)
    else:
        # the thesis rule is not dither invariant: at least one input misses its tolerance
        # (by far: 1e-3 to 2e-2 here)
        assert any(dev[kind] > 2.0 * tol for kind, tol in TOL.items() if tol), (dev, runs)


@pytest.mark.parametrize("memory", MEMORY_RULES)
@pytest.mark.parametrize("branch", ["heating", "cooling"])
def test_return_point_loop(branch, memory):
    """MODEL.md 6 (b): heat into the austenite window (0.8 V, xi about 0.5), cool a few
    kelvin (0.5 s at 0 V, above the martensite window), heat again; or the same on the
    martensite window (cool from full austenite, 0.5 s at 0.6 V, cool again): the
    fractions stay put until the previous extreme temperature, and 3 K past it the strain
    is that of the uninterrupted branch at the same T1 within 1e-5 (return-point rule);
    the thesis rule restarts the cosine law with zero slope at the re-entry and misses."""
    r = minor_loop(branch, memory)
    assert 1.0 < r["reversal_K"] < 8.0, r  # a few kelvin ...
    if branch == "heating":  # ... not into the other window
        assert r["T1_extreme"] - r["reversal_K"] > P.martensite_window(200.0)[0] + 1.0
    else:
        assert r["T1_extreme"] + r["reversal_K"] < P.austenite_window(200.0)[0] - 1.0
    if memory in RETURN_POINT_RULES:
        assert r["xi_change_until_back"] <= 1e-12, r
        assert r["miss"] <= 1e-5, r
    else:
        assert r["miss"] > 20 * 1e-5, r  # 3.5e-4 (heating) here


def _p1_windows(memory: str, sigma: float = 200.0):
    """T1 where xi first leaves 1 / reaches 0 on a 0.8 V heating, and where it first
    leaves 0 / reaches 1 on the cooling after it (MODEL.md 10 P1)."""
    act = Actuator(P, sigma=sigma, h=H, noise=False, memory=memory)
    marks = {}
    prev = act.state
    for k in range(int(400.0 / DT)):
        s = act.step(0.8 if k * DT < 100.0 else 0.0, DT)
        if "a_start" not in marks and s.xi < 1.0:
            marks["a_start"] = prev.T1
        if "a_end" not in marks and s.xi == 0.0:
            marks["a_end"] = s.T1
        if "a_end" in marks and "m_start" not in marks and s.xi > 0.0:
            marks["m_start"] = prev.T1
        if "m_start" in marks and "m_end" not in marks and s.xi >= 1.0 - 1e-12:
            marks["m_end"] = s.T1
        prev = s
    return marks, act


def test_p1_windows_are_the_same_on_both_rules():
    """MODEL.md 6 (c): the major loop is unchanged (76.4..83.6 and 71.4..56.4 degC at
    200 MPa), and so is the whole P1 trace: with no reversal inside a window the
    return-point and thesis rules integrate the same equations; return_point_crossing
    anchors each law at its window's start instead of the first step inside (the same
    windows, the end state within 1e-5)."""
    a_lo, a_hi = P.austenite_window(200.0)
    m_lo, m_hi = P.martensite_window(200.0)
    got = {}
    for memory in MEMORY_RULES:
        marks, act = _p1_windows(memory)
        assert abs(marks["a_start"] - a_lo) < 0.1 and abs(marks["a_end"] - a_hi) < 0.1
        assert abs(marks["m_start"] - m_lo) < 0.1 and abs(marks["m_end"] - m_hi) < 0.1
        got[memory] = (marks, act.state)
    (m1, s1), (m2, s2) = got[MEMORY_RETURN_POINT], got[MEMORY_ZONE_ENTRY]
    m3, s3 = got[MEMORY_RETURN_POINT_CROSSING]
    assert s3.strain == pytest.approx(s1.strain, abs=1e-5)
    assert s3.T1 == pytest.approx(s1.T1, abs=1e-2)
    assert m1 == pytest.approx(m2, abs=1e-9)
    assert s1.strain == pytest.approx(s2.strain, abs=1e-12)
    assert s1.T1 == pytest.approx(s2.T1, abs=1e-9)


@pytest.mark.parametrize("memory", MEMORY_RULES)
def test_energy_balance_under_dither(memory):
    """Electrical + latent heat = heat to the ambient + stored heat, to 1e-6 J over 60 s
    of a +-50 % dither in the austenite window (entered at 0.8 V) (a zone change on every tick: the
    return-point rule splits a step at the law's reach so that the latent heat starts
    there; without the split the balance missed by 0.1 J)."""
    v2 = mid_window_v2_of(200.0, "austenite")
    act = Actuator(P, sigma=200.0, h=H, noise=False, memory=memory)
    enter_austenite_window(act)
    changes = 0
    z = act.zone
    for k in range(int(60.0 / DT)):
        s = act.step(dither_voltage("dither50", v2, k), DT)
        changes += s.zone != z
        z = s.zone
    e = act.energy
    assert changes > 1000
    assert abs(e.electrical + e.latent - e.to_ambient - act.stored_heat()) < 1e-6


@pytest.mark.parametrize("memory", MEMORY_RULES)
def test_step_halving_under_dither(memory):
    """Halving the internal step changes the strain by less than 1e-4 after 30 s of a
    +-50 % dither in the austenite window (the dither itself is per 5 ms tick)."""
    v2 = mid_window_v2_of(200.0, "austenite")
    out = []
    for idt in (DT, DT / 2):
        act = Actuator(P, sigma=200.0, h=H, noise=False, memory=memory, internal_dt=idt)
        enter_austenite_window(act)
        for k in range(int(30.0 / DT)):
            act.step(dither_voltage("dither50", v2, k), DT)
        out.append(act.state.strain)
    assert abs(out[0] - out[1]) < 1e-4


def test_no_latent_heat_behind_the_reach():
    """Forward only (MODEL.md 6): a step whose law value lies behind the current fraction
    changes nothing and has dxi/dT1 = 0; on its reach it has the law's derivative."""
    sigma = 200.0
    xs0, xt0 = rest_fractions(P, sigma)
    m = Memory.at(P, P.austenite_window(sigma)[0] + 0.5, sigma, xs0, xt0, 0.05)
    T_reach = 80.0
    reach = law_drivers(P, ZONE_AUSTENITE, T_reach, sigma)
    fr, r2, ahead = forward_fractions(P, ZONE_AUSTENITE, T_reach - 0.5, sigma, m, reach)
    want = fractions(P, ZONE_AUSTENITE, T_reach, sigma, m)
    assert not ahead and r2 == reach
    assert fr[:2] == pytest.approx(want[:2], abs=1e-14) and fr[2:] == (0.0,) * 4
    fr, _, ahead = forward_fractions(P, ZONE_AUSTENITE, T_reach, sigma, m, reach)
    assert not ahead and fr[2] != 0.0
    fr, r3, ahead = forward_fractions(P, ZONE_AUSTENITE, T_reach + 0.5, sigma, m, reach)
    assert ahead and r3[0] > reach[0]
    assert fr == fractions(P, ZONE_AUSTENITE, T_reach + 0.5, sigma, m)
    # zone 2 (on cooling sigma_mart grows): behind = warmer than the reach
    m2 = Memory.at(P, 70.0, sigma, 0.0, 0.0, 0.01)
    reach = law_drivers(P, ZONE_STRESS_MARTENSITE, 65.0, sigma)
    fr, _, ahead = forward_fractions(P, ZONE_STRESS_MARTENSITE, 66.0, sigma, m2, reach)
    assert not ahead and fr[2:] == (0.0,) * 4
    assert fr[0] == pytest.approx(fractions(P, ZONE_STRESS_MARTENSITE, 65.0, sigma, m2)[0])


def test_law_memory_resumes_only_when_nothing_else_transformed():
    """MODEL.md 6 resume rule on LawMemory: resume after an idle zone, renew after another
    law changed a fraction, and on the first activation."""
    laws = LawMemory()
    a = Memory.at(P, 78.0, 200.0, 1.0, 0.0, 0.05)
    laws.activate(P, ZONE_AUSTENITE, a)
    assert laws.anchor is a  # first activation: renewed
    laws.reach = (55.0, laws.reach[1])
    laws.changed()
    laws.activate(P, ZONE_NONE, Memory.at(P, 79.0, 200.0, 0.6, 0.0, 0.04))
    laws.activate(P, ZONE_AUSTENITE, Memory.at(P, 78.9, 200.0, 0.6, 0.0, 0.04))
    assert laws.anchor is a and laws.reach[0] == 55.0  # resumed
    laws.activate(P, ZONE_STRESS_MARTENSITE, Memory.at(P, 70.0, 200.0, 0.6, 0.0, 0.04))
    laws.activate(P, ZONE_AUSTENITE, Memory.at(P, 70.1, 200.0, 0.6, 0.0, 0.04))
    assert laws.anchor is a  # zone 2 did not transform: still resumed
    laws.activate(P, ZONE_STRESS_MARTENSITE, Memory.at(P, 70.0, 200.0, 0.6, 0.0, 0.04))
    laws.changed()  # zone 2 formed martensite
    b = Memory.at(P, 70.1, 200.0, 0.7, 0.0, 0.045)
    laws.activate(P, ZONE_AUSTENITE, b)
    assert laws.anchor is b  # renewed after a real reversal


@settings(max_examples=12, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(sigma=st.floats(150.0, 250.0), window=st.sampled_from(["austenite", "martensite"]),
       amp=st.floats(0.0, 0.6), pattern=st.sampled_from(["alternate", "random", "pwm"]),
       duty=st.integers(2, 8), seed=st.integers(0, 2 ** 16))
def test_random_dither_keeps_invariants_and_tracks_the_constant_input(
        sigma, window, amp, pattern, duty, seed):
    """Random dithers of the same mean V^2 (tick-by-tick alternation, random signs, PWM of
    random duty at 20 Hz) on the return-point rule: fractions in [0, 1], the energy
    balance closes, and after 60 s the strain is within 5e-4 of the constant input's."""
    rng = np.random.default_rng(seed)
    v2 = mid_window_v2_of(sigma, window)
    n = int(60.0 / DT)
    if pattern == "alternate":
        v2s = v2 * (1.0 + amp * np.where(np.arange(n) % 2 == 1, 1.0, -1.0))
    elif pattern == "random":
        v2s = v2 * (1.0 + amp * rng.choice([-1.0, 1.0], n))
    else:
        on = np.arange(n) % 10 < duty
        v2s = np.where(on, v2 * 10.0 / duty, 0.0)
    v2s = np.clip(v2s, 0.0, P.V_SAT ** 2)
    out = []
    for series in (np.full(n, v2), v2s):
        act = Actuator(P, sigma=sigma, h=H, noise=False)
        if window == "martensite":
            heat_to_austenite(act)
        e0 = act.energy.electrical - act.energy.to_ambient + act.energy.latent
        q0 = act.stored_heat()
        for x in np.sqrt(series).tolist():
            s = act.step(x, DT)
            assert 0.0 <= s.xi_s <= 1.0 and 0.0 <= s.xi_t <= 1.0 and s.xi <= 1.0 + 1e-12
        e = act.energy
        assert abs((e.electrical - e.to_ambient + e.latent - e0) - (act.stored_heat() - q0)) \
            < 1e-6
        out.append(act.state.strain)
    assert abs(out[1] - out[0]) < 5e-4, out


# --------------------------------------------------------------------------------------
# return_point_crossing: a law entered across its window's start is anchored at the start


def test_window_start_anchor_moves_only_a_driver_that_crossed_the_start():
    """:func:`window_start_anchor`: zone 1 at T_aust = A_S, zone 2 at sigma_mart =
    sigma_S_cr, the thermal law at T1 = M_S, the detwinning at sigma = sigma_S_cr, the
    fractions unchanged; an entry whose driver was already inside the window (or never
    reached it) keeps its own state (the same object)."""
    from sma_plant.model import (ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_THERMAL_MARTENSITE,
                                 window_start_anchor)

    s = 200.0
    t_in = P.A_S + s / P.C_A + 0.01  # 0.01 K inside the austenite window
    e = Memory.at(P, t_in, s, 0.9, 0.05, 0.05)
    a = window_start_anchor(P, ZONE_AUSTENITE, e, t_in - 0.02, s)
    assert a is not e and a.T_aust == P.A_S and (a.xi_s, a.xi_t, a.eps) == (0.9, 0.05, 0.05)
    assert a.T1 == pytest.approx(P.A_S + s / P.C_A, abs=1e-12)
    assert window_start_anchor(P, ZONE_AUSTENITE, e, t_in - 0.005, s) is e  # inside before
    # zone 2: cooling across the stress-induced martensite start
    t_m = P.M_S + (s - P.sigma_S_cr) / P.C_M - 0.01
    e2 = Memory.at(P, t_m, s, 0.0, 0.0, 0.01)
    a2 = window_start_anchor(P, ZONE_STRESS_MARTENSITE, e2, t_m + 0.02, s)
    assert a2.sigma_mart == P.sigma_S_cr and a2.T1 == pytest.approx(t_m + 0.01, abs=1e-9)
    assert window_start_anchor(P, ZONE_STRESS_MARTENSITE, e2, t_m + 0.005, s) is e2
    # the thermal law (low load): T1 across M_S
    e3 = Memory.at(P, P.M_S - 0.01, 50.0, 0.0, 0.0, 0.0)
    assert window_start_anchor(P, ZONE_THERMAL_MARTENSITE, e3, P.M_S + 0.01, 50.0).T1 == P.M_S
    # detwinning: sigma across sigma_S_cr
    e4 = Memory.at(P, 30.0, P.sigma_S_cr + 0.1, 0.0, 1.0, 0.0)
    a4 = window_start_anchor(P, ZONE_CONSTANT_STRESS_MARTENSITE, e4, 30.0, P.sigma_S_cr - 0.1)
    assert a4.sigma == P.sigma_S_cr and a4.T1 == 30.0
    # the law's value at the anchor is the entry's fractions (continuity at the start)
    xs, xt = fractions(P, ZONE_AUSTENITE, a.T1, s, a)[:2]
    assert (xs, xt) == pytest.approx((0.9, 0.05), abs=1e-12)


def _heating_end_strain(memory: str, dA: float) -> float:
    """Strain after 4 s at 0.8 V from a rest at 70 degC into the austenite window, on a
    wire whose A_S (and so the window's start) is moved by ``dA`` [K]."""
    p = Parameters.from_dict({"A_S": P.A_S + dA}, P)
    act = Actuator(p, sigma=200.0, h=H, noise=False, t_inf=70.0, memory=memory)
    for _ in range(800):
        s = act.step(0.8, DT)
    assert 0.05 < s.xi < 0.5, s  # inside the window: the law is at work
    return s.strain


def test_crossing_rule_does_not_depend_on_where_a_step_falls():
    """The strain after a heating into the austenite window, as A_S moves by 0.002 K
    steps over 0.05 K (one tick at 0.8 V raises T1 by about 0.01 K): on return_point
    it is a staircase (the law starts at the first tick inside the window and its cosine
    runs from there: jumps of 4e-5, nothing in between), on return_point_crossing a
    smooth function of A_S (every step the same small change, d eps / d A_S about 1e-3
    per K)."""
    d_as = np.linspace(0.0, 0.05, 26)
    jumps = {}
    for memory in (MEMORY_RETURN_POINT, MEMORY_RETURN_POINT_CROSSING):
        y = np.array([_heating_end_strain(memory, d) for d in d_as])
        jumps[memory] = np.abs(np.diff(y))
    step = jumps[MEMORY_RETURN_POINT]
    assert step.max() > 1e-5 and np.median(step) < 1e-9, step
    cross = jumps[MEMORY_RETURN_POINT_CROSSING]
    assert np.median(cross) > 1e-7 and cross.max() < 1.5 * np.median(cross), cross
