"""Tests of sma_controller.control.zones: estimator zones and the control zone selector."""

import math

import numpy as np
import pytest
from sma_controller.control.zones import (
    THESIS_ZONE_SELECTOR,
    ControlZone,
    EstimatorZone,
    ZoneSelector,
    lowpass_alpha,
    transformation_zone,
)
from sma_plant.model import Parameters

P = Parameters.thesis()
DT = 0.005
Z = ControlZone
EZ = EstimatorZone


# ---- zone codes ---------------------------------------------------------------------------
def test_zone_codes_match_the_messages():
    assert [int(z) for z in EstimatorZone] == [0, 1, 2, 3]
    assert {z.name: int(z) for z in ControlZone} == {
        "UNKNOWN": 0, "A": 1, "B": 2, "C": 3, "D": 4, "E": 5, "F": 6, "G": 7, "H": 8}


# ---- transformation_zone ---------------------------------------------------------------------
def test_windows_at_200_mpa_are_the_model_md_numbers():
    # MODEL.md 2: austenite over T1 = 76.4..83.6, stress martensite over 71.4..56.4 degC
    a0, a1 = P.austenite_window(200.0)
    m0, m1 = P.martensite_window(200.0)
    assert (round(a0, 1), round(a1, 1), round(m0, 1), round(m1, 1)) == (76.4, 83.6, 71.4, 56.4)


@pytest.mark.parametrize(
    "T1, dT1, xi, expected",
    [
        (76.0, 1.0, 1.0, EZ.NONE),  # below the austenite start
        (76.5, 1.0, 1.0, EZ.A),
        (80.0, 1.0, 0.5, EZ.A),
        (83.5, 1.0, 0.01, EZ.A),
        (84.0, 1.0, 0.01, EZ.NONE),  # past the finish
        (80.0, -1.0, 0.5, EZ.NONE),  # cooling inside the austenite window
        (80.0, 0.0, 0.5, EZ.NONE),  # at rest
        (80.0, 1.0, 0.0, EZ.NONE),  # nothing left to transform
    ],
)
def test_heating_through_the_austenite_window_at_200_mpa(T1, dT1, xi, expected):
    assert transformation_zone(P, T1, 200.0, dT1, 0.0, xi, xi) == expected


@pytest.mark.parametrize(
    "T1, dT1, xi_s, expected",
    [
        (72.0, -1.0, 0.0, EZ.NONE),  # above the martensite start
        (71.0, -1.0, 0.0, EZ.B),
        (64.0, -1.0, 0.5, EZ.B),
        (56.6, -1.0, 0.9, EZ.B),
        (56.0, -1.0, 0.99, EZ.NONE),  # past the finish (sigma_mart > sigma_F_cr)
        (64.0, 1.0, 0.5, EZ.NONE),  # heating inside the martensite window
        (64.0, -1.0, 1.0, EZ.NONE),  # fully detwinned already
    ],
)
def test_cooling_through_the_martensite_window_at_200_mpa(T1, dT1, xi_s, expected):
    # the corrected sign: cooling at constant load gives dsigma_mart = -C_M dT1 > 0
    assert transformation_zone(P, T1, 200.0, dT1, 0.0, xi_s, xi_s) == expected


@pytest.mark.parametrize(
    "T1, dT1, xi, expected",
    [
        (40.0, -1.0, 0.3, EZ.C),
        (40.0, 0.0, 0.3, EZ.C),  # dT1 <= 0
        (33.0, -1.0, 0.9, EZ.C),
        (40.0, 1.0, 0.3, EZ.NONE),  # heating
        (40.0, -1.0, 1.0, EZ.NONE),  # fully martensitic
        (31.0, -1.0, 0.3, EZ.NONE),  # below M_F
        (50.0, -1.0, 0.3, EZ.B),  # above M_S at 100 MPa: stress martensite
    ],
)
def test_thermal_martensite_below_ms_at_100_mpa(T1, dT1, xi, expected):
    assert transformation_zone(P, T1, 100.0, dT1, 0.0, 0.0, xi) == expected


