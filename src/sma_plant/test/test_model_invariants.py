"""Invariants of the simulated plant on every step (MODEL.md section 5, issue 3).

* 0 <= xi_s, xi_t, xi <= 1, everything finite, no exception, T1 never below the ambient;
* no jump: over one step every fraction changes by no more than the Lipschitz bound of the
  active zone law times the motion of its driving variable in that step (T_aust for zone 1,
  sigma_mart for zone 2, T1 for 3 / 5''', sigma for 4 / 5'', both for 5'); the bound
  comes from the zone-entry memory: a cosine law mid + half cos(pi r) has slope at most
  (pi/2) (total change) / (span of its driving variable);
* at a zone change the memory is the state before the change and the new law evaluated
  there gives back that state (fractions and strain);
* the strain changes by no more than the constitutive law explains.

Runs use internal_dt = dt so that every step is one integration step with one zone.
Every test runs on both memory rules of MODEL.md 6 (``return_point``, the default, and
the thesis's ``zone_entry``); the Lipschitz bound uses the anchor the active law runs from
(``Actuator.kinetics_memory``: a resumed anchor on the return-point rule).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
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
    MEMORY_RULES,
    MEMORY_ZONE_ENTRY,
    Actuator,
    Parameters,
    fractions,
    strain,
)

P = Parameters.thesis()
DT = 0.005

pytestmark = pytest.mark.parametrize("memory", MEMORY_RULES)


def _lip(amplitude: float, span: float) -> float:
    """Largest slope of mid + amplitude/2 cos(pi (x - x_f)/span) over its range."""
    return 0.0 if span == 0.0 else 0.5 * math.pi * abs(amplitude) / abs(span)


def allowed_change(p, zone, m, dT1, ds):
    """Largest |delta xi_s|, |delta xi_t| the zone law allows for the motion (dT1, ds)."""
    if zone == ZONE_NONE:
        return 0.0, 0.0
    if zone == ZONE_AUSTENITE:
        dx = abs(dT1 - ds / p.C_A)
        span = p.A_F - m.T_aust
        return _lip(m.xi_s, span) * dx, _lip(m.xi_t, span) * dx
    if zone == ZONE_STRESS_MARTENSITE:
        lim = _lip(1.0 - m.xi_s, p.sigma_F_cr - m.sigma_mart) * abs(ds - p.C_M * dT1)
        return lim, lim
    if zone in (ZONE_THERMAL_MARTENSITE, ZONE_OVERLAP_COOLING_UNLOADING):
        lim = _lip(1.0 - m.xi_s - m.xi_t, m.T1 - p.M_F) * abs(dT1)
        return lim, lim
    if zone in (ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_OVERLAP_HEATING_LOADING):
        lim = _lip(1.0 - m.xi_s, p.sigma_F_cr - m.sigma) * abs(ds)
        return lim, lim
    assert zone == ZONE_OVERLAP_COOLING_LOADING, zone
    ls = _lip(1.0 - m.xi_s, p.sigma_F_cr - m.sigma) * abs(ds)
    lt = _lip(1.0, m.T1 - p.M_F) * abs(dT1)
    return 2.0 * (ls + lt), 2.0 * (ls + lt)


class Checker:
    """Steps an actuator and checks every step against the invariants."""

    def __init__(self, act: Actuator) -> None:
        self.act = act
        self.prev = act.state
        self.zones = {act.state.zone}
        self.max_dxi = 0.0
        self.max_deps = 0.0
        self._check_state(self.prev)

    def _check_state(self, s) -> None:
        for name in ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "strain_measured", "r_el",
                     "power"):
            assert math.isfinite(getattr(s, name)), (name, s)
        assert 0.0 <= s.xi_s <= 1.0 and 0.0 <= s.xi_t <= 1.0, s
        assert 0.0 <= s.xi <= 1.0 + 1e-12, s
        assert s.T1 >= self.act.t_inf - 1e-9, s
        assert -0.05 < s.strain < 0.2, s
        assert s.r_el > 0.0 and s.power >= 0.0, s

    def step(self, voltage: float):
        act, prev = self.act, self.prev
        s = act.step(voltage, DT)
        self._check_state(s)
        m = act.memory  # the constitutive law's reference: renewed at every zone change
        if s.zone != prev.zone and s.sigma != prev.sigma:
            # a load change is integrated on sub-steps of <= 0.5 MPa: the zone may change
            # on one of them, so the memory is a state inside this step
            lo, hi = sorted((prev.sigma, s.sigma))
            assert lo - 1e-9 <= m.sigma <= hi + 1e-9, (m, prev, s)
            # (T1 need not be monotone inside such a step: latent heat of the sub-steps,
            # then up to one step of Joule heating after the change: P dt / (m1 c1))
            slack = 0.05 + s.power * DT / P.m1c1
            assert abs(m.T1 - prev.T1) <= abs(s.T1 - prev.T1) + slack, (m, prev, s)
        elif s.zone != prev.zone:
            # memory = the state before the change; the new law starts there
            assert (m.T1, m.sigma, m.xi_s, m.xi_t) == (prev.T1, prev.sigma, prev.xi_s,
                                                       prev.xi_t), (m, prev)
            assert abs(m.eps - prev.strain) <= 1e-12, (m, prev)
            xs0, xt0 = fractions(P, s.zone, prev.T1, prev.sigma, m)[:2]
            assert abs(xs0 - prev.xi_s) <= 1e-12 and abs(xt0 - prev.xi_t) <= 1e-12
            e0 = strain(P, prev.sigma, prev.T1, prev.xi_s, prev.xi_t, m)
            assert abs(e0 - prev.strain) <= 1e-12
            if act.memory_rule == MEMORY_ZONE_ENTRY:
                assert act.kinetics_memory is m
        dT1, ds = s.T1 - prev.T1, s.sigma - prev.sigma
        dxs, dxt = abs(s.xi_s - prev.xi_s), abs(s.xi_t - prev.xi_t)
        if abs(ds) <= act.load_substep:
            # one law and one memory over the whole step: its Lipschitz bound applies
            # (a larger load jump runs on sub-steps, possibly through several zones and
            # memories; test_model_physics checks those against a fine-step reference)
            lim_s, lim_t = allowed_change(P, s.zone, act.kinetics_memory, dT1, ds)
            assert dxs <= lim_s * (1 + 1e-9) + 1e-12, ("xi_s jump", prev, s, m, lim_s)
            assert dxt <= lim_t * (1 + 1e-9) + 1e-12, ("xi_t jump", prev, s, m, lim_t)
        # strain: eq. 2.9 with D >= D_M bounds every partial derivative
        emax = max(abs(s.strain), abs(prev.strain))
        k = abs(P.D_M - P.D_A) / P.D_M
        lim_e = ((P.eps_L + (P.eps_L + emax) * k) * dxs + emax * k * dxt
                 + P.Theta / P.D_M * abs(dT1) + abs(ds) / P.D_M)
        deps = abs(s.strain - prev.strain)
        assert deps <= 1.5 * lim_e + 1e-13, ("strain jump", prev, s, lim_e)
        self.max_dxi = max(self.max_dxi, abs(s.xi - prev.xi))
        self.max_deps = max(self.max_deps, deps)
        self.zones.add(s.zone)
        self.prev = s
        return s


_MEMORY = [MEMORY_RULES[0]]


@pytest.fixture(autouse=True)
def _memory_rule(memory):
    """new_actuator() builds the plant on the test's memory rule."""
    _MEMORY[0] = memory
    yield


