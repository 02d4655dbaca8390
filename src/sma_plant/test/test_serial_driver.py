"""serial_driver_node in-process against the emulator: samples, commands, watchdog,
rejected lines, and parameter validation."""

from __future__ import annotations

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")
pytest.importorskip("serial")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sma_msgs.msg import StrainMeasurement, VoltageCommand  # noqa: E402

from sma_plant.ros import testing  # noqa: E402
from sma_plant.ros.node_util import ParameterError, control_qos  # noqa: E402
from sma_plant.board.driver_node import SerialDriverNode  # noqa: E402
from sma_plant.ros.testing import Harness, spin_until  # noqa: E402

WARN, ERROR = 1, 2  # DiagnosticStatus levels
SPIN = 0.005  # spin_once timeout [s]
ctx = testing.ctx  # the rclpy Context fixture


BOARD_SEED = 4  # the emulator's noise seed (fixture ``board``, conftest.py)


def test_samples_commands_watchdog_and_rejected_lines(ctx, board):
    node = SerialDriverNode(context=ctx, parameter_overrides=[
        Parameter("port", value=board.path)])
    h = Harness(ctx, node, period=SPIN)
    got: list[StrainMeasurement] = []
    answer = {"v": 0.5}
    pub = h.publisher(VoltageCommand, "voltage_cmd")

    def on_strain(m: StrainMeasurement) -> None:
        got.append(m)
        if answer["v"] is not None:
            pub.publish(VoltageCommand(tick=m.tick, voltage=answer["v"]))

    h.peer.create_subscription(StrainMeasurement, "strain", on_strain, control_qos())
    try:
        assert h.spin_until(lambda: len(got) >= 20 and node.sub_cmd.get_publisher_count(),
                            5.0)
        del got[:]  # matched: from here on every sample arrives
        assert h.spin_until(lambda: len(got) >= 80, 5.0)
        ticks = [m.tick for m in got]
        assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
        assert node.link == "connected" and node.board_info.board == "sma-emulator"
        m = got[-1]
        assert m.voltage_applied == 0.5 and m.current > 0.0
        assert m.resistance == pytest.approx(m.voltage_applied / m.current)
        assert 0.0 < m.strain < 0.1
        assert not any(name.endswith("plant/state") for name, _ in
                       h.peer.get_topic_names_and_types())  # no ground truth from hardware
        # clamped / non-finite commands: counted, the board gets [0, V_max]
        answer["v"] = 7.0
        n = len(got)
        assert h.spin_until(lambda: len(got) >= n + 20, 3.0)
        assert got[-1].voltage_applied == 1.0
        answer["v"] = math.nan
        n = len(got)
        assert h.spin_until(lambda: len(got) >= n + 20, 3.0)
        assert got[-1].voltage_applied == 0.0
        assert node.diag.counters["clamped_commands"] > 0
        assert node.diag.counters["rejected_nonfinite_commands"] > 0
        # garbled, checksum-failing, non-finite lines: counted, nothing published for them
        answer["v"] = 0.5
        n = len(got)
        board.garble(3)
        board.bad_checksum(2)
        assert h.spin_until(lambda: len(got) >= n + 20, 3.0)
        board.nonfinite(2)
        assert h.spin_until(lambda: len(got) >= n + 40, 3.0)
        c = node.diag.counters
        assert (c.get("rejected_garbled"), c.get("rejected_checksum"),
                c.get("rejected_nonfinite_strain")) == (3, 2, 2)
        assert all(math.isfinite(x.strain) for x in got)
        new = [x.tick for x in got[n - 1:]]
        assert sum(b - a - 1 for a, b in zip(new, new[1:])) == 4  # 2 CRC + 2 nan ticks
        assert node.diag.level == WARN  # the rejections are reported
        # commands stop: the host watchdog sends 0 V
        answer["v"] = 0.8
        n = len(got)
        assert h.spin_until(lambda: len(got) >= n + 20 and
                            got[-1].voltage_applied == 0.8, 3.0)
        answer["v"] = None
        t0 = time.monotonic()
        assert h.spin_until(lambda: got[-1].voltage_applied == 0.0, 1.0)
        assert time.monotonic() - t0 < 0.2
        assert node.watchdog_trips == 1
        assert board.stats().watchdog_trips == 0  # the host heartbeats kept the board on
        assert node.latencies_s and node.rate_hz() > 150.0
    finally:
        h.close()


def test_invalid_parameters_refused(ctx, tmp_path):
    bad = [("clock", "lockstep", "real time"), ("port", " ", "port"),
           ("watchdog_timeout", -0.01, "watchdog_timeout"),
           ("heartbeat_period", 0.5, "heartbeat_period")]
    for name, value, why in bad:
        with pytest.raises(ParameterError, match=why):
            SerialDriverNode(context=ctx, parameter_overrides=[
                Parameter(name, value=value)])
    missing = str(tmp_path / "no_such_device")
    node = SerialDriverNode(context=ctx, parameter_overrides=[
        Parameter("port", value=missing), Parameter("reconnect_period", value=0.05)])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        assert spin_until(ex, lambda: node.diag.level == ERROR, 2.0, SPIN)
        assert node.link == "disconnected" and "cannot open" in node.link_message
        res = node.set_parameters([Parameter("watchdog_timeout", value=-1.0)])[0]
        assert not res.successful and "watchdog_timeout" in res.reason
        assert node.params["watchdog_timeout"] == 0.03
        res = node.set_parameters([Parameter("port", value="/dev/ttyUSB9")])[0]
        assert not res.successful and "read-only" in res.reason
        assert node.params["port"] == missing
        res = node.set_parameters([Parameter("watchdog_timeout", value=0.05)])[0]
        assert res.successful and node.params["watchdog_timeout"] == 0.05
        assert node.published == 0  # nothing is invented without a board
    finally:
        ex.shutdown()
        node.close()
        node.destroy_node()
