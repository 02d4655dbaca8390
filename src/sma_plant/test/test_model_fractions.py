"""Direct tests of the zone selector and the kinetics of every zone (MODEL.md section 5).

The expected values are the MODEL.md equations written out again here (independently of
sma_plant.model), evaluated at the zone entry, inside the zone and at the finish line.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sma_plant.model import (
    ZONE_AUSTENITE,
    ZONE_CONSTANT_STRESS_MARTENSITE,
    ZONE_NONE,
    ZONE_OVERLAP_COOLING_LOADING,
    ZONE_OVERLAP_COOLING_UNLOADING,
    ZONE_OVERLAP_HEATING_LOADING,
    ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE,
    Memory,
    Parameters,
    fractions,
    plant_zone,
    strain,
    strain_partials,
)

P = Parameters.thesis()
ALL_ZONES = (ZONE_NONE, ZONE_AUSTENITE, ZONE_STRESS_MARTENSITE, ZONE_THERMAL_MARTENSITE,
             ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_OVERLAP_COOLING_LOADING,
             ZONE_OVERLAP_HEATING_LOADING, ZONE_OVERLAP_COOLING_UNLOADING)


def mem(T1, sigma, xs, xt):
    eps = sigma / (P.D_A + (xs + xt) * (P.D_M - P.D_A)) + P.eps_L * xs
    return Memory.at(P, T1, sigma, xs, xt, eps)


# ---- MODEL.md section 5 written out -------------------------------------------------


def ref_zone1(T1, sigma, m):
    ta, ta_i = T1 - sigma / P.C_A, m.T1 - m.sigma / P.C_A
    xi_i = m.xi_s + m.xi_t
    a_a = math.pi / (P.A_F - ta_i)
    xi = xi_i / 2 * (math.cos(a_a * (ta - ta_i)) + 1)
    return m.xi_s * xi / xi_i, m.xi_t * xi / xi_i


def ref_zone2(T1, sigma, m):
    sm = sigma - P.C_M * (T1 - P.M_S)
    sm_i = m.sigma - P.C_M * (m.T1 - P.M_S)
    a_m = math.pi / (sm_i - P.sigma_F_cr)
    xs = (1 + m.xi_s) / 2 + (1 - m.xi_s) / 2 * math.cos(a_m * (sm - P.sigma_F_cr))
    return xs, m.xi_t * (1 - xs) / (1 - m.xi_s)


def ref_zone3(T1, sigma, m):
    a_tm = math.pi / (m.T1 - P.M_F)
    rem = 1 - m.xi_s
    xtp = (rem + m.xi_t) / 2 + (rem - m.xi_t) / 2 * math.cos(a_tm * (T1 - P.M_F))
    d = xtp - m.xi_t
    return m.xi_s + P.chi * d, m.xi_t + (1 - P.chi) * d


def ref_xs_prime(sigma, m):
    a_s = math.pi / (m.sigma - P.sigma_F_cr)
    return (1 + m.xi_s) / 2 + (1 - m.xi_s) / 2 * math.cos(a_s * (sigma - P.sigma_F_cr))


def ref_zone4(T1, sigma, m):
    xs = ref_xs_prime(sigma, m)
    return xs, m.xi_t * (1 - xs) / (1 - m.xi_s)


def ref_zone5p(T1, sigma, m):
    xsp = ref_xs_prime(sigma, m)
    a_tm = math.pi / (m.T1 - P.M_F)
    free = 1 - xsp
    xtp = (free + m.xi_t) / 2 + (free - m.xi_t) / 2 * math.cos(a_tm * (T1 - P.M_F))
    d = xtp - m.xi_t
    if d < 0:
        # model.py's documented choice where the literal split would undo detwinning:
        # a fall of xi_T' is conversion by the stress, not new martensite: no split
        return xsp, min(xtp, 1.0 - xsp)
    return xsp + P.chi * d, m.xi_t + (1 - P.chi) * d


# zone, entry memory, an interior point, the finish point, its expected (xs, xt), reference
CASES = {
    "1": (ZONE_AUSTENITE, mem(78.0, 200.0, 0.6, 0.3), (81.0, 200.0),
          (P.A_F + 200.0 / P.C_A, 200.0), (0.0, 0.0), ref_zone1),
    "1 unloading": (ZONE_AUSTENITE, mem(70.0, 130.0, 0.5, 0.5), (70.0, 115.0),
                    (70.0, (70.0 - P.A_F) * P.C_A), (0.0, 0.0), ref_zone1),
    "2": (ZONE_STRESS_MARTENSITE, mem(65.0, 200.0, 0.2, 0.1), (61.0, 200.0),
          (P.M_S + (200.0 - P.sigma_F_cr) / P.C_M, 200.0), (1.0, 0.0), ref_zone2),
    "3": (ZONE_THERMAL_MARTENSITE, mem(44.0, 20.0, 0.1, 0.3), (38.0, 20.0),
          (P.M_F, 20.0), (0.1 + 0.8 * 0.6, 0.3 + 0.2 * 0.6), ref_zone3),
    "4": (ZONE_CONSTANT_STRESS_MARTENSITE, mem(30.0, 60.0, 0.3, 0.7), (30.0, 100.0),
          (30.0, P.sigma_F_cr), (1.0, 0.0), ref_zone4),
    "5'": (ZONE_OVERLAP_COOLING_LOADING, mem(44.0, 60.0, 0.2, 0.3), (38.0, 100.0),
           (P.M_F, P.sigma_F_cr), (1.0, 0.0), ref_zone5p),
    "5''": (ZONE_OVERLAP_HEATING_LOADING, mem(40.0, 60.0, 0.3, 0.5), (42.0, 100.0),
            (44.0, P.sigma_F_cr), (1.0, 0.0), ref_zone4),
    "5'''": (ZONE_OVERLAP_COOLING_UNLOADING, mem(45.0, 80.0, 0.7, 0.2), (39.0, 80.0),
             (P.M_F, 80.0), (0.7 + 0.8 * 0.1, 0.2 + 0.2 * 0.1), ref_zone3),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_fractions_equal_memory_at_entry(case):
    zone, m, *_ = CASES[case]
    xs, xt, *derivs = fractions(P, zone, m.T1, m.sigma, m)
    assert xs == pytest.approx(m.xi_s, abs=1e-12)
    assert xt == pytest.approx(m.xi_t, abs=1e-12)
    assert all(math.isfinite(d) for d in derivs)


@pytest.mark.parametrize("case", sorted(CASES))
def test_fractions_follow_model_md_inside_the_zone(case):
    zone, m, (T1, sigma), _, _, ref = CASES[case]
    xs, xt = fractions(P, zone, T1, sigma, m)[:2]
    exs, ext = ref(T1, sigma, m)
    assert 0.0 < exs + ext <= 1.0
    assert xs == pytest.approx(exs, abs=1e-12)
    assert xt == pytest.approx(ext, abs=1e-12)


@pytest.mark.parametrize("case", sorted(CASES))
def test_fractions_reach_the_finish_value(case):
    zone, m, _, (T1, sigma), (exs, ext), _ = CASES[case]
    xs, xt = fractions(P, zone, T1, sigma, m)[:2]
    assert xs == pytest.approx(exs, abs=1e-9)
    assert xt == pytest.approx(ext, abs=1e-9)
    # and stay there past the finish line (clamped, no wrap-around of the cosine)
    dT = -1.0 if zone in (ZONE_STRESS_MARTENSITE, ZONE_THERMAL_MARTENSITE,
                          ZONE_OVERLAP_COOLING_LOADING, ZONE_OVERLAP_COOLING_UNLOADING) else 1.0
    ds = 5.0 if zone in (ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_OVERLAP_COOLING_LOADING,
                         ZONE_OVERLAP_HEATING_LOADING) else 0.0
    if case == "1 unloading":
        dT, ds = 0.0, -5.0
    if case == "5''":
        dT = 0.0
    if zone == ZONE_OVERLAP_COOLING_LOADING:
        dT = -0.5
    xs2, xt2, *derivs = fractions(P, zone, T1 + dT, sigma + ds, m)
    assert (xs2, xt2) == pytest.approx((exs, ext), abs=1e-9)
    assert derivs == [0.0, 0.0, 0.0, 0.0]


def test_zone_5_prime_finish_is_fully_martensite():
    """5': at (M_F, sigma_F_cr) xi = 1 whatever the split (see the literal split above)."""
    zone, m, *_ = CASES["5'"]
    xs, xt = fractions(P, zone, P.M_F, P.sigma_F_cr, m)[:2]
    assert xs + xt == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("case", sorted(CASES))
