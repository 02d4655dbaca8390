"""The glue shared by the offline loop and the controller nodes: strain_error,
reference_changed, SwitchedController (fixed/variable behind one command, bumpless
switch), and the message view EstimateView (no rclpy)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
from sma_controller.experiments.loop import ErrorController
from sma_controller.nodes.inputs import EstimateView
from sma_controller.control.pid import FixedPid, SwitchedController, VariablePid, VariablePidOptions
from sma_controller.control.zones import ControlZone, reference_changed, strain_error
from sma_plant.model import Parameters

P = Parameters.thesis()
Z = ControlZone


def _est(T1, T2=50.0, sigma=200.0, h=15.0, xi=0.5, strain=0.03, r_el=30.0):
    return SimpleNamespace(T1=T1, T2=T2, sigma=sigma, h=h, xi=xi, strain=strain, r_el=r_el)


def _inputs(n, seed=1):
    rng = np.random.default_rng(seed)
    zones = [Z.D] * 20 + [Z.A] * 60 + [Z.H] * 40 + [Z.E] * 40 + [Z.B] * 40
    zones = (zones * (n // len(zones) + 1))[:n]
    for k in range(n):
        r = 0.03 if (k // 50) % 2 else 0.01
        y = r + 8e-4 * math.sin(k / 13.0) + float(rng.normal(0.0, 1e-4))
        # the estimated strain: near the measured one, not equal
        yield r, y, int(zones[k]), _est(40.0 + 40.0 * math.sin(k / 90.0) ** 2,
                                        T2=30.0 + k * 0.05, h=10.0 + k * 0.02,
                                        strain=y + 5e-5 * math.cos(k / 7.0))


def test_strain_error_and_reference_changed():
    assert strain_error(0.03, 0.045) == 0.03 - 0.045
    assert strain_error(0.03, 0.045) < 0.0  # too long: heat
    assert not reference_changed(None, 3)
    assert not reference_changed(2, 2)
    assert reference_changed(2, 3)


def test_fixed_is_the_loops_error_controller_bitwise():
    sc = SwitchedController(P, "fixed")
    ec = ErrorController(FixedPid.from_params(P))
    for k, (r, y, zone, est) in enumerate(_inputs(400)):
        a = sc.command(k * 0.005, r, y, zone, est)
        b = ec.command(k * 0.005, r, y, zone, est)
        assert a == b
    assert sc.fixed.integral_term == ec.pid.integral_term
    assert sc.status() == ec.pid.status()


def test_variable_is_variable_pid_update_bitwise():
    sc = SwitchedController(P)  # default: variable, error on the estimated strain
    vp = VariablePid(P)
    assert sc.variable.options.error_source == "estimate"
    volts = []
    for k, (r, y, zone, est) in enumerate(_inputs(400)):
        a = sc.command(k * 0.005, r, y, zone, est)
        # the measured error and the reference, as the command passes them (the measured
        # clamp and guard, the trim and the pending contraction read them)
        assert a == vp.update(zone, strain_error(r, est.strain), est,
                              measured_error=strain_error(r, y), reference=r)
        assert sc.strain_used(y, est) == est.strain
        volts.append(a)
    assert sc.status() == vp.status()
    assert len(set(volts)) > 50 and 0.0 <= min(volts) and max(volts) <= P.V_SAT


def test_variable_with_the_measured_error_and_the_fixed_use_y():
    opts = VariablePidOptions.thesis()
    sc = SwitchedController(P, variable=VariablePid(P, options=opts))
    vp = VariablePid(P, options=opts)
    volts = []
    for k, (r, y, zone, est) in enumerate(_inputs(400)):
        a = sc.command(k * 0.005, r, y, zone, est)
        assert a == vp.update(zone, r - y, est)
        assert sc.strain_used(y, est) == y
        volts.append(a)
    assert len(set(volts)) > 50
    assert SwitchedController(P, "fixed").strain_used(0.02, _est(50.0)) == 0.02


def test_switch_hands_the_integral_term_over_and_resets_nothing_else():
    sc = SwitchedController(P, "fixed")
    for k, (r, y, zone, est) in enumerate(_inputs(200)):
        sc.command(k * 0.005, r, y, zone, est)
    i_fixed = sc.fixed.integral_term
    assert i_fixed > 0.0
    frozen = sc.fixed.status()
    assert sc.select("variable") is True
    assert sc.kind == "variable" and sc.active is sc.variable
    assert sc.variable.integral_term == min(i_fixed, sc.variable.gains.integral_max)
    # the next step continues from the handed-over integral: same as a VariablePid that
    # was given it
    ref = VariablePid(P)
    ref.handover(i_fixed)
    est = _est(70.0)
    assert sc.command(0.0, 0.02, 0.021, Z.E, est) == ref.update(
        Z.E, ref.error_for(0.02, 0.021, est), est, measured_error=0.02 - 0.021)
    assert sc.fixed.status() == frozen  # the one left is frozen, untouched
    assert sc.select("variable") is False
    with pytest.raises(ValueError, match="controller"):
        sc.select("pid")
    assert sc.kind == "variable"
    # back to fixed: the variable integral term (<= 1 V) fits into the fixed bounds
    i_var = sc.variable.integral_term
    sc.select("fixed")
    assert sc.fixed.integral_term == i_var
    assert sc.fixed._core.prev_error is None


def test_handover_clamps_and_refuses_non_finite():
    f = FixedPid.from_params(P)  # integral term bounds [0, 1.6] V
    f.handover(5.0)
    assert f.integral_term == pytest.approx(1.6)
    f.handover(math.nan)
    assert f.integral_term == 0.0
    v = VariablePid(P)
    v.handover(-3.0)
    assert v.integral_term == 0.0
    with pytest.raises(ValueError):
        SwitchedController(P, "neither")


def test_set_model_changes_v_sat():
    sc = SwitchedController(P, "fixed")
    sc.set_model(Parameters.from_dict({"V_SAT": 0.5}, P))
    assert sc.command(0.0, 0.01, 0.05, Z.D, _est(50.0)) == 0.5
    sc.select("variable")
    assert sc.command(0.0, 0.01, 0.05, Z.D, _est(50.0)) == 0.5


def test_estimate_view_maps_the_message_fields():
    msg = SimpleNamespace(t1=70.0, t2=50.0, xi_s=0.4, xi_t=0.1, xi=0.5, strain=0.03,
                          r_el=31.5, sigma=201.0, h=14.0, estimator_zone=1, stale=False,
                          tick=12)
    e = EstimateView(msg)
    assert (e.T1, e.T2, e.xi_s, e.xi_t, e.xi, e.strain, e.r_el, e.sigma, e.h) == (
        70.0, 50.0, 0.4, 0.1, 0.5, 0.03, 31.5, 201.0, 14.0)
    assert e.zone == 1 and e.stale is False and e.tick == 12 and e.finite()
    with pytest.raises(AttributeError):
        e.T1 = 3.0
    msg.h = math.nan
    assert EstimateView(msg).bad_fields() == ["h"]
