"""sma_plant.model.self_sensing: resistance from V and I, its variance, refused samples."""

from __future__ import annotations

import math
import statistics

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sma_plant.model.self_sensing import (
    CURRENT_NOISE_STD,
    MIN_CURRENT_SIGMAS,
    ResistanceSensor,
    resistance_from_vi,
)


def test_first_order_variance():
    r, var = resistance_from_vi(1.0, 3.0, 2e-3, 5e-3)
    assert r == pytest.approx(1.0 / 3.0)
    assert var == pytest.approx(r * r * ((2e-3 / 1.0) ** 2 + (5e-3 / 3.0) ** 2), rel=1e-12)


@pytest.mark.parametrize("v,i", [(0.0, 1.0), (-0.1, 1.0), (1.0, 0.0), (1.0, -2.0),
                                 (1.0, 0.5 * MIN_CURRENT_SIGMAS * CURRENT_NOISE_STD),
                                 (math.nan, 1.0), (1.0, math.inf)])
def test_refused_when_current_too_small_or_not_finite(v, i):
    r, var = resistance_from_vi(v, i)
    assert math.isnan(r) and math.isnan(var)


@settings(max_examples=50, deadline=None)
@given(v=st.floats(0.05, 1.0), r=st.floats(0.2, 0.4))
def test_sample_is_close_to_truth_and_variance_positive(v, r):
    s = ResistanceSensor(seed=3)
    rm, var = s.measure(v, r)
    if v / r < s.min_current:
        assert math.isnan(rm)
        return
    assert var > 0.0
    assert abs(rm - r) < 8.0 * math.sqrt(var)


def test_sensor_statistics_match_the_published_variance():
    """Over many draws the sample variance of R_m matches the published variance (the
    first-order propagation is what the estimator's resistance channel assumes)."""
    s = ResistanceSensor(seed=11)
    draws = [s.measure(0.5, 0.3) for _ in range(20000)]
    rs = [d[0] for d in draws]
    mean_var = statistics.fmean(d[1] for d in draws)
    assert statistics.fmean(rs) == pytest.approx(0.3, abs=5e-5)
    assert statistics.pvariance(rs) == pytest.approx(mean_var, rel=0.05)


def test_zero_voltage_and_disabled_sensor_give_no_sample():
    assert all(math.isnan(x) for x in ResistanceSensor(seed=1).measure(0.0, 0.3))
    assert all(math.isnan(x) for x in ResistanceSensor(seed=1, enabled=False).measure(1.0, 0.3))
    a = ResistanceSensor(seed=5)
    b = ResistanceSensor(seed=5)
    assert [a.measure(0.8, 0.3) for _ in range(5)] == [b.measure(0.8, 0.3) for _ in range(5)]
    with pytest.raises(ValueError):
        ResistanceSensor(voltage_std=-1.0)
