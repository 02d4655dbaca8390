"""node_util.DeadlineTicker: absolute deadlines, no tick skipped after a stall, lateness
counted, errors kept. Only orderings are asserted, never durations: the machine is shared."""

from __future__ import annotations

import threading
import time

import pytest

pytest.importorskip("rclpy")

from sma_plant.ros.node_util import DeadlineTicker  # noqa: E402

PERIOD = 0.002


def _run(callback, n: int, timeout: float = 10.0, **kw) -> tuple[DeadlineTicker, list]:
    starts: list[tuple[int, int]] = []
    done = threading.Event()

    def cb(k: int) -> None:
        starts.append((k, time.monotonic_ns()))
        callback(k)
        if k + 1 >= n:
            done.set()

    t = DeadlineTicker(PERIOD, cb, **kw)
    t.start()
    assert done.wait(timeout), "the ticker did not reach its ticks"
    t.stop()
    assert not t.running
    return t, starts


def test_ticks_start_at_or_after_their_absolute_deadline_in_order():
    t, starts = _run(lambda k: None, 50)
    ks = [k for k, _ in starts]
    assert ks[:50] == list(range(50))
    for k, ns in starts:
        assert ns >= t.start_ns + k * t.period_ns  # never early
    assert t.ticks >= 50 and t.rate_hz() > 0.0


def test_a_stalled_tick_is_caught_up_back_to_back_without_skipping():
    stall = 5 * PERIOD

    def cb(k: int) -> None:
        if k == 3:
            time.sleep(stall)

    t, starts = _run(cb, 20)
    ks = [k for k, _ in starts]
    assert ks[:20] == list(range(20))  # no tick number skipped
    # the ticks due during the stall ran late: counted
    assert t.late >= 1
    assert t.max_lateness_s >= PERIOD
    # tick 4 started after the stall ended, i.e. behind its own deadline
    t4 = dict(starts)[4]
    assert t4 - dict(starts)[3] >= int(stall * 1e9)


def test_callback_error_stops_the_loop_and_is_kept():
    def cb(k: int) -> None:
        if k == 2:
            raise RuntimeError("boom")

    t = DeadlineTicker(PERIOD, cb)
    t.start()
    end = time.monotonic() + 5.0
    while t.running and time.monotonic() < end:
        time.sleep(0.01)
    assert not t.running
    assert isinstance(t.error, RuntimeError) and t.ticks == 2


def test_bad_period_is_refused():
    with pytest.raises(ValueError):
        DeadlineTicker(0.0, lambda k: None)
