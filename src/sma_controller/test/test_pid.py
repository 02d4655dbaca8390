"""Tests of sma_controller.control.pid: the fixed (thesis) PID and the variable PID."""

import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sma_controller.control.pid import (
    ClampedIntegrator,
    FixedPid,
    VariablePid,
    VariablePidGains,
    VariablePidOptions,
)
from sma_controller.control.reference import Square
from sma_controller.control.zones import ControlZone, ZoneSelector
from sma_plant.model import Actuator, Parameters, resistance, thermal_rates

P = Parameters.thesis()
DT = 0.005
#: issue 15's "limits" tuning, the defaults before session 10: the mechanisms of the zone laws
#: and of the hold below are tested on it, the trim and the pending contraction against it
LIMITS = VariablePidGains.limits()
LIMITS_OPT = VariablePidOptions.limits()
Z = ControlZone


def est(T1=70.0, T2=50.0, sigma=200.0, h=15.0, xi=0.5, strain=0.03, **extra):
    return SimpleNamespace(T1=T1, T2=T2, sigma=sigma, h=h, xi=xi, strain=strain, **extra)


def thesis_pid(**kw):
    """The variable PID of thesis 9.1 (the presets, not the P6-tuned defaults)."""
    return VariablePid(P, VariablePidGains.thesis(), options=VariablePidOptions.thesis(), **kw)


# ---- integrator ---------------------------------------------------------------------------
def test_clamped_integrator_clamps_and_never_snaps():
    i = ClampedIntegrator(0.0, 1.0)
    assert i.add(0.6) == 0.6
    assert i.add(0.6) == 1.0
    assert i.add(-1.5) == 0.0
    i.add(0.9)
    i.set_bounds(0.0, 0.5)  # a narrower clamp leaves the value where it is ...
    assert i.value == 0.9
    assert i.add(0.1) == 0.9  # ... it cannot grow ...
    assert i.add(-0.1) == pytest.approx(0.8)  # ... but it can move back
    assert i.add(-0.1) == pytest.approx(0.7)
    with pytest.raises(ValueError):
        i.set_bounds(1.0, 0.0)


# ---- fixed PID ----------------------------------------------------------------------------
def test_fixed_pid_matches_hand_computed_sequence():
    pid = FixedPid()  # Kp -200, Ki -20, Kd 0, dt 5 ms, V_SAT 1
    # e:          -0.002            -0.002            -0.001            +0.001
    # int e:      -1e-5             -2e-5             -2.5e-5           -2e-5
    # P + Ki int: 0.4 + 2e-4        0.4 + 4e-4        0.2 + 5e-4        -0.2 + 4e-4 -> 0
    expected = [0.4002, 0.4004, 0.2005, 0.0]
    for e, v in zip([-0.002, -0.002, -0.001, 0.001], expected, strict=True):
        assert pid.update(e) == pytest.approx(v, abs=1e-12)
    assert pid.integral == pytest.approx(-2e-5)
    assert pid.integral_term == pytest.approx(4e-4)
    assert pid.saturated  # the last output was clamped to 0


def test_fixed_pid_integral_clamp_is_on_the_integral_of_e():
    pid = FixedPid(kp=0.0, ki=-20.0, v_sat=5.0, dt=1.0)
    outs = [pid.update(-0.03) for _ in range(4)]
    # integral of e: -0.03, -0.06, -0.08 (clamped), -0.08
    assert outs == pytest.approx([0.6, 1.2, 1.6, 1.6])
    assert pid.integral == pytest.approx(-0.08)
    assert pid.update(0.05) == pytest.approx(0.6)  # -0.08 + 0.05 = -0.03
    assert pid.update(0.05) == pytest.approx(0.0)  # +0.02 clamped to 0
    assert pid.integral == pytest.approx(0.0)
    assert pid.update(0.05) == 0.0


def test_fixed_pid_output_clamp_and_derivative():
    pid = FixedPid()
    assert pid.update(-0.01) == 1.0  # P alone is 2 V
    assert pid.saturated
    d = FixedPid(kp=0.0, ki=0.0, kd=-1.0)
    assert d.update(-0.001) == 0.0  # no derivative on the first tick
    assert d.update(-0.002) == pytest.approx(0.2)  # -1 * (-0.001 / 0.005)
    assert d.d_term == pytest.approx(0.2)


def thesis_form_pid(errors, kp=-200.0, ki=-20.0, lo=-0.08, hi=0.0, v_sat=1.0, dt=DT):
    """The thesis's formulation, written independently: integral of e clamped."""
    out, integ = [], 0.0
    for e in errors:
        integ = min(hi, max(lo, integ + e * dt))
        out.append(min(v_sat, max(0.0, kp * e + ki * integ)))
    return out


def test_fixed_pid_equals_the_thesis_formulation():
    rng = np.random.default_rng(11)
    # slow random walk of the error plus steps, so that both clamps are visited
    errors = np.cumsum(rng.normal(0.0, 2e-4, 6000)) + 0.004 * np.sign(
        np.sin(np.arange(6000) / 300.0))
    pid = FixedPid(kp=-200.0, ki=-20.0, dt=DT)
    ours = [pid.update(float(e)) for e in errors]
    theirs = thesis_form_pid(errors)
    assert np.max(np.abs(np.array(ours) - np.array(theirs))) < 1e-9
    assert min(ours) == 0.0 and max(ours) == 1.0  # both output clamps were exercised


def test_fixed_pid_gain_change_is_bumpless():
    pid = FixedPid()
    for _ in range(100):
        v_before = pid.update(-0.002)
    # thesis form would jump by (ki_new - ki) * integral = -20 * -1e-3 = 0.02 V
    assert pid.integral == pytest.approx(-0.001)
    pid.set_gains(ki=-40.0)
    v_after = pid.update(-0.002)
    assert abs(v_after - v_before) <= abs(-40.0 * -0.002 * DT) + 1e-12
    assert abs(v_after - v_before) < 0.01


def test_fixed_pid_non_finite_gives_zero_and_keeps_state():
    pid = FixedPid()
    pid.update(-0.002)
    i0 = pid.integral_term
    for bad in (math.nan, math.inf, -math.inf, None, "x"):
        assert pid.update(bad) == 0.0
        assert pid.fault
        assert pid.integral_term == i0
    assert pid.update(-0.002, dt=math.nan) == 0.0
    assert pid.update(-0.002, dt=0.0) == 0.0
    assert pid.update(-0.002) == pytest.approx(0.4004)  # continues as if nothing happened
    assert not pid.fault
    assert pid.update(1e307) == 0.0  # overflow of Kp e to -inf: 0 V, no NaN


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(kp=200.0), "kp"),
        (dict(ki=1.0), "ki"),
        (dict(kd=math.nan), "kd"),
        (dict(integral_min=0.1, integral_max=0.0), "integral_min"),
        (dict(v_sat=0.0), "v_sat"),
        (dict(dt=-0.005), "dt"),
    ],
)
def test_fixed_pid_validation(kw, name):
    with pytest.raises(ValueError, match=name):
        FixedPid(**kw)


