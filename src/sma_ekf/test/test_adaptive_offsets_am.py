"""sma_ekf.filter.adaptive (issue 14): separate offsets of the austenite (dT_A: A_S, A_F)
and martensite (dT_M: M_S, M_F) transformation temperatures. Their Jacobian columns equal
central differences on both memory rules and discretisations, each law sees only its own
offset, the step equals the plant's functions on a wire with the four temperatures
shifted by (dT_A, dT_M), the reaches move with each law's offset, and each offset is held
where its law does not move a fraction."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sma_ekf.filter import EST_ZONE_A, EST_ZONE_B, StateEstimator
from sma_ekf.filter.adaptive import AdaptiveEstimator
from sma_ekf.filter.zones import KINETICS
from sma_plant.model import (
    ZONE_AUSTENITE,
    ZONE_STRESS_MARTENSITE,
    LawMemory,
    Parameters,
    law_drivers,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_adaptive_offset import ZONES, _anchor, _fd, _steps_against_shifted  # noqa: E402

P = Parameters.thesis()
STEP = np.array([1e-4, 1e-4, 1e-6, 1e-6, 1e-3, 1e-4, 1e-8, 1e-4, 1e-4])
SCALE = np.array([10.0, 10.0, 0.1, 0.1, 10.0, 5.0, 1e-4, 1.0, 1.0])
DA, DM = 0.4, -0.7


def _shifted(dA: float, dM: float):
    return dataclasses.replace(P, A_S=P.A_S + dA, A_F=P.A_F + dA, M_S=P.M_S + dM,
                               M_F=P.M_F + dM)


def _law_offset(zone: int, dA: float, dM: float) -> float:
    return dA if KINETICS[zone] == ZONE_AUSTENITE else dM


@pytest.mark.parametrize("disc", ["heun", "euler"])
@pytest.mark.parametrize("rule", ["zone_entry", "return_point"])
@pytest.mark.parametrize("name", list(ZONES))
def test_law_offsets_jacobian_matches_central_differences(name, rule, disc):
    zone, V, x0, m = ZONES[name]
    est = AdaptiveEstimator(P, adapt=("dT_A", "dT_M"), discretisation=disc, memory=rule)
    assert est.n == 9 and est.dT_index is None
    iA, iM = est.idx["dT_A"], est.idx["dT_M"]
    x = np.array(x0 + [DA, DM])
    d = _law_offset(zone, DA, DM)
    mem = _anchor(P, *m)
    kin = _anchor(P, m[0] - d, *m[1:])  # the kinetics' anchor, at T1 - (the law's offset)
    if rule == "zone_entry":
        args = (V, zone, mem, kin)
    else:
        drv = law_drivers(P, KINETICS[zone], x[0] - d, x[4])[0]
        margin = 0.5 * (P.C_M if zone == EST_ZONE_B else 1.0)
        args = (V, zone, mem, kin, (drv - margin, -math.inf))
    xn, F = est.transition(x, *args)
    Fn = _fd(est, x, args, STEP)
    atol = 1e-6 * np.outer(SCALE, 1.0 / SCALE)
    assert np.allclose(F, Fn, rtol=1e-3, atol=atol), np.max(np.abs(F - Fn) / (atol + np.abs(Fn)))
    # the law's own offset moves the fractions, the other one does not enter at all
    own, other = (iA, iM) if zone == EST_ZONE_A else (iM, iA)
    assert abs(F[2, own]) + abs(F[3, own]) > 1e-7
    assert np.count_nonzero(F[:, other]) == 1  # its own random-walk 1 only
    assert xn[iA] == DA and xn[iM] == DM and F[iA, iA] == F[iM, iM] == 1.0


@settings(max_examples=25, deadline=None)
@given(dA=st.floats(-4.0, 4.0), dM=st.floats(-4.0, 4.0),
       zone_name=st.sampled_from(list(ZONES)),
       rule=st.sampled_from(["zone_entry", "return_point"]))
def test_law_offsets_equal_the_plant_functions_with_shifted_temperatures(dA, dM, zone_name,
                                                                          rule):
    """Nominal parameters with offsets (dT_A, dT_M) make the step of the estimator without
    offsets on a wire whose A_S, A_F are + dT_A and M_S, M_F + dT_M; the zone conditions
    shift the same way."""
    zone, V, x0, m = ZONES[zone_name]
    a = AdaptiveEstimator(P, adapt=("dT_A", "dT_M"), memory=rule)
    ps = _shifted(dA, dM)
    b = StateEstimator(ps, memory=rule)
    x = np.array(x0 + [dA, dM])
    d = _law_offset(zone, dA, dM)
    xa, Fa, xb, Fb, mem_a, mem_b = _steps_against_shifted(a, b, ps, x, d, zone, V, m, rule)
    assert np.allclose(xa[:7], xb, rtol=0, atol=1e-9)
    assert np.allclose(Fa[:7, :7], Fb, rtol=1e-7, atol=1e-9)
    for T1 in (x[0], P.A_S + 1.0, P.M_S - 3.0, 0.5 * (P.M_S + P.A_S)):
        for v in (0.0, V, 1.5):
            xx = x.copy()
            xx[0] = T1
            vals = a.outputs(xx, mem_a)[0]
            assert a._zone_of(vals, v, dA, dM) == b._zone_of(b.outputs(xx[:7], mem_b)[0], v)


def test_reaches_move_with_each_laws_offset():
    """An update that moves T1, dT_A and dT_M moves each law's reach by the change of its
    own driver (T1 - its offset), as LawMemory.shift does on the shifted wire."""
    est = AdaptiveEstimator(P, adapt=("dT_A", "dT_M"))
    laws = LawMemory()
    mem = _anchor(P, 60.0, 200.0, 0.5, 0.01)
    laws.activate(P, ZONE_STRESS_MARTENSITE, mem)
    laws.activate(P, ZONE_AUSTENITE, mem)  # the austenite law active, zone b's kept
    est.laws = laws
    ref = laws.copy()
    xa = np.array(ZONES["a"][2] + [0.2, -0.3])
    xb = xa.copy()
    xb[0] += 0.5
    xb[4] += 1.0
    xb[7] += 0.3
    xb[8] -= 0.2
    est._shift_laws(xa, xb)
    drv = {law: (law_drivers(P, law, xb[0] - o_b, xb[4])[0]
                 - law_drivers(P, law, xa[0] - o_a, xa[4])[0])
           for law, o_a, o_b in ((ZONE_AUSTENITE, xa[7], xb[7]),
                                 (ZONE_STRESS_MARTENSITE, xa[8], xb[8]))}
    assert est.laws.reach[0] == pytest.approx(ref.reach[0] + drv[ZONE_AUSTENITE], abs=1e-12)
    assert est.laws.anchors[ZONE_STRESS_MARTENSITE][1][0] == pytest.approx(
        ref.anchors[ZONE_STRESS_MARTENSITE][1][0] + drv[ZONE_STRESS_MARTENSITE], abs=1e-12)


def test_common_and_law_offsets_are_exclusive():
    with pytest.raises(ValueError, match="not both"):
        AdaptiveEstimator(P, adapt=("dT", "dT_A"))


def test_each_offset_learns_only_while_its_law_moves():
    """Heating through the austenite window on a wire whose A_S, A_F are +1.5 degC (M
    nominal): dT_A moves towards +1.5, dT_M stays exactly 0 (its gain is zero until a
    martensite law moves a fraction); both are held at rest."""
    from sma_plant.model import Actuator

    plant = Actuator(_shifted(1.5, 0.0), sigma=200.0, h=15.0, noise=True, noise_seed=5)
    est = AdaptiveEstimator(P, adapt=("dT_A", "dT_M"), use_resistance=False)
    v, seen = 0.0, []
    for k in range(int(14.0 / P.t_s)):
        e = est.step(v, plant.state.strain_measured)
        seen.append((est.at_initial_rest, e.dT_A_correction, e.dT_M_correction))
        v = 1.0 if k * P.t_s >= 1.0 else 0.0
        plant.step(v)
    assert all(a == 0.0 and m == 0.0 for rest, a, m in seen if rest)
    assert 0.5 < e.dT_A_correction < 3.0
    assert e.dT_M_correction == 0.0
    assert e.dT_A_correction_std < 1.5 and e.dT_M_correction_std == pytest.approx(1.5)
    assert math.isnan(e.dT_correction)
