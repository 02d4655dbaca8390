"""Monitoring a run: the plant's status and log, recorder matches, progress. (Part of the
``sma_controller.graph.bringup`` package.)
"""

from __future__ import annotations

import re
import time
from pathlib import Path
from typing import Any


def plant_status(status: dict[str, dict[str, str]]) -> dict[str, str]:
    """The /diagnostics values of the plant role: plant_node ("plant: simulated plant")
    or serial_driver_node ("plant: serial driver"); both run as node "plant"."""
    for name, values in status.items():
        if name.startswith("plant: "):
            return values
    return {}


# -------------------------------------------------------------------------------------
# Log parsing (the plant's own figures)

_TIME_RE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[([^\]]*)\]: (.*)$")
_TIMING_RE = re.compile(
    r"plant timing: rate ([\d.]+) Hz, late ticks (\d+), missed commands (\d+), "
    r"latency p50 ([\d.nan]+) ms p99 ([\d.nan]+) ms")
_DURATION_RE = re.compile(r"plant: duration ([\d.e+-]+) s reached at tick (\d+)")


def parse_plant_log(text: str) -> dict[str, Any]:
    """Wall times of the plant's start and end lines and its timing line."""
    out: dict[str, Any] = {}
    for line in text.splitlines():
        m = _TIME_RE.match(line.strip())
        if not m:
            continue
        stamp, msg = float(m.group(2)), m.group(4)
        if msg.startswith("plant: first tick"):
            out["start_wall"] = stamp
        d = _DURATION_RE.search(msg)
        if d:
            out["end_wall"] = stamp
            out["final_tick"] = int(d.group(2))
        t = _TIMING_RE.search(msg)
        if t:
            out["rate_hz"] = float(t.group(1))
            out["late_ticks"] = int(t.group(2))
            out["missed_commands"] = int(t.group(3))
            out["latency_p50_ms"] = float(t.group(4))
            out["latency_p99_ms"] = float(t.group(5))
    return out


_MATCH_RE = re.compile(r"recorder: matched (\S+) publishers (\d+)")


def recorder_matches(log_file: Path) -> dict[str, int]:
    """The recorder's latest matched-publisher count per topic (from its log)."""
    out: dict[str, int] = {}
    try:
        text = log_file.read_text(errors="replace")
    except OSError:
        return out
    for m in _MATCH_RE.finditer(text):
        out[m.group(1)] = int(m.group(2))
    return out


# -------------------------------------------------------------------------------------
# The monitor (an rclpy node of the bring-up process: /diagnostics and the graph)


class Monitor:
    def __init__(self, namespace: str) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("bringup_monitor", namespace=namespace,
                                      context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.namespace = namespace
        self.status: dict[str, dict[str, str]] = {}
        self.plant_ticks: list[tuple[float, int, float]] = []  # (wall, tick, t)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg: Any) -> None:
        now = time.monotonic()
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            values["_message"] = st.message
            values["_level"] = str(int.from_bytes(st.level, "little")
                                   if isinstance(st.level, bytes) else int(st.level))
            self.status[st.name] = values
            if st.name.startswith("plant:") and "tick" in values:
                try:
                    self.plant_ticks.append((now, int(values["tick"]),
                                             float(values.get("t [s]", "nan"))))
                except ValueError:
                    pass

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def subscribers(self, topic: str) -> list[str]:
        name = topic if topic.startswith("/") else f"{self.namespace.rstrip('/')}/{topic}"
        return [i.node_name for i in self.node.get_subscriptions_info_by_topic(name)]

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)