def test_fixed_pid_set_gains_is_all_or_nothing():
    pid = FixedPid()
    with pytest.raises(ValueError, match="ki"):
        pid.set_gains(kp=-100.0, ki=5.0)
    assert (pid.kp, pid.ki) == (-200.0, -20.0)


# ---- variable PID: scheduling -------------------------------------------------------------
@pytest.mark.parametrize(
    "T2, h, kp, ki",
    [
        (20.0, 35.0, -3000.0, -600.0),  # cold silicone: factor 3, high convection
        (90.0, 5.0, -1000.0, -190.0),  # hot silicone: factor 1, low convection
        (55.0, 20.0, -2000.0, -390.0),  # halfway: factor 2, Ki -195
        (10.0, 50.0, -3000.0, -600.0),  # clamped outside the ranges
        (100.0, 1.0, -1000.0, -190.0),
    ],
)
def test_zone_a_gain_modulation(T2, h, kp, ki):
    pid = thesis_pid()
    got_kp, got_ki, got_kd = pid.zone_gains(Z.A, est(T2=T2, h=h))
    assert (got_kp, got_ki, got_kd) == pytest.approx((kp, ki, 0.0))
    # the default (P6) Kp is 5 times the thesis's, modulated alike; Ki is the thesis's
    tuned_kp, tuned_ki, _ = VariablePid(P).zone_gains(Z.A, est(T2=T2, h=h))
    assert (tuned_kp, tuned_ki) == pytest.approx((5.0 * kp, ki))


def test_defaults_are_the_trim_contract_hold_tuning_and_limits_p6_thesis_presets():
    # the defaults since session 10 are issue 15's "trim_contract_hold" tuning: the
    # "limits" tuning (the defaults before) with the measured trim
    d, g = VariablePidGains(), VariablePidGains.limits()
    assert d.hold_ki_trim == 3000.0 and g.hold_ki_trim == 0.0
    assert {k for k in d.field_names() if getattr(d, k) != getattr(g, k)} == {"hold_ki_trim"}
    o, lo = VariablePidOptions(), VariablePidOptions.limits()
    assert (o.return_after_free_heating, o.heat_pending_contraction) == (True, True)
    assert (lo.return_after_free_heating, lo.heat_pending_contraction) == (False, False)
    assert lo == replace(o, return_after_free_heating=False, heat_pending_contraction=False)
    for preset in (VariablePidOptions.p6(), VariablePidOptions.thesis()):
        assert (preset.return_after_free_heating, preset.heat_pending_contraction) == (
            False, False)
    p6, t = VariablePidGains.p6(), VariablePidGains.thesis()
    assert (g.a_kp, g.hold_margin, g.hold_ke, g.hold_deadband) == (-5000.0, 0.5, 1e4, 1.5e-4)
    assert (g.hold_kc, g.hold_kc_deadband, g.hold_kc_max, g.hold_kc_delay) == (
        3e4, 5e-5, 10.0, 2.0)
    assert (g.hold_short_deadband, g.hold_ki_short) == (1.5e-4, 0.0)  # off: the mirror
    assert (p6.hold_ke, p6.hold_deadband, p6.hold_kc) == (2000.0, 3e-4, 0.0)
    assert (p6.hold_short_deadband, p6.hold_ki_short) == (3e-4, 0.0)
    assert {k for k in g.field_names() if getattr(g, k) != getattr(p6, k)} == {
        "hold_ke", "hold_deadband", "hold_short_deadband", "hold_kc"}
    assert (t.a_kp, t.hold_margin) == (-1000.0, 2.0)
    assert {k for k in g.field_names() if getattr(p6, k) != getattr(t, k)} == {"a_kp",
                                                                              "hold_margin"}
    assert VariablePidGains.thesis(e_kp=-100.0) == t.replace(e_kp=-100.0)
    assert VariablePidGains.thesis(a_kp=-2000.0).a_kp == -2000.0
    with pytest.raises(ValueError, match="unknown"):
        VariablePidGains.thesis(a_kpp=-1.0)
    assert VariablePid(P).gains == d and VariablePid(P).options == VariablePidOptions()
    # the same zone-a tick: the thesis PID acts on e, the default one on e - 8e-4 with
    # a Kp of -5000 (saturated)
    e = est(T2=90.0, h=35.0)
    assert thesis_pid().update(Z.A, -1e-4, e) == pytest.approx(0.1 + 200.0 * 1e-4 * DT)
    assert VariablePid(P).update(Z.A, -1e-4, e) == 1.0


def test_zone_gains_table():
    pid = VariablePid(P)
    e = est()
    assert pid.zone_gains(Z.B, e) == (-300.0, -20.0, 0.0)
    assert pid.zone_gains(Z.C, e) == (-300.0, -20.0, 0.0)
    assert pid.zone_gains(Z.D, e) == (-10000.0, 0.0, 0.0)
    assert pid.zone_gains(Z.E, e) == (-200.0, -20.0, 0.0)
    kp_f, ki_f, _ = pid.zone_gains(Z.F, e)
    kp_a, ki_a, _ = pid.zone_gains(Z.A, e)
    assert abs(kp_f) < abs(kp_a) and abs(ki_f) < abs(ki_a)  # "small gains"


def test_zone_d_gives_full_voltage_and_unknown_zero():
    pid = VariablePid(P)
    assert pid.update(Z.D, -0.001, est()) == 1.0
    assert pid.integral_term == 0.0  # P only
    assert pid.update(Z.UNKNOWN, -0.01, est()) == 0.0


def test_zone_b_idle_until_e_negative_then_gradual():
    pid = VariablePid(P)
    errors = np.linspace(0.002, -0.002, 401)
    out = [pid.update(Z.B, float(e), est(T1=65.0)) for e in errors]
    i0 = int(np.argmax(errors < 0))
    assert all(v == 0.0 for v in out[:i0])
    assert out[-1] > 0.5
    assert max(np.diff(out)) < 0.01  # raised gradually, no step
    # latched: once armed, a small positive error does not drop it to 0 V at once
    i_term = pid.integral_term
    assert i_term > 0.01
    v = pid.update(Z.B, 1e-5, est(T1=65.0))
    assert v == pytest.approx(-300.0 * 1e-5 + i_term + (-20.0) * 1e-5 * DT)
    assert v > 0.0
    # a new stay in b starts idle again
    pid.update(Z.E, 0.001, est())
    assert pid.update(Z.B, 1e-4, est(T1=65.0)) == 0.0
    assert pid.status().mode == "idle"