def new_actuator(**kw) -> Actuator:
    kw.setdefault("noise", False)
    kw.setdefault("memory", _MEMORY[0])
    return Actuator(P, internal_dt=DT, **kw)


# ---- random voltage, load and convection sequences ---------------------------------------

SEGMENT = st.tuples(
    st.one_of(st.sampled_from([0.0, 1.0, 0.8]), st.floats(0.0, 1.0)),  # voltage [V]
    st.one_of(st.integers(1, 400), st.integers(400, 4000)),  # length [steps]
    st.one_of(st.none(), st.floats(0.0, 300.0)),  # load jump at the start [MPa]
    st.one_of(st.just(0.0), st.floats(-80.0, 80.0)),  # load ramp [MPa/s]
    st.one_of(st.none(), st.floats(5.0, 35.0)),  # new h
)


PRE = st.tuples(st.integers(0, 400), st.floats(-80.0, 80.0))  # at 0 V: [steps], [MPa/s]
HEAT = st.tuples(st.floats(0.5, 1.0), st.integers(0, 3000),  # then heat: [V], [steps],
                 st.one_of(st.just(0.0), st.floats(0.0, 80.0)))  # load ramp [MPa/s]
COOL = st.tuples(st.integers(0, 12000), st.one_of(st.just(0.0), st.floats(-40.0, 40.0)))


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(sigma0=st.floats(0.0, 300.0), h0=st.floats(5.0, 35.0), coated=st.booleans(),
       pre=PRE, heat=HEAT, segments=st.lists(SEGMENT, min_size=0, max_size=5), cool=COOL)