def test_fraction_derivatives_equal_finite_differences(case):
    zone, m, (T1, sigma), *_ = CASES[case]
    out = fractions(P, zone, T1, sigma, m)
    hT, hs = 1e-5, 1e-4
    fp, fm = fractions(P, zone, T1 + hT, sigma, m), fractions(P, zone, T1 - hT, sigma, m)
    gp, gm = fractions(P, zone, T1, sigma + hs, m), fractions(P, zone, T1, sigma - hs, m)
    fd = ((fp[0] - fm[0]) / (2 * hT), (fp[1] - fm[1]) / (2 * hT),
          (gp[0] - gm[0]) / (2 * hs), (gp[1] - gm[1]) / (2 * hs))
    assert any(abs(v) > 1e-3 for v in fd), "interior point must be transforming"
    for got, want in zip(out[2:], fd, strict=True):
        assert got == pytest.approx(want, rel=1e-6, abs=1e-9)


def test_derivative_signs_give_growing_heat_capacity():
    """dxi/dT1 <= 0 in every zone (MODEL.md section 3)."""
    for case, (zone, m, (T1, sigma), *_) in CASES.items():
        out = fractions(P, zone, T1, sigma, m)
        assert out[2] + out[3] <= 1e-15, case


# ---- entry exactly on the finish line: nothing to transform, no division by zero --------