def test_zone_b_idle_drains_the_integral():
    pid = VariablePid(P, LIMITS, options=LIMITS_OPT)
    for _ in range(200):
        pid.update(Z.E, -0.002, est())
    assert pid.integral_term > 0.0
    for _ in range(2000):
        assert pid.update(Z.B, 0.005, est(T1=65.0)) == 0.0
    assert pid.integral_term == 0.0  # drained to the 0 V floor, not below


def test_zone_g_eps_max():
    pid = VariablePid(P)
    assert pid.update(Z.G, 0.01, est(xi=1.0, strain=0.055)) == 0.0
    v = pid.update(Z.G, 0.01, est(xi=1.0, strain=0.0605))
    assert v == pytest.approx(1000.0 * 0.0005)
    # the measured strain can be given instead of the estimate's
    assert pid.update(Z.G, 0.01, est(xi=1.0, strain=0.055), strain=0.0601) == pytest.approx(0.1)


def test_t_max_derating_in_every_zone():
    g = VariablePidGains(t_max=110.0, t_max_band=5.0)
    pid = VariablePid(P, g)
    for zone in (Z.A, Z.B, Z.D, Z.E, Z.F, Z.H):
        pid.reset()
        assert pid.update(zone, -0.05, est(T1=110.0, T2=60.0)) == 0.0
        pid.reset()
        assert pid.update(zone, -0.05, est(T1=115.0, T2=60.0)) == 0.0
        pid.reset()
        v = pid.update(zone, -0.05, est(T1=107.5, T2=60.0))
        assert v <= 0.5 + 1e-12
    pid.reset()
    assert pid.update(Z.D, -0.05, est(T1=107.5)) == pytest.approx(0.5)
    assert pid.status().t_max_limited


# ---- variable PID: holding zone h ----------------------------------------------------------
def test_hold_feedforward_keeps_t1_still_at_the_target():
    pid = thesis_pid()
    target = pid.hold_target(200.0, 0.0)
    assert target == pytest.approx(P.martensite_window(200.0)[0] + 2.0)  # 73.37 degC
    T2, h, xi, strain = 60.0, 35.0, 0.3, 0.015
    v = pid.update(Z.H, 0.0, est(T1=target, T2=T2, h=h, xi=xi, strain=strain))
    r_el = resistance(P, strain, xi)
    assert v == pytest.approx(math.sqrt((target - T2) / P.R_t1 * r_el))
    dT1, _ = thermal_rates(P, v, target, T2, r_el, h, P.T_inf, True)
    assert abs(dT1) < 1e-9
    # warmer than the target: less power (cooling towards it); much warmer: 0 V
    assert pid.update(Z.H, 0.0, est(T1=target + 1.0, T2=T2, h=h, xi=xi, strain=strain)) < v
    assert pid.update(Z.H, 0.0, est(T1=target + 10.0, T2=T2, h=h, xi=xi,
                                    strain=strain)) == 0.0
    # colder: more power
    assert pid.update(Z.H, 0.0, est(T1=target - 1.0, T2=T2, h=h, xi=xi, strain=strain)) > v


def test_hold_uses_the_estimated_resistance_when_given():
    pid = thesis_pid()
    target = pid.hold_target(200.0, 0.0)
    v = pid.update(Z.H, 0.0, est(T1=target, T2=60.0, r_el=0.25))
    assert v == pytest.approx(math.sqrt((target - 60.0) / P.R_t1 * 0.25))


def test_hold_target_moves_with_the_error_beyond_the_deadband():
    pid = VariablePid(P, VariablePidGains.p6())
    base = pid.hold_target(200.0, 0.0)
    assert pid.hold_target(200.0, -2e-4) == base  # inside the 3e-4 deadband (P6)
    assert pid.hold_target(200.0, 2e-4) == base
    assert pid.hold_target(200.0, -1.3e-3) == pytest.approx(base + 2000.0 * 1e-3)
    assert pid.hold_target(200.0, 1.3e-3) == pytest.approx(base - 2000.0 * 1e-3)
    lim = VariablePid(P)  # "limits": 1.5e-4 and 10000 degC per unit strain
    assert lim.hold_target(200.0, -1e-4) == base
    assert lim.hold_target(200.0, -2.5e-4) == pytest.approx(base + 1e4 * 1e-4)
    assert pid.hold_target(200.0, -1.0) == pytest.approx(110.0 - 5.0)  # capped
    # at a higher load the martensite start, hence the target, is higher
    assert pid.hold_target(250.0, 0.0) == pytest.approx(base + 50.0 / P.C_M)
    # entered inside the b band after a cooling: just above the entry temperature
    assert pid.hold_target(200.0, 0.0, t1_entry=64.0) == pytest.approx(64.5)


def test_hold_records_the_entry_temperature():
    pid = VariablePid(P)
    pid.update(Z.B, -1e-4, est(T1=64.0))
    v1 = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0))
    # target 64.5: P = (64.5 - 55)/R_t1 + 0.5 * 0.5
    r_el = resistance(P, 0.03, 0.5)
    assert v1 == pytest.approx(math.sqrt(((64.5 - 55.0) / P.R_t1 + 0.25) * r_el))
    pid.update(Z.H, 0.0, est(T1=66.0, T2=55.0))  # the entry temperature is kept
    v3 = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0))
    assert v3 == pytest.approx(v1)


def _hold_voltage(target, T1=64.0, T2=55.0):
    r_el = resistance(P, 0.03, 0.5)
    return math.sqrt(((target - T2) / P.R_t1 + 0.5 * (target - T1)) * r_el)