def test_no_zone_c_above_sigma_f_cr_and_non_finite_inputs():
    assert transformation_zone(P, 40.0, 200.0, -1.0, 0.0, 0.5, 0.5) == EZ.NONE
    for bad in (math.nan, math.inf, -math.inf):
        assert transformation_zone(P, bad, 200.0, 1.0, 0.0, 0.5, 0.5) == EZ.NONE
        assert transformation_zone(P, 80.0, 200.0, bad, 0.0, 0.5, 0.5) == EZ.NONE
        assert transformation_zone(P, 64.0, bad, -1.0, 0.0, 0.5, 0.5) == EZ.NONE


def test_rates_combine_as_t_aust_and_sigma_mart():
    # loading at constant T1 lowers T_aust (no a) and raises sigma_mart (b)
    assert transformation_zone(P, 64.0, 200.0, 0.0, 5.0, 0.5, 0.5) == EZ.B
    # unloading at constant T1 raises T_aust: austenite forms (a)
    assert transformation_zone(P, 80.0, 200.0, 0.0, -5.0, 0.5, 0.5) == EZ.A
    # heating while loading: dT_aust = 1 - 7/7.4 > 0 and dsigma_mart = 7 - 6.7 > 0;
    # at 800 MPa, T1 = 159 both windows hold and a wins (tested first)
    assert transformation_zone(P, 159.0, 800.0, 1.0, 7.0, 0.5, 0.5) == EZ.A
    assert transformation_zone(P, 159.0, 800.0, 1.0, 7.0, 0.5, 0.0) == EZ.B


# ---- filters -----------------------------------------------------------------------------
def test_lowpass_alpha_is_the_matched_pole_discretisation():
    assert lowpass_alpha(50.0, DT) == pytest.approx(1.0 - math.exp(-2 * math.pi * 50 * DT))
    assert lowpass_alpha(math.inf, DT) == 1.0


def test_derivative_filter_step_response():
    sel = ZoneSelector(P)
    a = lowpass_alpha(50.0, DT)
    slope = 4.0  # degC/s ramp starting at tick 1
    sel.update(60.0, 200.0, 1.0, 1.0, 0.0, 0.05)
    assert sel.dT1 == 0.0  # no previous sample
    for k in range(1, 6):
        sel.update(60.0 + slope * DT * k, 200.0, 1.0, 1.0, 0.0, 0.05)
        assert sel.dT1 == pytest.approx(slope * (1.0 - (1.0 - a) ** k))
    assert sel.dsigma == 0.0
    assert sel.dT_aust == pytest.approx(sel.dT1)
    assert sel.dsigma_mart == pytest.approx(-P.C_M * sel.dT1)


# ---- selector sequences ------------------------------------------------------------------
def heating_ramp(sel, T_start=60.0, rate=5.0, n=1200, e_cross_T=80.0):
    """Heating at 200 MPa; xi falls through the austenite window; e < 0 until T1 reaches
    e_cross_T, then > 0. Returns the zones and temperatures."""
    a0, a1 = P.austenite_window(200.0)
    zones, temps = [], []
    for k in range(n):
        T1 = T_start + rate * DT * k
        xi = min(1.0, max(0.0, (a1 - T1) / (a1 - a0)))
        e = -0.005 if T1 < e_cross_T else 0.0005
        zones.append(sel.update(T1, 200.0, xi, xi, e, 0.05 - 1e-4 * k * DT))
        temps.append(T1)
    return zones, temps


def first(zones, zone):
    return zones.index(zone)


def test_heating_ramp_gives_d_then_a_then_h_when_e_reaches_zero():
    sel = ZoneSelector(P)
    zones, temps = heating_ramp(sel)
    i_a = first(zones, Z.A)
    i_h = first(zones, Z.H)
    assert set(zones[:i_a]) == {Z.D}
    assert 76.4 < temps[i_a] < 76.6  # a starts at the austenite start (plus filter lag)
    assert set(zones[i_a:i_h]) == {Z.A}
    assert temps[i_h - 1] < 80.0 <= temps[i_h]  # the first tick with e >= 0
    assert set(zones[i_h:]) == {Z.H}  # kept, although T1 leaves the window and e > 0