ON_FINISH = {
    ZONE_AUSTENITE: mem(P.A_F, 0.0, 0.4, 0.5),
    ZONE_STRESS_MARTENSITE: mem(P.M_S, P.sigma_F_cr, 0.4, 0.3),
    ZONE_THERMAL_MARTENSITE: mem(P.M_F, 20.0, 0.4, 0.3),
    ZONE_OVERLAP_COOLING_UNLOADING: mem(P.M_F, 80.0, 0.4, 0.3),
    ZONE_CONSTANT_STRESS_MARTENSITE: mem(30.0, P.sigma_F_cr, 0.4, 0.3),
    ZONE_OVERLAP_HEATING_LOADING: mem(40.0, P.sigma_F_cr, 0.4, 0.3),
    ZONE_OVERLAP_COOLING_LOADING: mem(P.M_F, P.sigma_F_cr, 0.4, 0.3),
}


@pytest.mark.parametrize("zone", sorted(ON_FINISH))
def test_entry_on_the_finish_line(zone):
    m = ON_FINISH[zone]
    assert m.T_aust == P.A_F or zone != ZONE_AUSTENITE
    assert m.sigma_mart == P.sigma_F_cr or zone != ZONE_STRESS_MARTENSITE
    for dT in (-1.0, -1e-9, 0.0, 1e-9, 1.0):
        for ds in (-1.0, 0.0, 1.0):
            out = fractions(P, zone, m.T1 + dT, m.sigma + ds, m)
            assert all(math.isfinite(v) for v in out)
            assert out == pytest.approx((m.xi_s, m.xi_t, 0.0, 0.0, 0.0, 0.0), abs=1e-15)


def test_zone_none_holds_memory():
    m = mem(60.0, 150.0, 0.3, 0.2)
    assert fractions(P, ZONE_NONE, 90.0, 10.0, m) == (0.3, 0.2, 0.0, 0.0, 0.0, 0.0)