def test_hold_too_short_side_cools_with_a_narrow_dead_zone_and_an_integral():
    # the "recovery" values (off in the limits tuning); entered after a cooling at 64 degC (target
    # 64.5), the approach done (e = 0); then the estimate converges to a wire 1.5e-4 short
    recovery = LIMITS.replace(hold_short_deadband=5e-5, hold_ki_short=5000.0)
    pid = VariablePid(P, recovery, options=LIMITS_OPT)
    pid.update(Z.B, -1e-4, est(T1=64.0))
    assert pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0)) == pytest.approx(_hold_voltage(64.5))
    for k in range(1, 201):
        v = pid.update(Z.H, 1.5e-4, est(T1=64.0, T2=55.0))
        # P beyond hold_short_deadband 5e-5: 1e4 * 1e-4 = 1 degC; the integral 5000 * 1e-4
        # degC per s; the creep action does not count the elongation back to r
        shift = 1.0 + 5000.0 * 1e-4 * DT * k
        assert v == pytest.approx(_hold_voltage(64.5 - shift), rel=1e-9)
    # the integral stays when the wire is back within the dead zone (no wind-back)
    assert pid.update(Z.H, 4e-5, est(T1=64.0, T2=55.0)) == pytest.approx(
        _hold_voltage(64.5 - 0.5), rel=1e-9)
    # bounded by hold_kc_max (10 degC), besides the proportional part
    for _ in range(20000):
        v = pid.update(Z.H, 1.5e-4, est(T1=50.0, T2=40.0))
    assert v == pytest.approx(_hold_voltage(64.5 - 1.0 - 10.0, T1=50.0, T2=40.0), rel=1e-9)
    # a new hold starts from 0
    pid.update(Z.B, -1e-4, est(T1=64.0))
    assert pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0)) == pytest.approx(_hold_voltage(64.5))
    # both must say short: with a measured error at r, the estimate alone does not act
    for _ in range(100):
        v = pid.update(Z.H, 1.5e-4, est(T1=64.0, T2=55.0), measured_error=0.0)
    assert v == pytest.approx(_hold_voltage(64.5), rel=1e-9)
    # and the smaller of the two is read: the measured error 1e-4 short (measured minus
    # estimated error -5e-5 throughout, so its low-pass is exact)
    pid.update(Z.B, -1e-4, est(T1=64.0))
    pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-5e-5)
    v = pid.update(Z.H, 1.5e-4, est(T1=64.0, T2=55.0), measured_error=1e-4)
    assert v == pytest.approx(_hold_voltage(64.5 - 0.5 - 5000.0 * 5e-5 * DT), rel=1e-9)
    # the too-long side keeps its dead zone (1.5e-4) and has no integral
    pid.update(Z.B, -1e-4, est(T1=64.0))
    pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0))
    assert pid.update(Z.H, -1.4e-4, est(T1=64.0, T2=55.0)) == pytest.approx(
        _hold_voltage(64.5), rel=1e-9)
    # the limits tuning: one dead zone of 1.5e-4 on both sides, no integral, the estimate read
    d = VariablePid(P, LIMITS, options=LIMITS_OPT)
    d.update(Z.B, -1e-4, est(T1=64.0))
    d.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=0.0)
    for _ in range(400):
        v = d.update(Z.H, 1.4e-4, est(T1=64.0, T2=55.0), measured_error=3e-4)
    assert v == pytest.approx(_hold_voltage(64.5), rel=1e-9)
    v = d.update(Z.H, 2e-4, est(T1=64.0, T2=55.0), measured_error=0.0)  # e, not min(e, e_m)
    assert v == pytest.approx(_hold_voltage(64.5 - 1e4 * 5e-5), rel=1e-9)
    # P6 tuning: one dead zone of 3e-4 on both sides, no integral
    p6 = VariablePid(P, VariablePidGains.p6(), options=VariablePidOptions.p6())
    p6.update(Z.B, -1e-4, est(T1=64.0))
    p6.update(Z.H, 0.0, est(T1=64.0, T2=55.0))
    for _ in range(400):
        v = p6.update(Z.H, 2.9e-4, est(T1=64.0, T2=55.0))
    assert v == pytest.approx(_hold_voltage(64.5))
    with pytest.raises(ValueError, match="hold_ki_short"):
        LIMITS.replace(hold_ki_short=-1.0)


def test_hold_creep_action_raises_the_target_as_far_as_the_wire_creeps():
    pid = VariablePid(P, LIMITS.replace(hold_kc_delay=0.0), options=LIMITS_OPT)
    pid.update(Z.B, -1e-4, est(T1=64.0))
    assert pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0)) == pytest.approx(_hold_voltage(64.5))
    # creeping to 1e-4 longer than at the start of the hold: beyond hold_kc_deadband
    # (5e-5), still inside hold_deadband (1.5e-4): 30000 degC per unit strain beyond
    for k in range(1, 101):
        e = -1e-4 * k / 100
        v = pid.update(Z.H, e, est(T1=64.0, T2=55.0))
        assert v == pytest.approx(_hold_voltage(64.5 + 3e4 * max(0.0, -e - 5e-5)), rel=1e-9)
    # a ratchet: when the estimate comes back (noise, the thermal strain of the heating)
    # the shift is kept (within hold_short_deadband: beyond it the too-short side acts)
    for e in (-4e-5, 0.0, 5e-5):
        assert pid.update(Z.H, e, est(T1=64.0, T2=55.0)) == pytest.approx(
            _hold_voltage(64.5 + 1.5), rel=1e-9)
    # bounded by hold_kc_max
    v = pid.update(Z.H, -1.4e-4, est(T1=67.2, T2=55.0))  # inside hold_deadband
    assert v == pytest.approx(_hold_voltage(64.5 + 2.7, T1=67.2), rel=1e-9)
    v = pid.update(Z.H, -1.4e-3, est(T1=87.0, T2=55.0))
    # hold_ke beyond hold_deadband: 1e4 (1.4e-3 - 1.5e-4) = 12.5; the creep shift 10
    assert v == pytest.approx(_hold_voltage(64.5 + 12.5 + 10.0, T1=87.0), rel=1e-9)
    # a new hold starts from 0
    pid.update(Z.B, -1e-4, est(T1=64.0))
    assert pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0)) == pytest.approx(_hold_voltage(64.5))
    # a hold that starts off r (a move that stopped 1e-4 past it) does not act
    pid.update(Z.B, -1e-4, est(T1=64.0))
    for _ in range(400):
        v = pid.update(Z.H, -1e-4, est(T1=64.0, T2=55.0))
    assert v == pytest.approx(_hold_voltage(64.5))
    # the creep is measured from the error hold_kc_delay (2 s) after the start of the hold
    pid = VariablePid(P, LIMITS, options=LIMITS_OPT)
    pid.update(Z.B, -1e-4, est(T1=64.0))
    for k in range(int(round(2.0 / DT))):  # the estimate catching up with the stop
        e = -2e-4 * (k + 1) * DT / 2.0
        v = pid.update(Z.H, e, est(T1=64.0, T2=55.0))
        assert v == pytest.approx(_hold_voltage(64.5 + 1e4 * max(0.0, -e - 1.5e-4)),
                                  rel=1e-9)
    v = pid.update(Z.H, -3e-4, est(T1=64.0, T2=55.0))  # then 1e-4 more: the creep
    assert v == pytest.approx(_hold_voltage(64.5 + 1e4 * 1.5e-4 + 3e4 * 5e-5), rel=1e-9)
    # no creep action in the P6 tuning
    p6 = VariablePid(P, VariablePidGains.p6(), options=LIMITS_OPT)
    p6.update(Z.B, -1e-4, est(T1=64.0))
    p6.update(Z.H, 0.0, est(T1=64.0, T2=55.0))
    for _ in range(400):
        v = p6.update(Z.H, -1e-4, est(T1=64.0, T2=55.0))
    assert v == pytest.approx(_hold_voltage(64.5))


