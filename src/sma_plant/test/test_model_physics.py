"""Physics acceptance of the simulated plant (issue 3): energy, steady state, transformation
windows, step size, measurement noise, input checks.

Expected numbers are derived here from MODEL.md sections 2-7 (constants typed from the
spec), not from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sma_plant.model import (
    DEFAULT_MEMORY,
    MEMORY_RULES,
    ZONE_NONE,
    ZONE_OVERLAP_COOLING_UNLOADING,
    ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE,
    Actuator,
    Parameters,
    steady_temperatures,
)

P = Parameters.thesis()
# MODEL.md section 2
M_F, M_S, A_S, A_F = 32.08, 47.0, 49.4, 56.6
C_A, C_M, S_CR, F_CR, CHI = 7.4, 6.7, 36.7, 136.7, 0.8
A1, A2, L0, K_SI = 0.325e-3, 1.325e-3, 0.10, 0.2
M1C1 = 6540.0 * math.pi * A1 ** 2 * L0 * 836.8
M2C2 = 1100.0 * math.pi * (A2 ** 2 - A1 ** 2) * L0 * 1300.0
M1LH = 6540.0 * math.pi * A1 ** 2 * L0 * 24184.0
R_T1 = math.log(A2 / A1) / (2 * math.pi * K_SI * L0)


def r_t2(h):
    return 1.0 / (2 * math.pi * A2 * h * L0)


def r_w(h):
    return 1.0 / (2 * math.pi * A1 * h * L0)


def p1_run(internal_dt=0.005, heat=100.0, cool=200.0, sigma=200.0, h=15.0, coated=True,
           memory=DEFAULT_MEMORY):
    act = Actuator(P, sigma=sigma, h=h, coated=coated, noise=False, internal_dt=internal_dt,
                   memory=memory)
    n_heat, n = round(heat / 0.005), round((heat + cool) / 0.005)
    states = [act.state]
    for k in range(n):
        states.append(act.step(0.8 if k < n_heat else 0.0, 0.005))
    return act, states


@pytest.fixture(scope="module", params=MEMORY_RULES)
def p1(request):
    """The P1 run on each memory rule of MODEL.md 6 (tests using it run on both)."""
    return p1_run(memory=request.param)


# ---- energy -----------------------------------------------------------------------------


def test_energy_balance_closes_over_p1_cycle(p1):
    act, states = p1
    assert states[-1].xi == 1.0 and min(s.xi for s in states) == 0.0  # a full cycle
    e = act.energy
    stored = M1C1 * (act.T1 - 25.0) + M2C2 * (act.T2 - 25.0)
    residual = e.electrical - (e.to_ambient + stored - e.latent)
    assert abs(residual) < 0.005 * e.electrical
    assert act.stored_heat() == pytest.approx(stored, rel=1e-3)
    # the ledger agrees with sums over the published samples (rectangle rule, 5 ms)
    dt = 0.005
    el = sum(s.voltage ** 2 / s.r_el * dt for s in states[1:])
    amb = sum((s.T2 - 25.0) / r_t2(15.0) * dt for s in states[1:])
    assert el == pytest.approx(e.electrical, rel=2e-3)
    assert amb == pytest.approx(e.to_ambient, rel=2e-3)
    lat = M1LH * (states[-1].xi - states[0].xi)
    assert abs(e.latent - lat) < 1e-9
    residual2 = el - (amb + stored - lat)
    assert abs(residual2) < 0.005 * el


def test_latent_heat_of_the_austenite_transformation():
    act = Actuator(P, noise=False)
    while act.state.xi > 0.0:
        act.step(0.8)
    assert act.energy.latent == pytest.approx(-M1LH, rel=1e-9)  # -5.25 J: absorbed
    e = act.energy
    stored = M1C1 * (act.T1 - 25.0) + M2C2 * (act.T2 - 25.0)
    assert abs(e.electrical - (e.to_ambient + stored - e.latent)) < 0.005 * e.electrical


def test_energy_balance_naked_wire_cycle():
    act, states = p1_run(heat=20.0, cool=200.0, coated=False, h=20.0)
    assert min(s.xi for s in states) == 0.0 and states[-1].xi == 1.0
    assert all(s.T2 == 25.0 for s in states)
    e = act.energy
    stored = M1C1 * (act.T1 - 25.0)
    assert abs(e.electrical - (e.to_ambient + stored - e.latent)) < 0.005 * e.electrical
    amb = sum((s.T1 - 25.0) / r_w(20.0) * 0.005 for s in states[1:])
    assert amb == pytest.approx(e.to_ambient, rel=5e-3)


# ---- steady state without transformation ----------------------------------------------------


@pytest.mark.parametrize("coated, volts, h, seconds", [
    (True, 0.3, 15.0, 1500.0),
    (True, 0.15, 5.0, 3000.0),
    (False, 0.15, 15.0, 1000.0),
    (False, 0.1, 35.0, 600.0),
])
def test_steady_temperatures_equal_lumped_solution(coated, volts, h, seconds):
    dt = 0.05  # one Heun step of 50 ms: the fixed point is the exact steady state
    act = Actuator(P, sigma=200.0, h=h, coated=coated, noise=False, internal_dt=dt)
    for _ in range(round(seconds / dt)):
        s = act.step(volts, dt)
        assert s.xi == 1.0 and s.zone == ZONE_NONE  # no transformation
    power = volts ** 2 / s.r_el
    assert s.power == pytest.approx(power, rel=1e-6)
    if coated:
        t2 = 25.0 + power * r_t2(h)
        t1 = t2 + power * R_T1
    else:
        t2, t1 = 25.0, 25.0 + power * r_w(h)
    assert abs(s.T1 - t1) < 0.05 and abs(s.T2 - t2) < 0.05
    st1, st2 = steady_temperatures(P, power, h, 25.0, coated)
    assert abs(st1 - t1) < 1e-9 and abs(st2 - t2) < 1e-9


# ---- transformation windows --------------------------------------------------------------


def heat_until_austenite(act, volts=0.7, margin=1.0):
    """Heat; return T1 where xi first departs from 1 and where it first reaches 0."""
    start = finish = None
    while finish is None or act.state.T1 < finish + margin:
        s = act.step(volts)
        if start is None and s.xi < 1.0 - 1e-9:
            start = s.T1
        if finish is None and s.xi <= 1e-12:
            finish = s.T1
    return start, finish


def cool_until(act, t_end):
    """Cool at 0 V down to t_end; return the samples."""
    out = []
    while act.state.T1 > t_end:
        out.append(act.step(0.0))
    return out


@pytest.mark.parametrize("sigma", [20.0, 100.0, 200.0, 300.0])
def test_austenite_window_on_heating(sigma):
    act = Actuator(P, sigma=sigma, h=15.0, noise=False)
    start, finish = heat_until_austenite(act)
    assert abs(start - (A_S + sigma / C_A)) < 0.3
    assert abs(finish - (A_F + sigma / C_A)) < 0.3


@pytest.mark.parametrize("sigma", [200.0, 300.0])
def test_stress_martensite_window_on_cooling(sigma):
    act = Actuator(P, sigma=sigma, h=35.0, noise=False)
    heat_until_austenite(act, volts=1.0)
    states = cool_until(act, M_S + (sigma - F_CR) / C_M - 1.0)
    start = next(s.T1 for s in states if s.xi > 1e-12)
    finish = next(s.T1 for s in states if s.xi >= 1.0 - 1e-12)
    assert abs(start - (M_S + (sigma - S_CR) / C_M)) < 0.3
    assert abs(finish - (M_S + (sigma - F_CR) / C_M)) < 0.3
    assert {s.zone for s in states if s.xi < 1.0 and s.xi > 0.0} == {ZONE_STRESS_MARTENSITE}
    assert states[-1].xi_s == 1.0


def test_cooling_at_100MPa_stress_then_thermal_martensite():
    """Below sigma_F_cr: zone 2 from M_S + (sigma - sigma_S_cr)/C_M down to M_S, where
    sigma_mart = sigma has not reached sigma_F_cr; then 5''' (thermal martensite with the
    two-way split chi) completes to xi = 1 at M_F."""
    sigma = 100.0
    act = Actuator(P, sigma=sigma, h=35.0, noise=False)
    heat_until_austenite(act, volts=1.0)
    states = cool_until(act, M_F - 0.5)
    start = next(s.T1 for s in states if s.xi > 1e-12)
    assert abs(start - (M_S + (sigma - S_CR) / C_M)) < 0.3
    # at M_S: zone 2 law with entry at sigma_mart_i = sigma_S_cr
    xi_ms = 0.5 + 0.5 * math.cos(math.pi * (sigma - F_CR) / (S_CR - F_CR))  # 0.703
    s_ms = next(s for s in states if s.T1 < M_S)
    assert s_ms.xi == pytest.approx(xi_ms, abs=3e-3)
    # the zone of a sample is the zone of the step that ended there: use the step's start
    pairs = list(zip(states[:-1], states[1:], strict=True))
    assert {b.zone for a, b in pairs if a.T1 > M_S and 0 < b.xi} == {ZONE_STRESS_MARTENSITE}
    assert {b.zone for a, b in pairs if M_F < a.T1 < M_S} == {ZONE_OVERLAP_COOLING_UNLOADING}
    # 5''': xi = xi_MS + (1 - xi_MS) (1 + cos(pi (T1 - M_F)/(T1_i - M_F)))/2 towards M_F
    for t in (44.0, 40.0, 36.0):
        s = next(s for s in states if s.T1 <= t)
        want = xi_ms + (1 - xi_ms) * 0.5 * (1 + math.cos(math.pi * (s.T1 - M_F) / (M_S - M_F)))
        assert s.xi == pytest.approx(want, abs=3e-3)
    finish = next(s.T1 for s in states if s.xi >= 1.0 - 1e-12)
    assert abs(finish - M_F) < 0.3
    end = states[-1]
    assert end.xi_s == pytest.approx(xi_ms + CHI * (1 - xi_ms), abs=3e-3)  # 0.941
    assert end.xi_t == pytest.approx((1 - CHI) * (1 - xi_ms), abs=3e-3)