# ---- properties over random memories ----------------------------------------------------


@st.composite
def memories(draw):
    xs = draw(st.floats(0.0, 1.0))
    xt = draw(st.floats(0.0, 1.0 - xs))
    T1 = draw(st.floats(20.0, 120.0))
    sigma = draw(st.floats(0.0, 300.0))
    return mem(T1, sigma, xs, xt)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(m=memories(), zone=st.sampled_from(ALL_ZONES), T1=st.floats(0.0, 150.0),
       sigma=st.floats(0.0, 350.0))
def test_fractions_bounded_and_finite_anywhere(m, zone, T1, sigma):
    xs, xt, *derivs = fractions(P, zone, T1, sigma, m)
    assert 0.0 <= xs <= 1.0 and 0.0 <= xt <= 1.0 and xs + xt <= 1.0 + 1e-12
    assert all(math.isfinite(d) for d in derivs)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(m=memories(), zone=st.sampled_from(ALL_ZONES))
def test_fractions_continuous_at_entry_for_any_memory(m, zone):
    xs, xt = fractions(P, zone, m.T1, m.sigma, m)[:2]
    assert xs == pytest.approx(m.xi_s, abs=1e-12)
    assert xt == pytest.approx(m.xi_t, abs=1e-12)


# ---- the zone conditions of MODEL.md section 5 ------------------------------------------

ZONE_TABLE = [
    # T1, sigma, dT1, dsigma, xi_s, xi_t, expected
    (80.0, 200.0, 1.0, 0.0, 1.0, 0.0, ZONE_AUSTENITE),
    (80.0, 200.0, -1.0, 0.0, 1.0, 0.0, ZONE_NONE),
    (80.0, 200.0, 1.0, 0.0, 0.0, 0.0, ZONE_NONE),  # xi = 0: nothing left
    (70.0, 120.0, 0.0, -1.0, 0.5, 0.5, ZONE_AUSTENITE),  # unloading: dT_aust > 0
    (70.0, 120.0, 0.0, -1.0, 0.0, 0.0, ZONE_NONE),
    (90.0, 200.0, 1.0, 0.0, 1.0, 0.0, ZONE_NONE),  # T_aust > A_F
    (65.0, 200.0, -1.0, 0.0, 0.0, 0.0, ZONE_STRESS_MARTENSITE),  # the corrected sign
    (65.0, 200.0, 1.0, 0.0, 0.0, 0.0, ZONE_NONE),
    (65.0, 200.0, -1.0, 0.0, 1.0, 0.0, ZONE_NONE),  # xi_s = 1
    (60.0, 150.0, 0.0, 1.0, 0.0, 0.0, ZONE_STRESS_MARTENSITE),  # isothermal loading
    (60.0, 100.0, 0.0, 1.0, 0.0, 0.0, ZONE_NONE),  # sigma_mart < sigma_S_cr
    (50.0, 200.0, -1.0, 0.0, 0.5, 0.0, ZONE_NONE),  # sigma_mart > sigma_F_cr
    (40.0, 20.0, -1.0, 0.0, 0.0, 0.0, ZONE_THERMAL_MARTENSITE),
    (40.0, 20.0, 1.0, 0.0, 0.0, 0.0, ZONE_NONE),
    (50.0, 20.0, -1.0, 0.0, 0.0, 0.0, ZONE_NONE),  # above M_S
    (30.0, 20.0, -1.0, 0.0, 0.0, 0.0, ZONE_NONE),  # below M_F
    (30.0, 80.0, 0.0, 1.0, 0.3, 0.7, ZONE_CONSTANT_STRESS_MARTENSITE),
    (30.0, 80.0, 0.0, -1.0, 0.3, 0.7, ZONE_NONE),
    (30.0, 150.0, 0.0, 1.0, 1.0, 0.0, ZONE_NONE),
    (40.0, 80.0, -1.0, 1.0, 0.3, 0.0, ZONE_OVERLAP_COOLING_LOADING),
    (40.0, 80.0, 1.0, 1.0, 0.3, 0.0, ZONE_OVERLAP_HEATING_LOADING),
    (40.0, 80.0, 0.0, 1.0, 0.3, 0.0, ZONE_OVERLAP_HEATING_LOADING),
    (40.0, 80.0, -1.0, 0.0, 0.3, 0.0, ZONE_OVERLAP_COOLING_UNLOADING),
    (40.0, 80.0, -1.0, -1.0, 0.3, 0.0, ZONE_OVERLAP_COOLING_UNLOADING),
    (40.0, 80.0, 1.0, -1.0, 0.3, 0.0, ZONE_NONE),
    (40.0, 80.0, 0.0, 0.0, 0.3, 0.0, ZONE_NONE),
    (40.0, 200.0, -1.0, 0.0, 1.0, 0.0, ZONE_NONE),
]


