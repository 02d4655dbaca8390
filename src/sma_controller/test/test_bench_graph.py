"""bench_graph's figures from synthetic arrival and source stamps (no graph is started:
the real-time runs are the benchmark itself, never a test)."""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from sma_controller.graph import bench as bench_graph  # noqa: E402
from sma_controller.graph.bringup import build_parser, options_from_args  # noqa: E402

MS = 1_000_000  # ns


def _stamps(ticks, per_stage_ms):
    """Source stamps of a chain whose stages take the given times [ms] on every tick."""
    src = {t: {} for t in bench_graph.STAGE_TOPICS}
    for k in ticks:
        t0 = k * 5 * MS
        src["strain"][k] = t0
        src["reference"][k] = t0 + int(per_stage_ms["reference"] * MS)
        src["estimate"][k] = t0 + int(per_stage_ms["estimator"] * MS)
        zone_start = max(src["estimate"][k], src["reference"][k])
        src["zone"][k] = zone_start + int(per_stage_ms["zone_selector"] * MS)
        src["voltage_cmd"][k] = src["zone"][k] + int(per_stage_ms["controller"] * MS)
    return src


def test_stage_latencies_split_the_chain_into_its_nodes():
    ticks = list(range(100))
    src = _stamps(ticks, {"reference": 0.2, "estimator": 0.8, "zone_selector": 0.5,
                          "controller": 0.4})
    # one slow estimator tick: 4.5 ms more, so that its chain exceeds the 5 ms period
    src["estimate"][50] += int(4.5 * MS)
    src["zone"][50] += int(4.5 * MS)
    src["voltage_cmd"][50] += int(4.5 * MS)
    st = bench_graph.stage_latencies(src, ticks)
    assert set(st) == set(bench_graph.STAGES)
    assert st["estimator"]["p50_ms"] == pytest.approx(0.8)
    assert st["estimator"]["max_ms"] == pytest.approx(5.3)
    assert st["zone_selector"]["max_ms"] == pytest.approx(0.5)
    assert st["controller"]["p50_ms"] == pytest.approx(0.4)
    assert st["chain"]["p50_ms"] == pytest.approx(1.7)
    assert st["chain"]["over_period"] == 1
    assert st["estimator"]["over_1ms"] == 1
    assert st["chain"]["n"] == 100


def test_stage_latencies_skip_ticks_with_a_missing_sample():
    ticks = list(range(10))
    src = _stamps(ticks, {"reference": 0.1, "estimator": 0.5, "zone_selector": 0.3,
                          "controller": 0.3})
    del src["zone"][3]
    st = bench_graph.stage_latencies(src, ticks)
    assert st["zone_selector"]["n"] == 9 and st["controller"]["n"] == 9
    assert st["estimator"]["n"] == 10
    assert bench_graph.stage_latencies({t: {} for t in bench_graph.STAGE_TOPICS},
                                       ticks) == {}


def test_serial_plant_defaults_to_real_time():
    ns = build_parser().parse_args(["p6_square", "--plant", "serial", "--port", "/dev/x"])
    assert options_from_args(ns).clock == "realtime"
    ns = build_parser().parse_args(["p6_square"])
    assert options_from_args(ns).clock == "lockstep"


def test_priority_choices():
    from sma_controller.graph.bringup import (
        AUTO_RT_PRIORITY,
        BringupError,
        parse_priority,
        priority_text,
        rt_permitted,
    )

    assert parse_priority("auto", "lockstep") is None  # no deadline: no real-time class
    expect = ("rt", AUTO_RT_PRIORITY) if rt_permitted() else None
    assert parse_priority("auto", "realtime") == expect
    assert parse_priority("normal") is None and parse_priority("") is None
    assert parse_priority("nice:5") == ("nice", 5)
    assert parse_priority("rt:80") == ("rt", 80)
    for bad in ("rt:0", "rt:100", "nice:20", "fifo:3", "rt:x"):
        with pytest.raises(BringupError, match="priority"):
            parse_priority(bad)
    assert priority_text(None) == "normal"
    assert priority_text(("rt", 50)) == "SCHED_FIFO 50"
    assert priority_text(("nice", -5)) == "nice -5"


def test_stall_figures_count_late_wakeups():
    late = [50_000] * 990 + [1_500_000] * 5 + [3_000_000] * 3 + [7_000_000, 33_000_000]
    f = bench_graph.stall_figures(late, 0.001)
    assert f["wakeups"] == 1000 and f["period_ms"] == 1.0
    assert (f["over_1ms"], f["over_2_5ms"], f["over_5ms"]) == (10, 5, 2)
    assert f["max_ms"] == 33.0
    assert f["p99_ms"] == 1.5  # the 991st of 1000 sorted
    assert bench_graph.stall_figures([], 0.001) == {"wakeups": 0}


def test_stall_monitor_runs_and_stops():
    bench_graph.StallMonitor(None).stop()  # never started (no sample came): no error
    m = bench_graph.StallMonitor(None, period_s=0.002)
    m.start()
    end = time.monotonic() + 5.0
    while len(m.late_ns) < 5 and time.monotonic() < end:
        time.sleep(0.01)
    m.stop()
    n = len(m.late_ns)
    assert n >= 5 and all(x >= 0 for x in m.late_ns)
    time.sleep(0.02)
    assert len(m.late_ns) == n  # stopped


def test_cpu_window():
    clock = iter([1.0, 3.0])
    w = bench_graph.CpuWindow(lambda: next(clock))
    assert w.percent() is None  # not started
    w.stop()
    assert w.percent() is None
    w.start()
    time.sleep(0.05)
    w.stop()
    pct = w.percent()
    assert pct is not None and pct > 0.0  # 2 CPU seconds over the (short) window