def test_reference_change_leaves_h():
    sel = ZoneSelector(P)
    heating_ramp(sel, n=1000)
    assert sel.zone == Z.H
    # holding: T1 constant, error > 0 (wire a bit short), no change of the reference
    for _ in range(50):
        assert sel.update(85.0, 200.0, 0.0, 0.0, 0.002, 0.02) == Z.H
    assert sel.update(85.0, 200.0, 0.0, 0.0, 0.01, 0.02, reference_changed=True) == Z.E
    assert sel.update(85.0, 200.0, 0.0, 0.0, 0.01, 0.02) == Z.E


@pytest.mark.parametrize("heat_when_too_long", [False, True])
def test_b_start_leaves_h(heat_when_too_long):
    sel = ZoneSelector(P, heat_when_too_long=heat_when_too_long)
    heating_ramp(sel, n=1000)
    assert sel.zone == Z.H
    T1 = 75.0
    zones = []
    for _ in range(400):  # cool at 5 degC/s through the martensite start (71.4)
        T1 -= 5.0 * DT
        zones.append(sel.update(T1, 200.0, 0.3, 0.3, -0.001, 0.02))
    # the wire 1e-3 too long: b (MODEL.md 9), or d, which heats it back (the default)
    i_b = first(zones, Z.D if heat_when_too_long else Z.B)
    assert set(zones[:i_b]) == {Z.H}
    assert 71.0 < 75.0 - 5.0 * DT * (i_b + 1) < 71.4


def test_h_is_left_when_the_wire_is_too_long_beyond_leave_hold_beyond():
    # held at 85 degC (no transformation: the latch would keep H for ever), the wire
    # creeping longer: H up to 1e-3 too long, then d (full voltage) at once
    for lhb, exit_zone in ((1e-3, Z.D), (2e-3, Z.D), (0.0, None)):
        sel = ZoneSelector(P, leave_hold_beyond=lhb)
        heating_ramp(sel, n=1000)
        assert sel.zone == Z.H
        zones = [sel.update(85.0, 200.0, 0.3, 0.3, -1e-5 * k, 0.02) for k in range(1, 301)]
        if exit_zone is None:  # off (MODEL.md 9): the latch holds H at -3e-3
            assert set(zones) == {Z.H}
            continue
        k_exit = first(zones, exit_zone)
        assert set(zones[:k_exit]) == {Z.H}
        # the first tick with e < -lhb (e = -1e-5 (k + 1) at index k)
        assert 1e-5 * k_exit <= lhb < 1e-5 * (k_exit + 1) + 1e-12
        assert zones[k_exit:] == [Z.D] * (300 - k_exit)  # (xi 0 would give f)
    # the wire too short does not leave H (the hold law cools it: a b start leaves H)
    sel = ZoneSelector(P, leave_hold_beyond=1e-3)
    heating_ramp(sel, n=1000)
    assert {sel.update(85.0, 200.0, 0.5, 0.5, 3e-3, 0.02) for _ in range(50)} == {Z.H}
    with pytest.raises(ValueError, match="leave_hold_beyond"):
        ZoneSelector(P, leave_hold_beyond=-1e-3)


@pytest.mark.parametrize("on", [True, False])
def test_free_heating_goes_on_to_the_reference_and_enters_h(on):
    # no transformation seen (40 degC: below every window), the wire contracting in d
    sel = ZoneSelector(P, hold_after_free_heating=on)
    zones = [sel.update(40.0, 200.0, 0.5, 0.5, e, 0.03)
             for e in (-2e-3, -1e-3, -4e-4, -1e-4, 0.0, 1e-4)]
    if on:  # d up to e = 0, then h (as from a)
        assert zones == [Z.D, Z.D, Z.D, Z.D, Z.H, Z.H]
    else:  # MODEL.md 9 with the deadband: d becomes e inside it
        assert zones == [Z.D, Z.D, Z.E, Z.E, Z.E, Z.E]
    # a reference change inside the band while in d: e (a too-short wire is not heated)
    sel = ZoneSelector(P, hold_after_free_heating=on)
    sel.update(40.0, 200.0, 0.5, 0.5, -2e-3, 0.03)
    assert sel.update(40.0, 200.0, 0.5, 0.5, 2e-4, 0.03, reference_changed=True) == Z.E