# ---- variable PID: integrator, bumpless, faults -----------------------------------------------
def test_variable_gain_change_and_zone_change_are_bumpless():
    pid = thesis_pid()
    e = est(T2=40.0, h=20.0)
    for _ in range(300):
        v0 = pid.update(Z.A, -2e-4, e)
    i0 = pid.integral_term
    assert i0 > 0.1
    pid.set_gains(a_ki_high_h=-400.0, a_ki_low_h=-380.0)
    v1 = pid.update(Z.A, -2e-4, e)
    _, ki_new, _ = pid.zone_gains(Z.A, e)
    assert abs(v1 - v0) <= abs(ki_new * 2e-4 * DT) + 1e-12
    # zone a -> e with the same error: the integral term carries over
    i1 = pid.integral_term
    v2 = pid.update(Z.E, -2e-4, e)
    assert pid.integral_term == pytest.approx(i1 + (-20.0) * (-2e-4) * DT)
    assert v2 == pytest.approx(-200.0 * -2e-4 + pid.integral_term)


def test_variable_integral_clamp_and_conditional_integration():
    pid = VariablePid(P, LIMITS, options=LIMITS_OPT)
    for _ in range(4000):
        pid.update(Z.E, -0.002, est())  # 0.4 V of P, the integral grows to fill 1 V
    assert pid.voltage == 1.0
    assert 0.0 < pid.integral_term <= 0.6 + 2e-4  # stops where the output saturates
    plain = VariablePid(P, LIMITS, conditional_integration=False, options=LIMITS_OPT)
    for _ in range(6000):
        plain.update(Z.E, -0.002, est())
    assert plain.integral_term == pytest.approx(1.0)  # only the clamp (V_SAT) stops it
    for _ in range(10000):
        plain.update(Z.E, 0.01, est())
    assert plain.integral_term == 0.0  # the 0 V floor


def test_variable_non_finite_gives_zero_and_a_flag():
    pid = VariablePid(P)
    pid.update(Z.E, -0.002, est())
    i0 = pid.integral_term
    for field in ("T1", "T2", "sigma", "h", "xi", "strain"):
        for bad in (math.nan, math.inf):
            assert pid.update(Z.A, -0.002, est(**{field: bad})) == 0.0
            assert pid.fault and pid.status().fault
    assert pid.update(Z.A, math.nan, est()) == 0.0
    assert pid.update(Z.A, -0.002, est(), dt=math.inf) == 0.0
    assert pid.update(99, -0.002, est()) == 0.0
    assert pid.update(Z.A, -0.002, SimpleNamespace(T1=1.0)) == 0.0
    assert pid.integral_term == i0
    assert pid.update(Z.E, -0.002, est()) > 0.0
    assert not pid.fault


def test_status_fields():
    pid = VariablePid(P, LIMITS, options=LIMITS_OPT)
    pid.update(Z.E, -0.002, est())
    s = pid.status()
    assert (s.zone, s.kp, s.ki, s.kd) == (int(Z.E), -200.0, -20.0, 0.0)
    assert s.integral_term == pytest.approx(-20.0 * -0.002 * DT)
    assert s.integral == pytest.approx(-0.002 * DT)  # equivalent integral of e
    assert s.voltage == pytest.approx(0.4 + s.integral_term)
    assert not s.saturated and s.mode == "pid"
    assert set(s.as_dict()) >= {"zone", "kp", "ki", "kd", "integral", "voltage", "saturated"}


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(a_kp=1000.0), "a_kp"),
        (dict(bc_ki=0.5), "bc_ki"),
        (dict(d_kp=math.nan), "d_kp"),
        (dict(h_low=35.0, h_high=5.0), "h_low"),
        (dict(t2_cold=90.0, t2_hot=20.0), "t2_cold"),
        (dict(t2_factor_cold=0.0), "t2_factor_cold"),
        (dict(eps_max=6.0), "eps_max"),
        (dict(integral_min=1.0, integral_max=0.0), "integral_min"),
        (dict(hold_kt=-0.5), "hold_kt"),
        (dict(t_max=3.0, t_max_band=5.0), "t_max"),
    ],
)
def test_variable_gains_validation(kw, name):
    with pytest.raises(ValueError, match=name):
        VariablePidGains(**kw)


def test_variable_set_gains_validated_and_atomic():
    pid = VariablePid(P)
    with pytest.raises(ValueError, match="unknown"):
        pid.set_gains(a_kpp=-1.0)
    with pytest.raises(ValueError, match="e_ki"):
        pid.set_gains(e_kp=-100.0, e_ki=3.0)
    assert pid.gains == VariablePidGains()
    new = pid.set_gains(e_kp=-100.0)
    assert pid.gains.e_kp == -100.0 and new is pid.gains


# ---- invariants (hypothesis) ------------------------------------------------------------------
anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
physical = st.one_of(st.floats(-200.0, 400.0), anyfloat)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(-1, 9), physical, physical, physical, physical,
                          physical, physical, physical, st.booleans()),
                min_size=1, max_size=40))
def test_variable_output_always_in_range(steps):
    pid = VariablePid(P)
    for zone, e, T1, T2, sigma, h, xi, strain, change in steps:
        if change:
            pid.set_gains(a_kp=-500.0 if pid.gains.a_kp == -1000.0 else -1000.0)
        v = pid.update(zone, e, est(T1=T1, T2=T2, sigma=sigma, h=h, xi=xi, strain=strain))
        assert isinstance(v, float) and 0.0 <= v <= P.V_SAT
        assert pid.status().voltage == v
        assert 0.0 <= pid.integral_term <= 1.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(anyfloat, st.one_of(st.none(), st.floats(1e-4, 1.0), anyfloat)),
                min_size=1, max_size=40))
def test_fixed_output_always_in_range(steps):
    pid = FixedPid()
    for e, dt in steps:
        v = pid.update(e, dt)
        assert isinstance(v, float) and 0.0 <= v <= 1.0
        assert math.isfinite(pid.integral)
        assert -0.08 - 1e-12 <= pid.integral <= 0.0


# ---- closed loop on the plant (ground truth as the estimate) --------------------------------
def test_variable_pid_tracks_a_square_on_the_plant():
    act = Actuator(P, sigma=200.0, h=35.0, noise=True, noise_seed=2)
    ref = Square(period=60.0, time_high=20.0, low=0.01, high=0.03, delay=0.0)
    sel = ZoneSelector(P)
    pid = VariablePid(P)
    s = act.state
    last = 0
    seen, errors = set(), {}
    for k in range(int(80.0 / DT)):
        t = k * DT
        r, idx = ref.value(t), ref.step_index(t)
        e = r - s.strain_measured
        z = sel.update(s.T1, s.sigma, s.xi, s.xi_s, e, s.strain_measured,
                       reference_changed=idx != last)
        last = idx
        v = pid.update(z, pid.error_for(r, s.strain_measured, s), s)  # r - true strain
        assert 0.0 <= v <= 1.0
        s = act.step(v, DT)
        assert s.T1 < pid.gains.t_max
        seen.add(z)
        if k in (int(19.0 / DT), int(59.0 / DT), int(79.0 / DT)):
            errors[k] = r - s.strain
    assert {Z.D, Z.A, Z.H, Z.B} <= seen
    assert all(abs(e) < 1e-3 for e in errors.values())  # within 0.1 % strain


