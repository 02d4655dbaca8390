"""plant_node in-process: both clocks, watchdog, input sanitising, parameter validation."""

from __future__ import annotations

import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from sma_msgs.msg import ActuatorState as ActuatorStateMsg  # noqa: E402
from sma_msgs.msg import StrainMeasurement, VoltageCommand  # noqa: E402

from sma_plant.model import Actuator  # noqa: E402
from sma_plant.ros import testing  # noqa: E402
from sma_plant.ros.node_util import ParameterError, control_qos  # noqa: E402
from sma_plant.nodes.plant_node import PlantNode, profile_value  # noqa: E402
from sma_plant.model.self_sensing import ResistanceSensor  # noqa: E402
from sma_plant.ros.testing import Harness, params  # noqa: E402


ctx = testing.ctx  # the rclpy Context fixture


def test_profile_value_zero_order_hold():
    prof = [0.0, 200.0, 10.0, 250.0]
    assert profile_value(prof, 5.0, 1.0) == 200.0
    assert profile_value(prof, 10.0, 1.0) == 250.0
    assert profile_value([5.0, 3.0], 1.0, 7.0) == 7.0


def test_lockstep_is_the_offline_model_bitwise(ctx):
    plant = PlantNode(context=ctx, parameter_overrides=params(
        clock="lockstep", noise_seed=7, sigma=200.0, h=15.0, publish_resistance=True))
    h = Harness(ctx, plant)
    got: list[StrainMeasurement] = []
    pub = h.publisher(VoltageCommand, "voltage_cmd")

    def voltage_for(k: int) -> float:
        return 0.9 if (k // 150) % 2 == 0 else 0.0

    def on_strain(m: StrainMeasurement) -> None:
        if got and m.tick == got[-1].tick:
            pub.publish(VoltageCommand(tick=m.tick, voltage=voltage_for(m.tick)))
            return
        got.append(m)
        pub.publish(VoltageCommand(tick=m.tick, voltage=voltage_for(m.tick)))

    h.peer.create_subscription(StrainMeasurement, "strain", on_strain, control_qos())
    truth: list[ActuatorStateMsg] = h.recorder(ActuatorStateMsg, "plant/state")
    n = 600
    assert h.spin_until(lambda: len(got) > n, 30.0), f"only {len(got)} ticks"
    ticks = [m.tick for m in got]
    assert ticks[: n] == list(range(ticks[0], ticks[0] + n))
    # offline reference with the same seed and commands
    ref = Actuator(sigma=200.0, h=15.0, noise_seed=7)
    expected = {0: ref.state}
    for k in range(ticks[-1]):
        expected[k + 1] = ref.step(voltage_for(k), 0.005)
    # self-sensing: the same sensor stream (default seed 2), one draw per published tick
    sensor = ResistanceSensor(seed=2)
    resist = {k: sensor.measure(expected[k].voltage, expected[k].r_el)
              for k in range(ticks[0], ticks[0] + n)}
    for m in got[: n]:
        s = expected[m.tick]
        assert m.strain == s.strain_measured  # bitwise
        r, var = resist[m.tick]
        if s.voltage > 0.0:
            assert m.resistance == r and m.resistance_variance == var
            assert abs(m.resistance - s.r_el) < 6.0 * math.sqrt(var)
        else:
            assert math.isnan(m.resistance) and math.isnan(m.resistance_variance)
        assert m.header.stamp.sec * 1e9 + m.header.stamp.nanosec == pytest.approx(
            m.tick * 5e6, abs=1)
    assert max(t.t1 for t in truth) > 30.0, "0.9 V pulses heat the wire"
    assert [t.tick for t in truth[:n]] == ticks[:n]
    h.close()


def test_realtime_ticks_watchdog_and_sanitising(ctx):
    plant = PlantNode(context=ctx, parameter_overrides=params(
        clock="realtime", watchdog_timeout=0.05, noise_variance=0.0))
    h = Harness(ctx, plant)
    got: list[StrainMeasurement] = h.recorder(StrainMeasurement, "strain")
    pub = h.publisher(VoltageCommand, "voltage_cmd")
    try:
        assert h.spin_until(lambda: len(got) >= 40, 5.0)
        assert all(m.voltage_applied == 0.0 for m in got), "no command yet: 0 V"
        # commands answering each tick -> applied
        sending = {"v": 0.5}

        def answer(m: StrainMeasurement) -> None:
            if sending["v"] is not None:
                pub.publish(VoltageCommand(tick=m.tick, voltage=sending["v"]))

        h.peer.create_subscription(StrainMeasurement, "strain", answer, control_qos())
        n0 = len(got)
        assert h.spin_until(lambda: len(got) >= n0 + 60, 5.0)
        assert got[-1].voltage_applied == 0.5
        # out of range is clamped, non-finite replaced by 0 V; both counted
        sending["v"] = 7.0
        n1 = len(got)
        assert h.spin_until(lambda: len(got) >= n1 + 30, 5.0)
        assert got[-1].voltage_applied == plant.actuator.params.V_SAT
        sending["v"] = math.nan
        n2 = len(got)
        assert h.spin_until(lambda: len(got) >= n2 + 30, 5.0)
        assert got[-1].voltage_applied == 0.0
        assert plant.diag.counters["clamped_commands"] > 0
        assert plant.diag.counters["rejected_nonfinite_commands"] > 0
        # commands stop -> watchdog -> 0 V within the timeout plus a tick or two
        sending["v"] = 0.5
        n3 = len(got)
        assert h.spin_until(lambda: len(got) >= n3 + 20, 5.0)
        assert got[-1].voltage_applied == 0.5
        sending["v"] = None
        t_stop = time.monotonic()
        assert h.spin_until(lambda: got[-1].voltage_applied == 0.0, 2.0)
        assert time.monotonic() - t_stop < 0.5
        assert plant.watchdog_trips >= 1
        # the tick rate is real (loose bound here: the benchmark measures it precisely)
        assert 150.0 < plant.ticker.rate_hz() < 250.0
        assert plant.latencies_s, "latency of answered ticks is measured"
    finally:
        h.close()


def test_invalid_parameters_refused(ctx):
    with pytest.raises(ParameterError, match="h"):
        PlantNode(context=ctx, parameter_overrides=params(h=-1.0, clock="lockstep"))
    with pytest.raises(ParameterError, match="A_S"):
        PlantNode(context=ctx, parameter_overrides=params(**{"model.A_S": 70.0},
                                                           clock="lockstep"))
    plant = PlantNode(context=ctx, parameter_overrides=params(clock="lockstep"))
    try:
        res = plant.set_parameters([Parameter("model.A_S", value=60.0)])[0]
        assert not res.successful and "A_S" in res.reason
        assert plant.actuator.params.A_S == 49.4
        res = plant.set_parameters([Parameter("load_profile", value=[0.0, 200.0, 0.0, 1.0])])[0]
        assert not res.successful and "increase" in res.reason
        res = plant.set_parameters([Parameter("sigma", value=250.0)])[0]
        assert res.successful
        assert plant.params["sigma"] == 250.0
        res = plant.set_parameters([Parameter("model.A_F", value=58.0)])[0]
        assert res.successful and plant.actuator.params.A_F == 58.0
    finally:
        plant.close()
        plant.destroy_node()


def test_integer_start_values_of_float_parameters_are_taken(ctx):
    """`-p h:=35` (an integer literal) and `load_profile: [0, 200, 10, 250]` in a params file
    mean floats: taken, not refused with rclpy's type error; a wrong value still refused."""
    plant = PlantNode(context=ctx, parameter_overrides=params(
        h=35, sigma=180, clock="lockstep", load_profile=[0, 200, 10, 250]))
    try:
        assert plant.params["h"] == 35.0 and isinstance(plant.params["h"], float)
        assert plant.params["sigma"] == 180.0
        assert plant.params["load_profile"] == [0.0, 200.0, 10.0, 250.0]
        assert plant.get_parameter("h").type_ == Parameter.Type.DOUBLE
    finally:
        plant.close()
        plant.destroy_node()
    with pytest.raises(ParameterError, match="h"):
        PlantNode(context=ctx, parameter_overrides=params(h=-3, clock="lockstep"))


def test_memory_rule_parameter(ctx):
    """model.memory (MODEL.md 6): return_point by default, zone_entry on request, anything
    else refused with the allowed values; read-only while running."""
    with pytest.raises(ParameterError, match="return_point, zone_entry"):
        PlantNode(context=ctx, parameter_overrides=params(**{"model.memory": "thesis"},
                                                           clock="lockstep"))
    plant = PlantNode(context=ctx, parameter_overrides=params(clock="lockstep"))
    try:
        assert plant.actuator.memory_rule == "return_point"
        res = plant.set_parameters([Parameter("model.memory", value="zone_entry")])[0]
        assert not res.successful and "read-only" in res.reason
    finally:
        plant.close()
        plant.destroy_node()
    plant = PlantNode(context=ctx, parameter_overrides=params(
        **{"model.memory": "zone_entry"}, clock="lockstep"))
    try:
        assert plant.actuator.memory_rule == "zone_entry"
    finally:
        plant.close()
        plant.destroy_node()


@pytest.mark.parametrize("every", [1, 10])
def test_lockstep_clock_every(ctx, every):
    """/clock at every tick by default; with ``lockstep_clock_every`` N at the ticks
    0, N, 2N, ... only (stamp k * t_s), the strain samples unchanged."""
    from rosgraph_msgs.msg import Clock

    from sma_plant.ros.node_util import clock_qos

    plant = PlantNode(context=ctx, parameter_overrides=params(
        clock="lockstep", lockstep_clock_every=every))
    h = Harness(ctx, plant)
    got: list[StrainMeasurement] = []
    pub = h.publisher(VoltageCommand, "voltage_cmd")
    clocks: list[int] = []
    h.peer.create_subscription(Clock, "/clock", lambda m: clocks.append(
        m.clock.sec * 1_000_000_000 + m.clock.nanosec), clock_qos())

    def on_strain(m: StrainMeasurement) -> None:
        if not got or m.tick != got[-1].tick:
            got.append(m)
        pub.publish(VoltageCommand(tick=m.tick, voltage=0.0))

    h.peer.create_subscription(StrainMeasurement, "strain", on_strain, control_qos())
    assert h.spin_until(lambda: len(got) > 100, 30.0)
    h.spin_for(0.2)
    ticks = sorted({round(ns / 5e6) for ns in clocks})
    assert ticks, "no /clock"
    assert all(t % every == 0 for t in ticks)
    last = got[-1].tick
    # best-effort /clock, depth 1: most of them arrive (none lost on one host)
    assert len(ticks) >= 0.8 * (last // every)
    h.close()