def test_invariants_random_sequences(memory, sigma0, h0, coated, pre, heat, segments, cool):
    """A load ramp at rest, heating, random piecewise-constant voltages with load jumps /
    ramps and h changes, then cooling (with a load ramp): every step is checked."""
    chk = Checker(new_actuator(sigma=sigma0, h=h0, coated=coated, memory=memory))
    act = chk.act
    segments = [(0.0, pre[0], None, pre[1], None), (heat[0], heat[1], None, heat[2], None),
                *segments, (0.0, cool[0], None, cool[1], None)]
    for voltage, n, jump, ramp, h in segments:
        if jump is not None:
            act.sigma = jump
        if h is not None:
            act.h = h
        for _ in range(n):
            if ramp:
                act.sigma = min(300.0, max(0.0, act.sigma + ramp * DT))
            chk.step(voltage)
    ZONES_SEEN.setdefault(memory, set()).update(chk.zones)


ZONES_SEEN: dict[str, set[int]] = {}


def _heat_cool(chk, n_heat=3000, v=1.0, t_end=P.M_F - 0.5, max_cool=40000):
    for _ in range(n_heat):
        chk.step(v)
    for _ in range(max_cool):
        if chk.prev.T1 < t_end:
            break
        chk.step(0.0)


def test_invariants_full_cycles_at_several_loads():
    """Deterministic full cycles (heat to austenite, cool) at loads across the zones."""
    seen = set()
    for sigma in (0.0, 20.0, 100.0, 200.0, 300.0):
        chk = Checker(new_actuator(sigma=sigma, h=35.0))
        _heat_cool(chk)
        seen |= chk.zones
        assert chk.prev.T1 < P.M_F
        assert chk.prev.xi == 1.0 or (sigma > 200.0 and chk.prev.xi > 0.0)
    assert {ZONE_AUSTENITE, ZONE_STRESS_MARTENSITE, ZONE_THERMAL_MARTENSITE,
            ZONE_OVERLAP_COOLING_UNLOADING} <= seen


# ---- plant paths through zones 4, 5' and 5'' -----------------------------------------------


def test_zone4_isothermal_loading_follows_model_md():
    chk = Checker(new_actuator(sigma=50.0))
    act = chk.act
    s0 = act.state
    m_xs, m_xt = s0.xi_s, s0.xi_t
    for _ in range(120):
        act.sigma = act.sigma + 1.0
        s = chk.step(0.0)
        assert s.zone == (ZONE_CONSTANT_STRESS_MARTENSITE if s.sigma < P.sigma_F_cr + 1.0
                          else ZONE_NONE)
        sig = min(s.sigma, P.sigma_F_cr)
        want = 0.5 * (1 + m_xs) + 0.5 * (1 - m_xs) * math.cos(
            math.pi * (sig - P.sigma_F_cr) / (50.0 - P.sigma_F_cr))
        if s.zone == ZONE_CONSTANT_STRESS_MARTENSITE:
            assert abs(s.xi_s - want) < 1e-12
            assert abs(s.xi_t - m_xt * (1 - want) / (1 - m_xs)) < 1e-12
    assert act.state.xi_s == 1.0 and abs(act.state.xi_t) < 1e-12
    assert act.state.T1 == 25.0  # no latent heat: xi stays 1