# ---- the hold's measured trim (issue 15) ----------------------------------------------------
TRIM = LIMITS.replace(hold_ki_trim=3000.0)  # = VariablePidGains() since session 10


def test_measured_trim_integrates_the_measured_error_the_estimate_does_not_see():
    # the estimate says r (e = 0), the measurement 3e-4 too long throughout (its low-pass of
    # measured - estimated error is then exact); entered after a cooling at 64 degC
    pid = VariablePid(P, TRIM, options=LIMITS_OPT)
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=-3e-4)
    for k in range(1, 101):
        v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-3e-4)
        # the move has not reached r: dead zone hold_trim_reach 6e-5, the target rises at
        # 3000 * 2.4e-4 degC/s; the proportional part and the creep action read e = 0
        assert v == pytest.approx(_hold_voltage(64.5 + 3000.0 * 2.4e-4 * DT * k), rel=1e-9)
    # anti-windup: at the ceiling (a cold estimate asks for more than V_SAT) it stays (the
    # first tick there still integrates: the saturation is the previous tick's, and so on
    # the tick after)
    for _ in range(50):
        assert pid.update(Z.H, 0.0, est(T1=20.0, T2=20.0), measured_error=-3e-4) == 1.0
    v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-3e-4)
    assert v == pytest.approx(_hold_voltage(64.5 + 3000.0 * 2.4e-4 * DT * 101), rel=1e-9)
    # bounded by hold_trim_max (15 degC)
    for _ in range(20000):
        v = pid.update(Z.H, 0.0, est(T1=80.0, T2=70.0), measured_error=-3e-4)
    assert v == pytest.approx(_hold_voltage(64.5 + 15.0, T1=80.0, T2=70.0), rel=1e-9)
    # a new hold starts from 0
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=-3e-4)
    v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-3e-4)
    assert v == pytest.approx(_hold_voltage(64.5 + 3000.0 * 2.4e-4 * DT), rel=1e-9)
    # off in the limits tuning: the same inputs leave the target at 64.5
    d = VariablePid(P, LIMITS, options=LIMITS_OPT)
    d.update(Z.B, 0.0, est(T1=64.0), measured_error=-3e-4)
    for _ in range(100):
        v = d.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-3e-4)
    assert v == pytest.approx(_hold_voltage(64.5), rel=1e-9)


def test_measured_trim_dead_zone_widens_once_the_move_has_reached_r():
    pid = VariablePid(P, TRIM)
    # a move that reached r: the measurement crossed it (both errors within 6e-5)
    pid.update(Z.B, 5e-4, est(T1=64.0), measured_error=5e-4)
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=0.0)
    pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=0.0)
    # then 2.5e-4 too long by the measurement: inside hold_trim_deadband (3e-4), no trim
    for _ in range(2000):
        v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-2.5e-4)
    assert v == pytest.approx(_hold_voltage(64.5), rel=1e-9)
    # the too-short side keeps the narrow dead zone (cooling costs nothing): 1e-4 short
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=0.0)
    pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=0.0)
    for _ in range(2000):
        v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=1e-4)
    assert v < _hold_voltage(64.5 - 0.5)
    # the fall is bounded by hold_trim_max_cool (3 degC; a cooler wire, so that the hold
    # keeps a positive power and the anti-windup at 0 W does not act)
    for _ in range(40000):
        v = pid.update(Z.H, 0.0, est(T1=61.0, T2=40.0), measured_error=1e-4)
    assert v == pytest.approx(_hold_voltage(64.5 - 3.0, T1=61.0, T2=40.0), rel=1e-9)
    # beyond hold_trim_deadband on the too-long side the trim acts again
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=0.0)
    pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=0.0)
    for _ in range(400):
        v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-6e-4)
    assert v > _hold_voltage(64.5 + 0.5)
    # a new move (the controller left its hold) starts with the narrow dead zone again
    pid.update(Z.D, -1e-3, est(T1=64.0), measured_error=-1e-3)
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=-2.5e-4)
    for _ in range(400):
        v = pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=-2.5e-4)
    assert v > _hold_voltage(64.5 + 0.2)


def test_measured_trim_goes_on_cooling_a_move_the_estimate_ends_early():
    # an elongation: the estimate leads it by 3e-4 throughout (the filters of measured -
    # estimated error are then exact); it says 1e-4 past r while the measurement says 2e-4
    # short, and the zone selector enters h (its noisy measured error crossed 0)
    for gains, expect_cooling in ((TRIM, True), (LIMITS, False)):
        pid = VariablePid(P, gains, options=LIMITS_OPT)
        pid.update(Z.B, 5e-4, est(T1=64.0), measured_error=8e-4)
        pid.update(Z.B, -1e-4, est(T1=64.0), measured_error=2e-4)
        v = pid.update(Z.H, -1e-4, est(T1=64.0, T2=55.0), measured_error=2e-4)
        assert (v == 0.0) is expect_cooling
        assert pid.status().mode == ("approach" if expect_cooling else "hold")
        # the approach ends when the bias-corrected error has reached r
        v = pid.update(Z.H, -2.5e-4, est(T1=64.0, T2=55.0), measured_error=5e-5)
        assert v > 0.0 and pid.status().mode == "hold"


def test_measured_trim_validation():
    for name in ("hold_ki_trim", "hold_trim_deadband", "hold_trim_reach", "hold_trim_max",
                 "hold_trim_max_cool"):
        with pytest.raises(ValueError, match=name):
            VariablePidGains(**{name: -1.0})
    with pytest.raises(ValueError, match="hold_trim_cutoff_hz"):
        VariablePidGains(hold_trim_cutoff_hz=0.0)
    with pytest.raises(ValueError, match="hold_trim_reach"):
        VariablePidGains(hold_trim_reach=4e-4, hold_trim_deadband=3e-4)


def _biased_hold_run(gains, t1_bias, duration=30.0):
    """A contraction 5.55 -> 2 % on the plant (h = 35, noise seed 3), the zone a -> h switch
    where the true strain reaches r, the estimate the true state with T1 and T2
    ``t1_bias`` degC high: the true error [fraction] at the end."""
    act = Actuator(P, sigma=200.0, h=35.0, noise=True, noise_seed=3)
    pid = VariablePid(P, gains, options=LIMITS_OPT)
    r, s, zone = 0.02, act.state, Z.A
    for _ in range(int(duration / DT)):
        e_ = est(T1=s.T1 + t1_bias, T2=s.T2 + t1_bias, sigma=s.sigma, h=s.h, xi=s.xi,
                 strain=s.strain)
        if zone == Z.A and s.strain <= r:
            zone = Z.H
        s = act.step(pid.update(zone, r - e_.strain, e_, measured_error=r - s.strain_measured),
                     DT)
    return r - s.strain


