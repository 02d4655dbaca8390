"""Tests of sma_controller.control.reference (strain reference generators)."""

import math
import random

import pytest
from sma_controller.control.reference import (
    Constant,
    CsvReference,
    RandomSteps,
    Square,
    from_dict,
    make_reference,
)

T_S = 0.005


# ---- square -----------------------------------------------------------------------------
def p5_square():
    """Thesis P5: 1..3 %, period 120 s, 40 s at 3 %, delay 120 s."""
    return Square(period=120.0, time_high=40.0, low=0.01, high=0.03, delay=120.0)


@pytest.mark.parametrize(
    "t, value, index, active",
    [
        (0.0, 0.01, 0, False),
        (119.995, 0.01, 0, False),
        (120.0, 0.03, 1, True),
        (159.995, 0.03, 1, True),
        (160.0, 0.01, 2, True),
        (239.995, 0.01, 2, True),
        (240.0, 0.03, 3, True),
        (280.0, 0.01, 4, True),
        (360.0 + 39.0, 0.03, 5, True),
    ],
)
def test_square_p5_timing(t, value, index, active):
    ref = p5_square()
    assert ref.value(t) == value
    assert ref.step_index(t) == index
    assert ref.active(t) is active


def test_square_switches_on_the_tick_computed_as_k_times_ts():
    ref = Square(period=60.0, time_high=20.0, low=0.01, high=0.03, delay=0.0)
    # P6 square: the tick at 20 s is the first low one, the tick at 60 s the first high
    for k_switch, before, after in ((4000, 0.03, 0.01), (12000, 0.01, 0.03),
                                    (16000, 0.03, 0.01)):
        assert ref.value((k_switch - 1) * T_S) == before
        assert ref.value(k_switch * T_S) == after


def test_square_step_index_increments_exactly_when_the_value_changes():
    ref = Square(period=60.0, time_high=20.0, low=0.01, high=0.03, delay=30.0)
    prev_v, prev_i = ref.value(0.0), ref.step_index(0.0)
    changes = 0
    for k in range(1, 8001):
        t = k * 0.05
        v, i = ref.value(t), ref.step_index(t)
        assert i in (prev_i, prev_i + 1)
        assert (v != prev_v) == (i != prev_i)
        changes += i != prev_i
        prev_v, prev_i = v, i
    # activation at 30 s (to high), then two changes per 60 s period up to 390 s (high)
    assert changes == ref.step_index(400.0) == 1 + 2 * 6
    assert ref.value(400.0) == 0.03


def test_square_full_duty_is_a_single_step():
    ref = Square(period=10.0, time_high=10.0, low=0.01, high=0.02, delay=5.0)
    assert ref.value(4.0) == 0.01
    assert all(ref.value(t) == 0.02 for t in (5.0, 10.0, 15.0, 99.0))
    assert ref.step_index(4.0) == 0
    assert ref.step_index(99.0) == 1


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(period=0.0), "period"),
        (dict(period=-1.0), "period"),
        (dict(period=math.nan), "period"),
        (dict(time_high=0.0), "time_high"),
        (dict(time_high=61.0), "time_high"),
        (dict(low=0.03, high=0.03), "low"),
        (dict(low=0.03, high=0.01), "low"),
        (dict(low=1.0, high=3.0), "percent"),
        (dict(low=-0.01), "low"),
        (dict(delay=-1.0), "delay"),
    ],
)
def test_square_validation_names_the_argument(kw, name):
    args = dict(period=60.0, time_high=20.0, low=0.01, high=0.03, delay=0.0)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        Square(**args)


# ---- random steps -------------------------------------------------------------------------
def test_random_steps_reproducible_in_range_and_piecewise_constant():
    a = RandomSteps(step_length=120.0, low=0.01, high=0.03, delay=120.0, seed=7)
    b = RandomSteps(step_length=120.0, low=0.01, high=0.03, delay=120.0, seed=7)
    c = RandomSteps(step_length=120.0, low=0.01, high=0.03, delay=120.0, seed=8)
    times = [120.0 + 120.0 * n + 60.0 for n in range(200)]
    va = [a.value(t) for t in times]
    assert va == [b.value(t) for t in times]
    assert va != [c.value(t) for t in times]
    assert all(0.01 <= v <= 0.03 for v in va)
    assert len(set(va)) == len(va)  # a new value every step
    # spread over the range (uniform): both thirds reached
    assert min(va) < 0.0135 and max(va) > 0.0265
    # constant within a step, new value at the boundary
    assert a.value(240.0) == a.value(359.995)
    assert a.value(360.0) != a.value(359.995)
    assert a.step_index(359.995) == 2 and a.step_index(360.0) == 3


def test_random_steps_before_delay():
    r = RandomSteps(step_length=10.0, low=0.01, high=0.03, delay=5.0, seed=1)
    assert r.value(4.99) == 0.01
    assert not r.active(4.99)
    assert r.step_index(4.99) == 0
    assert r.active(5.0) and r.step_index(5.0) == 1