@pytest.mark.parametrize("T1, sigma, dT1, ds, xs, xt, expected", ZONE_TABLE)
def test_plant_zone_conditions(T1, sigma, dT1, ds, xs, xt, expected):
    assert plant_zone(P, T1, sigma, dT1, ds, xs, xt) == expected


# ---- constitutive law (MODEL.md section 4) -----------------------------------------------


def test_strain_is_eq_2_9_and_continuous_at_memory():
    m = mem(70.0, 180.0, 0.4, 0.2)
    assert strain(P, m.sigma, m.T1, m.xi_s, m.xi_t, m) == pytest.approx(m.eps, rel=1e-14)
    sigma, T1, xs, xt = 190.0, 66.0, 0.55, 0.15
    d = lambda x: P.D_A + x * (P.D_M - P.D_A)  # noqa: E731
    om = lambda x: -P.eps_L * d(x)  # noqa: E731
    xi, xi_i = xs + xt, m.xi_s + m.xi_t
    want = (sigma - m.sigma + d(xi_i) * m.eps - om(xi) * xs + om(xi_i) * m.xi_s
            - P.Theta * (T1 - m.T1)) / d(xi)
    assert strain(P, sigma, T1, xs, xt, m) == pytest.approx(want, rel=1e-13)


def test_strain_partials_equal_finite_differences():
    m = mem(70.0, 180.0, 0.4, 0.2)
    x = [190.0, 66.0, 0.55, 0.15]
    eps, *partials = strain_partials(P, *x, m)
    for i, got in enumerate(partials):
        hp, hm = list(x), list(x)
        step = 1e-4 if i < 2 else 1e-6
        hp[i] += step
        hm[i] -= step
        fd = (strain(P, *hp, m) - strain(P, *hm, m)) / (2 * step)
        assert got == pytest.approx(fd, rel=1e-6, abs=1e-12)


# ---- findings of the model review, fixed in model.py (regression tests) --------------------


def test_zone5_prime_loading_while_cooling_never_undoes_detwinning():
    from sma_plant.model import rest_fractions

    xs_i, xt_i = rest_fractions(P, 60.0)
    m = mem(40.0, 60.0, xs_i, xt_i)
    prev = xs_i
    for k in range(1, 101):  # cooling towards M_F while loading towards sigma_F_cr
        T1 = 40.0 - k * (40.0 - 32.2) / 100
        sigma = 60.0 + k * (136.0 - 60.0) / 100
        xs = fractions(P, ZONE_OVERLAP_COOLING_LOADING, T1, sigma, m)[0]
        assert xs >= prev - 1e-12, (T1, sigma, xs, prev)
        prev = xs


def test_entry_past_the_finish_line_transforms_nothing():
    m = mem(58.0, 0.0, 0.5, 0.5)  # T_aust_i = 58 > A_F = 56.6
    for T1 in (59.0, 57.0, 56.0, 50.0):
        xs, xt = fractions(P, ZONE_AUSTENITE, T1, 0.0, m)[:2]
        assert (xs, xt) == pytest.approx((0.5, 0.5), abs=1e-12), T1