@pytest.mark.parametrize("on", [True, False])
def test_free_cooling_enters_h_when_an_elongation_reaches_the_reference(on):
    # no transformation seen (40 degC), the wire elongating in e and crossing r
    sel = ZoneSelector(P, hold_after_free_cooling=on)
    zones = [sel.update(40.0, 200.0, 0.5, 0.5, e, 0.03)
             for e in (2e-3, 1e-3, 4e-4, 1e-4, 0.0, -1e-4, -3e-4)]
    if on:  # h at e = 0, as after b or c
        assert zones == [Z.E, Z.E, Z.E, Z.E, Z.H, Z.H, Z.H]
    else:  # MODEL.md 9 with the deadband: e is kept inside it
        assert zones == [Z.E] * 7
    # a contraction handed from d to e inside the band (e < 0 all along): no h
    sel = ZoneSelector(P, hold_after_free_cooling=on)
    zones = [sel.update(40.0, 200.0, 0.5, 0.5, e, 0.03) for e in (-2e-3, -4e-4, -1e-4, 0.0)]
    assert zones == [Z.D, Z.E, Z.E, Z.E]
    # a reference change starts a new stay: the e > 0 before it does not count
    sel = ZoneSelector(P, hold_after_free_cooling=on)
    sel.update(40.0, 200.0, 0.5, 0.5, 2e-3, 0.03)
    sel.update(40.0, 200.0, 0.5, 0.5, 1e-4, 0.03)
    assert sel.update(40.0, 200.0, 0.5, 0.5, -1e-4, 0.03, reference_changed=True) == Z.E
    assert sel.update(40.0, 200.0, 0.5, 0.5, -1e-4, 0.03) == Z.E


def test_reference_step_up_while_heating_does_not_enter_h():
    sel = ZoneSelector(P)
    heating_ramp(sel, n=800, e_cross_T=1e9)  # e < 0 all along: in A at the end
    assert sel.zone == Z.A
    # the reference jumps above the strain while T1 is still rising: e > 0 at once
    T1 = 60.0 + 5.0 * DT * 800
    assert sel.update(T1, 200.0, 0.5, 0.5, 0.01, 0.03, reference_changed=True) == Z.A
    assert sel.update(T1 + 0.025, 200.0, 0.5, 0.5, 0.01, 0.03) == Z.A
    assert sel.zone != Z.H


def test_full_transformation_zones_f_and_g():
    # without hold_after_free_cooling (on by default: its h entry from e, which the e > 0
    # then e < 0 ticks below would make, is tested with it)
    sel = ZoneSelector(P, xi_tolerance=0.01, hold_after_free_cooling=False)
    # free zone at 40 degC, 200 MPa (no transformation possible)
    assert sel.update(40.0, 200.0, 0.5, 0.5, -0.001, 0.03) == Z.D
    assert sel.update(40.0, 200.0, 0.5, 0.5, 0.001, 0.03) == Z.E
    assert sel.update(40.0, 200.0, 0.005, 0.005, -0.001, 0.03) == Z.F
    assert sel.update(40.0, 200.0, 0.005, 0.005, 0.001, 0.03) == Z.E  # can elongate
    assert sel.update(40.0, 200.0, 0.995, 0.995, 0.001, 0.03) == Z.G
    assert sel.update(40.0, 200.0, 0.995, 0.995, -0.001, 0.03) == Z.D  # can contract
    # f comes before a: the end of the austenite window with e still < 0
    assert sel.update(83.5, 200.0, 0.005, 0.005, -0.001, 0.03) == Z.F