def test_cooling_at_20MPa_thermal_martensite_with_two_way_effect():
    act = Actuator(P, sigma=20.0, h=35.0, noise=False)
    heat_until_austenite(act, volts=1.0)
    states = cool_until(act, M_F - 0.5)
    start = next(s.T1 for s in states if s.xi > 1e-12)
    finish = next(s.T1 for s in states if s.xi >= 1.0 - 1e-12)
    assert abs(start - M_S) < 0.3 and abs(finish - M_F) < 0.3
    assert {s.zone for s in states if 0 < s.xi < 1} == {ZONE_THERMAL_MARTENSITE}
    assert states[-1].xi_s == pytest.approx(CHI, abs=1e-9)
    assert states[-1].xi_t == pytest.approx(1 - CHI, abs=1e-9)
    # two-way effect: the wire elongates on cooling under a low load
    assert states[-1].strain > 0.03


# ---- step size --------------------------------------------------------------------------


def test_halving_the_internal_step_changes_strain_by_less_than_1e_4(p1):
    act, a = p1
    _, b = p1_run(internal_dt=0.0025, memory=act.memory_rule)
    ea = np.array([s.strain for s in a])
    eb = np.array([s.strain for s in b])
    assert np.max(np.abs(ea - eb)) < 1e-4
    assert np.max(np.abs(np.array([s.T1 for s in a]) - [s.T1 for s in b])) < 0.05