def test_zones_5_overlap_heating_and_cooling_while_loading():
    # 5'': heating between M_F and M_S while the load grows
    chk = Checker(new_actuator(sigma=50.0, h=15.0))
    act = chk.act
    while act.state.T1 < 36.0:
        chk.step(0.5)
    for _ in range(80):
        act.sigma += 1.0
        chk.step(0.5)
    assert ZONE_OVERLAP_HEATING_LOADING in chk.zones
    assert act.state.T1 < P.M_S
    # 5': cooling between M_F and M_S while the load grows (from a partly austenitic wire)
    chk = Checker(new_actuator(sigma=40.0, h=35.0))
    act = chk.act
    while act.state.xi > 0.0:
        chk.step(1.0)
    while act.state.T1 > 44.0:
        chk.step(0.0)
    for _ in range(400):
        act.sigma = min(130.0, act.sigma + 0.2)
        chk.step(0.0)
    assert ZONE_OVERLAP_COOLING_LOADING in chk.zones


# ---- partial cycles ------------------------------------------------------------------------


def test_heating_stopped_then_resumed():
    chk = Checker(new_actuator(sigma=200.0))
    act = chk.act
    while act.state.xi > 0.5:
        chk.step(0.8)
    held = act.state.xi
    assert 0.3 < held <= 0.5
    for _ in range(100):  # 0.5 s off: the wire cools (not into zone 2), nothing transforms
        s = chk.step(0.0)
        assert s.xi == held and s.zone == ZONE_NONE
    assert act.state.T1 > P.martensite_window(200.0)[0] + 1.0
    t_aust_finish = None
    while act.state.xi > 0.0:
        s = chk.step(0.8)
        assert s.xi <= chk.prev.xi
    t_aust_finish = act.state.T1 - 200.0 / P.C_A
    assert abs(t_aust_finish - P.A_F) < 0.3
    assert chk.max_dxi < 5e-3


def test_heating_reversed_then_cooled_to_martensite_then_reheated():
    chk = Checker(new_actuator(sigma=200.0, h=35.0))
    act = chk.act
    while act.state.xi > 0.5:
        chk.step(0.8)
    held = act.state.xi
    start = None
    while act.state.xi < 1.0:  # zone 2 from the held fraction, 71.4 .. 56.4 degC
        prev = act.state
        s = chk.step(0.0)
        if start is None and s.xi > held:
            start = prev.T1
        assert s.xi >= prev.xi
    assert abs(start - P.martensite_window(200.0)[0]) < 0.3
    assert abs(act.state.T1 - P.martensite_window(200.0)[1]) < 0.3
    while act.state.xi > 0.0:
        chk.step(1.0)
    assert abs(act.state.T1 - P.austenite_window(200.0)[1]) < 0.3


def test_cooling_stopped_mid_zone2_then_reheated():
    chk = Checker(new_actuator(sigma=200.0, h=35.0))
    act = chk.act
    while act.state.xi > 0.0 or act.state.T1 < 86.0:
        chk.step(1.0)
    while act.state.xi < 0.5:
        chk.step(0.0)
    held = act.state.xi
    first = None
    while act.state.xi > 0.0:
        prev = act.state
        s = chk.step(0.8)
        if s.xi == held:
            assert s.zone == ZONE_NONE
        elif first is None:
            first = prev.T1
    assert abs(first - P.austenite_window(200.0)[0]) < 0.3
    assert abs(act.state.T1 - P.austenite_window(200.0)[1]) < 0.3



def test_random_sequences_visited_every_zone(memory):
    """Coverage of the hypothesis runs above (same module, run before it; the examples
    of the two rules' runs together)."""
    if memory not in ZONES_SEEN:  # run alone (-k): nothing to say
        return
    seen = set().union(*ZONES_SEEN.values())
    assert {ZONE_AUSTENITE, ZONE_STRESS_MARTENSITE, ZONE_THERMAL_MARTENSITE,
            ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_OVERLAP_COOLING_UNLOADING} <= seen
    assert {ZONE_OVERLAP_COOLING_LOADING, ZONE_OVERLAP_HEATING_LOADING} & seen