def test_estimator_zone_precedence():
    sel = ZoneSelector(P)
    assert sel.update(40.0, 200.0, 0.5, 0.5, 0.001, 0.03, estimator_zone=2) == Z.B
    assert sel.transformation_zone == EZ.B
    assert sel.computed_transformation_zone == EZ.NONE
    own = ZoneSelector(P, use_estimator_zone=False)
    assert own.update(40.0, 200.0, 0.5, 0.5, 0.001, 0.03, estimator_zone=2) == Z.E
    # an invalid code is ignored and flagged
    assert sel.update(40.0, 200.0, 0.5, 0.5, 0.001, 0.03, estimator_zone=9) == Z.E
    assert sel.fault


def test_non_finite_inputs_keep_the_zone():
    sel = ZoneSelector(P)
    assert sel.update(40.0, 200.0, 0.5, 0.5, -0.001, 0.03) == Z.D
    for bad in (math.nan, math.inf):
        for i in range(6):
            args = [40.0, 200.0, 0.5, 0.5, 0.001, 0.03]
            args[i] = bad
            assert sel.update(*args) == Z.D
            assert sel.fault
            assert math.isfinite(sel.dT1) and math.isfinite(sel.strain_rate)
    assert sel.update(40.0, 200.0, 0.5, 0.5, 0.001, 0.03, dt=math.nan) == Z.D
    assert sel.fault
    assert sel.update(40.0, 200.0, 0.5, 0.5, 0.001, 0.03) == Z.E
    assert not sel.fault


# ---- hold after a strain-rate sign change -------------------------------------------------
def sign_flip_run(sel, n_before=40, n_after=60, flip_error=True, ref_change_at=None,
                  second_flip_at=None):
    """Free zone (40 degC, 200 MPa); the strain rises at 0.01/s then falls; the error
    changes sign at the same tick. Returns zones and held flags after the flip."""
    strain = 0.03
    rate = 0.01
    for _ in range(n_before):
        strain += rate * DT
        sel.update(40.0, 200.0, 0.5, 0.5, -0.001, strain)
    zones, held = [], []
    for k in range(n_after):
        if k == 0 or (second_flip_at is not None and k in (second_flip_at, second_flip_at + 3)):
            rate = -rate
        strain += rate * DT
        e = 0.001 if flip_error else -0.001
        zones.append(sel.update(40.0, 200.0, 0.5, 0.5, e, strain,
                                reference_changed=(k == ref_change_at)))
        held.append(sel.held)
    return zones, held


def test_zone_held_for_0p1_s_after_a_commutation():
    sel = ZoneSelector(P, strain_rate_cutoff_hz=math.inf, strain_rate_deadband=1e-3)
    zones, held = sign_flip_run(sel)
    assert zones[:20] == [Z.D] * 20  # 20 ticks = 0.1 s held in d
    assert held[:20] == [True] * 20
    assert zones[20:] == [Z.E] * 40
    assert not any(held[20:])


def test_hold_is_not_extended_by_further_commutations():
    sel = ZoneSelector(P, strain_rate_cutoff_hz=math.inf, strain_rate_deadband=1e-3)
    zones, held = sign_flip_run(sel, second_flip_at=10)
    assert held[:20] == [True] * 20 and not held[20]
    assert zones[20] == Z.E


def test_reference_change_ends_the_hold():
    sel = ZoneSelector(P, strain_rate_cutoff_hz=math.inf, strain_rate_deadband=1e-3)
    zones, held = sign_flip_run(sel, ref_change_at=5)
    assert held[:5] == [True] * 5
    assert not held[5] and zones[5] == Z.E


def test_no_hold_without_a_commutation():
    sel = ZoneSelector(P, strain_rate_cutoff_hz=math.inf, strain_rate_deadband=1e-3)
    strain = 0.03
    for k in range(100):
        strain += 0.01 * DT
        e = -0.001 if k < 50 else 0.001
        z = sel.update(40.0, 200.0, 0.5, 0.5, e, strain)
        assert not sel.held
        assert z == (Z.D if k < 50 else Z.E)