def test_p1_shape(p1):
    """The P1 cycle: 0.8 V for 100 s, full austenite, back to full martensite."""
    _, states = p1
    assert states[0].strain == pytest.approx(200 / 12500 + 0.03953, rel=1e-9)
    assert min(s.strain for s in states) < 0.006
    assert states[-1].xi == 1.0 and states[-1].strain > 0.054
    t_a = next(s.t for s in states if s.xi == 0.0)
    assert 5.0 < t_a < 100.0


# ---- measurement noise ---------------------------------------------------------------------


def noise_samples(seed, n=40000, noise=True):
    act = Actuator(P, noise=noise, noise_seed=seed)
    out = np.empty((n, 2))
    for k in range(n):
        s = act.step(0.0)
        out[k] = (s.strain, s.strain_measured)
    return out


def test_noise_seeded_reproducible():
    a, b, c = noise_samples(3, 2000), noise_samples(3, 2000), noise_samples(4, 2000)
    assert np.array_equal(a, b)
    assert not np.array_equal(a[:, 1], c[:, 1])
    assert np.array_equal(a[:, 0], c[:, 0])  # the truth does not depend on the noise
    off = noise_samples(3, 2000, noise=False)
    assert np.array_equal(off[:, 0], off[:, 1])
    assert np.array_equal(off[:, 0], a[:, 0])


def test_noise_is_low_passed_white_noise_of_variance_5e_8():
    """y += alpha (w - y), w ~ N(0, 5e-8), alpha = 1 - exp(-2 pi 10 Hz 5 ms) (exact
    discretisation of a 10 Hz first-order low-pass at 200 Hz): stationary variance
    alpha / (2 - alpha) 5e-8 = 7.79e-9 and lag-1 autocorrelation 1 - alpha = 0.730."""
    x = noise_samples(11)
    y = (x[:, 1] - x[:, 0])[200:]  # after the filter's start-up
    alpha = 1.0 - math.exp(-2 * math.pi * 10.0 * 0.005)
    var = alpha / (2 - alpha) * 5e-8
    assert np.var(y) == pytest.approx(var, rel=0.06)  # estimate's std is ~1.3 %
    rho = np.corrcoef(y[:-1], y[1:])[0, 1]
    assert rho == pytest.approx(1 - alpha, abs=0.02)
    assert abs(np.mean(y)) < 6e-6  # std of the mean ~1.1e-6