def test_random_steps_value_independent_of_evaluation_order():
    times = [k * 3.7 for k in range(2000)]
    forward = RandomSteps(step_length=2.0, low=0.01, high=0.03, delay=1.0, seed=3)
    expected = [forward.value(t) for t in times]
    shuffled = times[:]
    random.Random(0).shuffle(shuffled)
    other = RandomSteps(step_length=2.0, low=0.01, high=0.03, delay=1.0, seed=3)
    got = {t: other.value(t) for t in shuffled}
    assert [got[t] for t in times] == expected
    # asking far ahead first does not change the early values either
    third = RandomSteps(step_length=2.0, low=0.01, high=0.03, delay=1.0, seed=3)
    third.value(1e5)
    assert [third.value(t) for t in times[:50]] == expected[:50]


@pytest.mark.parametrize(
    "kw, name",
    [
        (dict(step_length=0.0), "step_length"),
        (dict(low=0.02, high=0.01), "low"),
        (dict(high=3.0), "percent"),
        (dict(seed=-1), "seed"),
        (dict(seed=1.5), "seed"),
        (dict(delay=math.inf), "delay"),
    ],
)
def test_random_steps_validation(kw, name):
    args = dict(step_length=120.0, low=0.01, high=0.03, delay=0.0, seed=0)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        RandomSteps(**args)


# ---- constant -----------------------------------------------------------------------------
def test_constant():
    c = Constant(0.02, delay=3.0)
    assert c.value(0.0) == c.value(100.0) == 0.02
    assert not c.active(2.9) and c.active(3.0)
    assert c.step_index(2.9) == 0 and c.step_index(3.0) == c.step_index(1e4) == 1
    with pytest.raises(ValueError, match="percent"):
        Constant(2.0)


# ---- CSV ----------------------------------------------------------------------------------
def write(tmp_path, text, name="ref.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_csv_zero_order_hold_with_header_and_comments(tmp_path):
    path = write(tmp_path, "time,strain\n# a comment\n\n1.0, 0.02\n5.0,0.03\n9.0,0.03\n"
                           "12.5,0.01\n")
    r = CsvReference(path)
    assert r.times == [1.0, 5.0, 9.0, 12.5]
    assert r.value(0.0) == 0.02 and not r.active(0.0) and r.step_index(0.0) == 0
    assert r.value(1.0) == 0.02 and r.step_index(1.0) == 1
    assert r.value(4.999) == 0.02
    assert r.value(5.0) == 0.03 and r.step_index(5.0) == 2
    # a repeated value is no change
    assert r.value(9.5) == 0.03 and r.step_index(9.5) == 2
    assert r.value(12.5) == 0.01 and r.step_index(100.0) == 3


def test_csv_without_header(tmp_path):
    r = CsvReference(write(tmp_path, "0,0.01\n2,0.02\n"))
    assert r.value(1.0) == 0.01 and r.value(2.0) == 0.02


def test_csv_refuses_percent(tmp_path):
    path = write(tmp_path, "time,value\n0,1.0\n10,3.0\n")
    with pytest.raises(ValueError, match="percent") as exc:
        CsvReference(path)
    assert "ref.csv:2" in str(exc.value)


@pytest.mark.parametrize(
    "text, match",
    [
        ("t,v\n0,0.01\n0,0.02\n", "increase"),
        ("t,v\n5,0.01\n2,0.02\n", "increase"),
        ("t,v\n0,0.01\n1,abc\n", "expected"),
        ("t,v\n0,0.01,7\n", "expected"),
        ("t,v\n", "no 'time,value' rows"),
        ("t,v\n0,nan\n", "finite"),
        ("t,v\n0,-0.01\n", ">= 0"),
    ],
)
def test_csv_errors(tmp_path, text, match):
    with pytest.raises(ValueError, match=match):
        CsvReference(write(tmp_path, text))


# ---- factory ------------------------------------------------------------------------------
def test_factory_and_round_trip(tmp_path):
    sq = make_reference("square", period=60.0, time_high=20.0, low=0.01, high=0.03, delay=5.0)
    assert isinstance(sq, Square)
    rs = make_reference("random", step_length=10.0, low=0.01, high=0.03, seed=4)
    assert isinstance(rs, RandomSteps)
    assert isinstance(make_reference("random_steps", seed=1), RandomSteps)
    co = make_reference("constant", value=0.015)
    cv = make_reference("csv", path=write(tmp_path, "0,0.01\n3,0.02\n"))
    for ref in (sq, rs, co, cv):
        copy = from_dict(ref.to_dict())
        assert type(copy) is type(ref)
        for t in (0.0, 4.0, 7.5, 33.3, 61.0, 123.0):
            assert copy.value(t) == ref.value(t)
            assert copy.step_index(t) == ref.step_index(t)
    assert isinstance(from_dict({"type": "constant", "value": 0.02}), Constant)


def test_factory_errors():
    with pytest.raises(ValueError, match="kind"):
        make_reference("sine")
    with pytest.raises(ValueError, match="square"):
        make_reference("square", periode=3.0)
    with pytest.raises(ValueError, match="kind"):
        from_dict({"period": 60.0})
    with pytest.raises(ValueError, match="mapping"):
        from_dict(["square"])