def test_measurement_noise_rarely_triggers_the_hold():
    # MODEL.md 7 noise: variance 5e-8, first-order 10 Hz low-pass, 60 s at 200 Hz
    rng = np.random.default_rng(5)
    a = lowpass_alpha(10.0, DT)
    sel = ZoneSelector(P)
    y = 0.0
    starts = 0
    was_held = False
    for w in rng.normal(0.0, math.sqrt(5e-8), 12000):
        y += a * (w - y)
        sel.update(40.0, 200.0, 0.5, 0.5, -0.001, 0.03 + y)
        starts += sel.held and not was_held
        was_held = sel.held
    assert starts <= 5
    # the unfiltered sign of the same noise would commute hundreds of times
    raw = ZoneSelector(P, strain_rate_cutoff_hz=math.inf, strain_rate_deadband=0.0)
    rng = np.random.default_rng(5)
    y, starts, was_held = 0.0, 0, False
    for w in rng.normal(0.0, math.sqrt(5e-8), 12000):
        y += a * (w - y)
        raw.update(40.0, 200.0, 0.5, 0.5, -0.001, 0.03 + y)
        starts += raw.held and not was_held
        was_held = raw.held
    assert starts > 100


# ---- extensions (on by default: the P6 tuning; off in the thesis preset) ------------------
def cooling_run(sel, n=600, e_cross_T=65.0):
    """Cooling at 200 MPa through the martensite window; e > 0 until T1 reaches
    e_cross_T, then e < 0 (the elongation reached the reference)."""
    zones = []
    for k in range(n):
        T1 = 72.0 - 5.0 * DT * k
        e = 0.003 if T1 > e_cross_T else -0.0001
        zones.append(sel.update(T1, 200.0, 0.5, 0.5, e, 0.03))
    return zones


def test_defaults_are_the_p6_tuning_and_the_thesis_a_preset():
    # the P6 tuning with issue 15's heat_when_too_long and (since session 10, the
    # "trim_contract_hold" tuning) hold_after_free_cooling
    sel, thesis = ZoneSelector(P), ZoneSelector.thesis(P)
    assert (sel.hold_after_cooling, sel.error_deadband, sel.heat_when_too_long,
            sel.leave_hold_beyond, sel.hold_after_free_heating,
            sel.hold_after_free_cooling) == (True, 5e-4, True, 0.0, False, True)
    assert (thesis.hold_after_cooling, thesis.error_deadband, thesis.heat_when_too_long,
            thesis.leave_hold_beyond, thesis.hold_after_free_heating,
            thesis.hold_after_free_cooling) == (False, 0.0, False, 0.0, False, False)
    assert dict(THESIS_ZONE_SELECTOR) == {"hold_after_cooling": False, "error_deadband": 0.0,
                                          "heat_when_too_long": False,
                                          "leave_hold_beyond": 0.0,
                                          "hold_after_free_heating": False,
                                          "hold_after_free_cooling": False}
    with pytest.raises(TypeError):
        THESIS_ZONE_SELECTOR["error_deadband"] = 1.0  # read-only
    # other arguments pass through; an explicit one wins over the preset
    t2 = ZoneSelector.thesis(P, hold_s=0.2, error_deadband=1e-4)
    assert (t2.hold_s, t2.error_deadband, t2.hold_after_cooling) == (0.2, 1e-4, False)


def test_hold_after_cooling_is_off_in_the_thesis_preset():
    zones = cooling_run(ZoneSelector.thesis(P))
    assert Z.H not in zones
    assert zones[-1] == Z.B
    assert Z.H in cooling_run(ZoneSelector(P))  # on by default