def test_measured_trim_brings_a_biased_hold_back_into_the_band_on_the_plant():
    # the hold works in estimated temperatures: with T1 read 12 degC high the target that
    # keeps the phase is 12 degC too cold, the return elongation runs on and the
    # proportional action and the creep action (at most 10 degC) leave the wire out of the
    # 1e-3 settling band; the trim, on the measured error, brings it back within its
    # dead zone (3e-4, the move reached r)
    assert _biased_hold_run(LIMITS, 12.0) < -1e-3
    assert abs(_biased_hold_run(TRIM, 12.0)) < 4.5e-4


def test_return_after_free_heating_skips_the_contraction_overshoot_after_d():
    # d heated to the measured reference (the zone selector's hold_after_free_heating);
    # the wire 1e-4 past r: the default aims on at r - 6e-4 at the ceiling, the option
    # lets it return at 0 V; entered from a, both keep the heat phase
    for options, v_d, v_a in ((LIMITS_OPT, 1.0, 1.0),
                              (replace(LIMITS_OPT, return_after_free_heating=True), 0.0,
                               1.0)):
        pid = VariablePid(P, options=options)
        pid.update(Z.D, -1e-3, est(T1=80.0))
        assert pid.update(Z.H, 1e-4, est(T1=80.0, T2=60.0)) == v_d
        assert pid.status().mode == "approach"
        pid = VariablePid(P, options=options)
        pid.update(Z.A, -1e-3, est(T1=80.0))
        assert pid.update(Z.H, 1e-4, est(T1=80.0, T2=60.0)) == v_a
    with pytest.raises(ValueError, match="return_after_free_heating"):
        VariablePidOptions(return_after_free_heating=1)


def test_hold_entered_from_e_is_entered_as_after_a_cooling():
    # the zone selector's hold_after_free_cooling: an elongation that reached r in e (1e-4
    # past it) is held, not heated on to r - contraction_overshoot as after a or d
    pid = VariablePid(P, LIMITS, options=LIMITS_OPT)
    pid.update(Z.E, 5e-4, est(T1=64.0), measured_error=5e-4)
    v = pid.update(Z.H, -1e-4, est(T1=64.0, T2=55.0), measured_error=-1e-4)
    assert v == pytest.approx(_hold_voltage(64.5), rel=1e-9)
    assert pid.status().mode == "hold"
    # still short (both errors): the approach at 0 V goes on, as after b
    pid = VariablePid(P, LIMITS, options=LIMITS_OPT)
    pid.update(Z.E, 5e-4, est(T1=64.0), measured_error=5e-4)
    assert pid.update(Z.H, 2e-4, est(T1=64.0, T2=55.0), measured_error=2e-4) == 0.0
    assert pid.status().mode == "approach"


# ---- trim_window_guard (issue 15, session 11) -------------------------------------------------
WINDOW = replace(LIMITS_OPT, trim_window_guard=True)


def test_trim_window_guard_stops_the_trims_fall_at_the_estimates_martensite_start():
    # a hold entered after a cooling at 72 degC, above the martensite start at 200 MPa
    # (T_cool 71.37 degC): target min(72.5, T_cool + 0.5); then the measurement says the
    # wire is 1e-4 short (the trim's too-short side cools, at most hold_trim_max_cool)
    t_cool = VariablePid(P).t_cool(200.0)
    assert t_cool == pytest.approx(47.0 + (200.0 - 36.7) / 6.7)
    for options, floor in ((LIMITS_OPT, t_cool + 0.5 - 3.0), (WINDOW, t_cool)):
        pid = VariablePid(P, TRIM, options=options)
        pid.update(Z.B, 5e-4, est(T1=72.0), measured_error=5e-4)
        pid.update(Z.B, 0.0, est(T1=72.0), measured_error=0.0)
        pid.update(Z.H, 0.0, est(T1=72.0, T2=40.0), measured_error=0.0)
        for _ in range(40000):
            v = pid.update(Z.H, 0.0, est(T1=72.0, T2=40.0), measured_error=1e-4)
        # the guard stops the fall where the target reaches T_cool (within one tick's step
        # of the integral, 3000 * 4e-5 * 5 ms)
        lo = _hold_voltage(floor - 6e-4, T1=72.0, T2=40.0)
        assert lo <= v <= _hold_voltage(floor + 1e-12, T1=72.0, T2=40.0)
    # the floor is the martensite start at the *estimated* load: at 180 MPa 68.39 degC
    # (the hold's target starts at T_cool + 0.5 there, and falls by 0.5 degC only)
    pid = VariablePid(P, TRIM, options=WINDOW)
    t_low = pid.t_cool(180.0)
    assert t_low == pytest.approx(47.0 + (180.0 - 36.7) / 6.7)
    pid.update(Z.B, 5e-4, est(T1=72.0, sigma=180.0), measured_error=5e-4)
    pid.update(Z.B, 0.0, est(T1=72.0, sigma=180.0), measured_error=0.0)
    for _ in range(40000):
        v = pid.update(Z.H, 0.0, est(T1=72.0, T2=40.0, sigma=180.0), measured_error=1e-4)
    assert (_hold_voltage(t_low - 6e-4, T1=72.0, T2=40.0) <= v
            <= _hold_voltage(t_low + 1e-12, T1=72.0, T2=40.0))


def test_trim_window_guard_ends_the_approach_by_the_estimate_inside_the_window():
    # as test_measured_trim_goes_on_cooling_a_move_the_estimate_ends_early: the estimate
    # says 1e-4 past r, the measurement 2e-4 short. With the guard, an estimate below its
    # martensite start (64 < 71.37 degC at 200 MPa) ends the approach by its own error; one
    # above it (72 degC, or 70 degC at an estimated 180 MPa: T_cool 68.4) goes on by e_T
    for options, T1, sigma, cooling in ((LIMITS_OPT, 64.0, 200.0, True),
                                        (WINDOW, 64.0, 200.0, False),
                                        (WINDOW, 72.0, 200.0, True),
                                        (WINDOW, 70.0, 180.0, True)):
        pid = VariablePid(P, TRIM, options=options)
        pid.update(Z.B, 5e-4, est(T1=T1, sigma=sigma), measured_error=8e-4)
        pid.update(Z.B, -1e-4, est(T1=T1, sigma=sigma), measured_error=2e-4)
        v = pid.update(Z.H, -1e-4, est(T1=T1, T2=55.0, sigma=sigma), measured_error=2e-4)
        assert (v == 0.0) is cooling
        assert pid.status().mode == ("approach" if cooling else "hold")
    # without the measured trim the option changes nothing
    for options in (LIMITS_OPT, WINDOW):
        pid = VariablePid(P, LIMITS, options=options)
        pid.update(Z.B, 5e-4, est(T1=64.0), measured_error=8e-4)
        pid.update(Z.B, -1e-4, est(T1=64.0), measured_error=2e-4)
        assert pid.update(Z.H, -1e-4, est(T1=64.0, T2=55.0), measured_error=2e-4) > 0.0
    assert VariablePidOptions().trim_window_guard is False
    with pytest.raises(ValueError, match="trim_window_guard"):
        VariablePidOptions(trim_window_guard=1)