# ---- inputs ---------------------------------------------------------------------------


@pytest.mark.parametrize("volts", [-1e-9, -1.0, 1.0 + 1e-9, 2.0, float("nan"), float("inf"),
                                   float("-inf")])
def test_voltage_outside_range_raises(volts):
    act = Actuator(P, noise=False)
    before = act.state
    with pytest.raises(ValueError):
        act.step(volts)
    assert act.state == before and act.tick == 0


@pytest.mark.parametrize("volts", [0.0, 1.0])
def test_voltage_limits_accepted(volts):
    s = Actuator(P, noise=False).step(volts)
    assert s.voltage == volts and s.tick == 1 and s.t == pytest.approx(0.005)


def test_load_and_convection_setters_validate():
    act = Actuator(P, noise=False)
    with pytest.raises(ValueError):
        act.sigma = float("nan")
    with pytest.raises(ValueError):
        act.h = 0.0
    with pytest.raises(ValueError):
        Actuator(P, h=-1.0)
    act.sigma, act.h = 150.0, 30.0
    s = act.step(0.0)
    assert (s.sigma, s.h) == (150.0, 30.0)
    # isothermal unloading of martensite: elastic, eq. 2.9 with D_M
    assert s.strain == pytest.approx(200 / 12500 + 0.03953 - 50 / 12500, rel=1e-9)


def test_state_fields():
    s = Actuator(P, noise=False).step(0.5)
    for name in ("t", "T1", "T2", "xi_s", "xi_t", "xi", "strain", "strain_measured", "r_el",
                 "power", "zone"):
        assert hasattr(s, name)
    assert s.xi == s.xi_s + s.xi_t


# ---- load steps (sigma changed between steps, issue 3) -------------------------------------


def _load_step_run(internal_dt, case):
    """A load step that carries the state into a transformation zone within one step."""
    if case == "load 100->200 MPa at 62 degC into zone 2":
        act = Actuator(P, sigma=100.0, noise=False, internal_dt=internal_dt)
        while act.state.xi > 0.0 or act.state.T1 < 75.0:
            act.step(1.0)
        while act.state.T1 > 62.0:
            act.step(0.0)
        new, volts = 200.0, 0.0
    else:  # unloading 200 -> 150 MPa at 75 degC (martensite) into zone 1
        act = Actuator(P, sigma=200.0, noise=False, internal_dt=internal_dt)
        while act.state.T1 < 75.0:
            act.step(0.6)
        new, volts = 150.0, 0.6
    act.sigma = new
    eps = np.array([act.step(volts).strain for _ in range(1000)])  # 5 s after the step
    e = act.energy
    residual = e.electrical - (e.to_ambient + act.stored_heat() - e.latent)
    return eps, residual / e.electrical


@pytest.mark.parametrize("case", ["load 100->200 MPa at 62 degC into zone 2",
                                  "unload 200->150 MPa at 75 degC into zone 1"])
def test_load_step_into_a_zone_is_step_size_independent(case):
    a, res_a = _load_step_run(0.005, case)
    b, res_b = _load_step_run(0.0025, case)
    assert abs(res_a) < 0.005 and abs(res_b) < 0.005
    assert np.max(np.abs(a - b)) < 1e-4


def test_load_step_inside_zone2_keeps_energy_and_step_size():
    """A load step while zone 2 is already active: the exact latent term handles it."""
    def run(idt):
        act = Actuator(P, sigma=200.0, noise=False, internal_dt=idt)
        while act.state.xi > 0.0 or act.state.T1 < 86.0:
            act.step(1.0)
        while act.state.T1 > 65.0:
            act.step(0.0)
        act.sigma = 250.0
        s = act.step(0.0)
        eps = [s.strain] + [act.step(0.0).strain for _ in range(1000)]
        e = act.energy
        return s, np.array(eps), (e.electrical - (e.to_ambient + act.stored_heat() - e.latent)
                                  ) / e.electrical
    s_a, a, res_a = run(0.005)
    s_b, b, res_b = run(0.0025)
    assert s_a.T1 > 70.0  # adiabatic: the latent heat of the new martensite heats the wire
    assert abs(res_a) < 0.005 and abs(res_b) < 0.005
    assert np.max(np.abs(a - b)) < 1e-4