def test_hold_after_cooling_enters_h_when_the_elongation_reaches_the_reference():
    # (heat_when_too_long off: the exit below, the wire too long, is then b, not d)
    sel = ZoneSelector(P, hold_after_cooling=True, error_deadband=3e-4,
                       heat_when_too_long=False)
    zones = cooling_run(sel)
    i_b, i_h = first(zones, Z.B), first(zones, Z.H)
    assert i_b < i_h
    assert 72.0 - 5.0 * DT * i_h <= 65.0 < 72.0 - 5.0 * DT * (i_h - 1)
    assert set(zones[i_h:]) == {Z.H}  # b still running at entry: not an exit
    # the transformation stops (T1 held), then restarts with |e| beyond the deadband
    for _ in range(40):
        assert sel.update(60.0, 200.0, 0.5, 0.5, -0.0001, 0.03) == Z.H
    T1 = 60.0
    out = []
    for _ in range(40):
        T1 -= 5.0 * DT
        out.append(sel.update(T1, 200.0, 0.5, 0.5, -0.0001, 0.03))
    assert set(out) == {Z.H}  # within the deadband: kept
    assert sel.update(T1 - 0.025, 200.0, 0.5, 0.5, -0.001, 0.03) == Z.B


def test_error_deadband_avoids_full_voltage_for_small_errors():
    sel = ZoneSelector(P, error_deadband=3e-4, hold_after_free_heating=False)
    assert sel.update(40.0, 200.0, 0.5, 0.5, -0.001, 0.03) == Z.D
    assert sel.update(40.0, 200.0, 0.5, 0.5, -0.0002, 0.03) == Z.E  # d becomes e
    assert sel.update(40.0, 200.0, 0.5, 0.5, 0.0002, 0.03) == Z.E
    # (by default d goes on to e = 0: test_free_heating_goes_on_to_the_reference...)
    plain = ZoneSelector.thesis(P)  # the MODEL.md table: any e < 0 is d
    assert plain.update(40.0, 200.0, 0.5, 0.5, -0.0002, 0.03) == Z.D
    tuned = ZoneSelector(P)  # default deadband 5e-4
    assert tuned.update(40.0, 200.0, 0.5, 0.5, -0.0004, 0.03) == Z.E
    assert tuned.update(40.0, 200.0, 0.5, 0.5, -0.0006, 0.03) == Z.D


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(dt=0.0), "dt"),
        (dict(derivative_cutoff_hz=0.0), "derivative_cutoff_hz"),
        (dict(hold_s=-0.1), "hold_s"),
        (dict(xi_tolerance=0.5), "xi_tolerance"),
        (dict(strain_rate_deadband=math.nan), "strain_rate_deadband"),
        (dict(error_deadband=-1e-4), "error_deadband"),
    ],
)
def test_selector_validation(kw, name):
    with pytest.raises(ValueError, match=name):
        ZoneSelector(P, **kw)


def test_a_b_or_c_zone_while_the_wire_is_too_long_gives_d():
    # the estimator's zone says b (cooling) on the tick a contraction step arrives
    for tz, zone in ((EstimatorZone.B, Z.B), (EstimatorZone.C, Z.C)):
        sel = ZoneSelector(P)
        assert sel.update(70.0, 200.0, 0.3, 0.3, -8e-4, 0.0145, reference_changed=True,
                          estimator_zone=int(tz)) == Z.D
        # within the deadband, or too short: the transformation zone
        sel = ZoneSelector(P)
        assert sel.update(70.0, 200.0, 0.3, 0.3, -4e-4, 0.0145,
                          estimator_zone=int(tz)) == zone
        sel = ZoneSelector(P)
        assert sel.update(70.0, 200.0, 0.3, 0.3, 8e-4, 0.0145,
                          estimator_zone=int(tz)) == zone
        # MODEL.md 9 (the thesis preset) and the P6 tuning: b / c
        for off in (ZoneSelector.thesis(P), ZoneSelector(P, heat_when_too_long=False)):
            assert off.update(70.0, 200.0, 0.3, 0.3, -8e-4, 0.0145, reference_changed=True,
                              estimator_zone=int(tz)) == zone