# ---- heat_pending_contraction (issue 15) ------------------------------------------------------
PENDING = replace(LIMITS_OPT, heat_pending_contraction=True)


def _held(options, gains=TRIM, r=0.0138):
    """A variable PID in a hold that reached r (entered after a cooling at 64 degC)."""
    pid = VariablePid(P, gains, options=options)
    pid.update(Z.B, 5e-4, est(T1=64.0), measured_error=5e-4, reference=r)
    pid.update(Z.B, 0.0, est(T1=64.0), measured_error=0.0, reference=r)
    for _ in range(10):
        pid.update(Z.H, 0.0, est(T1=64.0, T2=55.0), measured_error=0.0, reference=r)
    return pid


def test_pending_contraction_is_heated_at_the_ceiling_in_b():
    # r steps down by 2e-4 (inside the zone selector's deadband); the selector leaves h
    # for b (the estimator's zone at the hold). b's PID gives a few tens of mV (its Kp
    # on 2e-4), the option the ceiling until e and e_T are within hold_trim_reach of r
    for options, full in ((LIMITS_OPT, False), (PENDING, True)):
        pid = _held(options)
        pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136)
        v = pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136)
        assert (v == 1.0) is full
        assert (pid.status().mode == "full") is full
        if not full:
            assert v < 0.2
    # the ceiling ends when the move has reached r (e and e_T within 6e-5, the filtered
    # measured error within 6e-5 + measured_guard): b's law again
    pid = _held(PENDING)
    pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136)
    for _ in range(400):  # the bias-corrected error follows the measured one
        v = pid.update(Z.B, -5e-5, est(T1=64.0), measured_error=-5e-5, reference=0.0136)
    assert v < 0.2 and pid.status().mode != "full"
    # and does not come back when the wire is then too long again (the move reached r)
    v = pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136)
    assert v < 0.2 and pid.status().mode != "full"


def test_pending_contraction_stops_where_the_raw_measurement_crosses_r():
    # the filtered errors lag a fast contraction: on a tick whose raw measured error says
    # the wire is already past r (in h: past r - contraction_overshoot, the heat phase's
    # aim) the ceiling stops (b's law, or 0 V in h), and comes back while the move is
    # still pending and the raw measurement says too long again
    pid = _held(PENDING)
    pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136)
    assert pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136) == 1.0
    v = pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=1e-5, reference=0.0136)
    assert v < 0.2 and pid.status().mode != "full"
    assert pid.update(Z.B, -2e-4, est(T1=64.0), measured_error=-2e-4, reference=0.0136) == 1.0
    pid = _held(PENDING)
    assert pid.update(Z.H, -2e-4, est(T1=64.0, T2=55.0), measured_error=-2e-4,
                      reference=0.0136) == 1.0
    v = pid.update(Z.H, -2e-4, est(T1=64.0, T2=55.0), measured_error=1e-5, reference=0.0136)
    assert v == 1.0  # past r, not yet past r - 6e-4
    v = pid.update(Z.H, -2e-4, est(T1=64.0, T2=55.0), measured_error=7e-4, reference=0.0136)
    assert v == 0.0 and pid.status().mode == "approach"
    assert pid.update(Z.H, -2e-4, est(T1=64.0, T2=55.0), measured_error=-2e-4,
                      reference=0.0136) == 1.0


def test_pending_contraction_across_a_reference_step_inside_the_hold():
    # the zone selector keeps h on a step inside its deadband when the estimator sees no
    # transformation: the hold (dead zone 1.5e-4, the trim's 3e-4 after the move reached
    # r) would not move; the option starts the heat phase of the approach (to r - 6e-4)
    for options, full in ((LIMITS_OPT, False), (PENDING, True)):
        pid = _held(options)
        v = pid.update(Z.H, -2e-4, est(T1=64.0, T2=55.0), measured_error=-2e-4,
                       reference=0.0136)
        assert (v == 1.0) is full
        assert pid.status().mode == ("approach" if full else "hold")
    # a step of r no larger than hold_trim_reach is not a new move
    pid = _held(PENDING)
    v = pid.update(Z.H, -5e-5, est(T1=64.0, T2=55.0), measured_error=-2e-4,
                   reference=0.0138 - 5e-5)
    assert v < 1.0 and pid.status().mode == "hold"
    # without the reference the hold cannot tell a step from a drift: no new move
    pid = _held(PENDING)
    v = pid.update(Z.H, -2e-4, est(T1=64.0, T2=55.0), measured_error=-2e-4)
    assert v < 1.0 and pid.status().mode == "hold"


def test_pending_contraction_goes_on_in_e_after_d_but_not_after_an_elongation():
    # a contraction in d (the estimator sees free heating) handed to e at -5e-4 by the
    # zone selector: e's PID at -4e-4 gives little, the option the ceiling
    for options, full in ((LIMITS_OPT, False), (PENDING, True)):
        pid = _held(options)
        pid.update(Z.D, -1e-2, est(T1=64.0), measured_error=-1e-2, reference=0.004)
        pid.update(Z.D, -2e-3, est(T1=70.0), measured_error=-2e-3, reference=0.004)
        v = pid.update(Z.E, -4e-4, est(T1=75.0), measured_error=-4e-4, reference=0.004)
        assert (v == 1.0) is full
        if not full:
            assert v < 0.5
    # an elongation (e_T > 0 at the start of the move) that ran past r: no ceiling
    pid = _held(PENDING)
    pid.update(Z.B, 2e-3, est(T1=64.0), measured_error=2e-3, reference=0.0158)
    pid.update(Z.B, 1e-3, est(T1=64.0), measured_error=1e-3, reference=0.0158)
    v = pid.update(Z.E, -4e-4, est(T1=62.0), measured_error=-4e-4, reference=0.0158)
    assert v < 0.5 and pid.status().mode != "full"
    with pytest.raises(ValueError, match="heat_pending_contraction"):
        VariablePidOptions(heat_pending_contraction=1)
