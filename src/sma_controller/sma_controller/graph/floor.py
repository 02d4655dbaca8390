"""floor: the lockstep graph with no science, to measure what the middleware alone costs
per tick (issue 16).

    python -m sma_controller.graph.floor ROLE --ros-args --params-file FILE -r __ns:=/sma

ROLE is one of the graph's roles (plant, estimator, zone_selector, controller, reference).
Each role's node has the node name, topics, message types, QoS (``LoopNode``'s loop QoS
and ``/clock``'s), executor (``spin``: EventsExecutor by default, ``gc.freeze``, the
switch interval) and lockstep handshake of the real node, and none of its science:

* plant: publishes strain(k), then /clock(k) (every ``lockstep_clock_every`` ticks; and
  plant/state only when somebody reads it), waits for voltage_cmd(k), then tick k+1;
  re-sends strain(k) after
  ``lockstep_resend_s`` without its command; holds the first tick until the graph is
  matched (``start_after_subscribers``); stops at ``duration`` with the real plant's log
  lines, so that the bring-up measures it as it measures the real plant;
* the others: once the messages of tick k of their inputs are in
  (:class:`~sma_controller.nodes.inputs.TickInputsNode`, a TickSync, as the zone selector
  and the controller do), they publish their outputs of tick k with the strain sample's
  header; a duplicate of the tick answered re-publishes its output.

The output messages hold constants (their defaults); only the header and the tick change.
The bring-up runs this graph with ``RunOptions(floor=True)`` and
``python -m sma_controller.bench_overhead --modes floor`` compares its speed with the
offline loop and the real graph.
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rosgraph_msgs.msg import Clock
from sma_msgs.msg import (ActuatorState, ControllerStatus, ControlZone, EstimatedState,
                          StrainMeasurement, StrainReference, VoltageCommand)

from sma_controller.nodes.inputs import TickInputsNode
from sma_ekf.nodes.ekf_node import EKF_SPECS
from sma_plant.nodes.plant_node import PLANT_SPECS
from sma_plant.ros.node_util import (Diagnostics, LoopNode, TickSync, clock_qos,
                                     has_readers, loop_specs, spin, tick_stamp)

#: role -> (node name, the inputs that make a tick, outputs: the first always published,
#: the others only when read, as the real nodes do with controller/status)
NODES: dict[str, tuple[str, tuple[tuple[str, Any], ...], tuple[tuple[str, Any], ...]]] = {
    "estimator": ("ekf", (("strain", StrainMeasurement),), (("estimate", EstimatedState),)),
    "zone_selector": ("zone_selector", (("estimate", EstimatedState),
                                        ("strain", StrainMeasurement),
                                        ("reference", StrainReference)),
                      (("zone", ControlZone),)),
    "controller": ("controller", (("strain", StrainMeasurement), ("estimate", EstimatedState),
                                  ("zone", ControlZone), ("reference", StrainReference)),
                   (("voltage_cmd", VoltageCommand), ("controller/status", ControllerStatus))),
    "reference": ("reference", (("strain", StrainMeasurement),),
                  (("reference", StrainReference),)),
}
ROLES = ("plant", *NODES)

_PLANT_KEYS = ("duration", "lockstep_resend_s", "lockstep_clock_every",
               "start_after_subscribers", "frame_id")
FLOOR_PLANT_SPECS = [*loop_specs(), *(s for s in PLANT_SPECS if s.name in _PLANT_KEYS)]
#: the estimator's zone input (the real node's TickSync fills it itself unless
#: ``use_zone``) and, with ``voltage_source: command``, voltage_cmd: subscribed, not waited for
FLOOR_EKF_SPECS = [*loop_specs(), *(s for s in EKF_SPECS if s.name == "voltage_source")]


class FloorNode(TickInputsNode, LoopNode):
    """A node of the graph but the plant, without science (module docstring)."""

    RESET_TEXT = "nothing to reset"

    def __init__(self, role: str, **kwargs: Any) -> None:
        name, inputs, outputs = NODES[role]
        super().__init__(name, FLOOR_EKF_SPECS if role == "estimator" else loop_specs(),
                         **kwargs)
        self.outputs = [(self.loop_publisher(typ, topic), typ()) for topic, typ in outputs]
        self._subscribe_inputs(inputs, TickSync)
        if role == "estimator":
            self.loop_subscription(ControlZone, "zone", _ignore)
            if self.params["voltage_source"] == "command":
                self.loop_subscription(VoltageCommand, "voltage_cmd", _ignore)
        self.diag = Diagnostics(self, f"floor {role}",
                                values=lambda: {"tick": self.sync.last_fired})
        self.get_logger().info(f"floor {role}: the topics and handshake of {name}, no science")

    def _reset_run(self) -> None:
        pass

    def _on_tick(self, tick: int, msgs: dict[str, Any]) -> None:
        header = msgs["strain"].header  # every role's inputs have the strain
        for i, (pub, msg) in enumerate(self.outputs):
            msg.header = header
            msg.tick = tick
            if i == 0:
                self._publish_output(pub, msg)  # re-published for a duplicate of the tick
            elif has_readers(pub):
                pub.publish(msg)


def _ignore(_msg: Any) -> None:
    pass


class FloorPlant(LoopNode):
    """The plant without its model (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant", FLOOR_PLANT_SPECS, **kwargs)
        self.pub_strain = self.loop_publisher(StrainMeasurement, "strain")
        self.pub_state = self.loop_publisher(ActuatorState, "plant/state")
        self.pub_clock = self.local_publisher(self.create_publisher(Clock, "/clock",
                                                                    clock_qos()))
        self.sub_cmd = self.loop_subscription(VoltageCommand, "voltage_cmd", self._on_command)
        self.strain = StrainMeasurement()
        self.strain.header.frame_id = self.params["frame_id"]
        self.state = ActuatorState()
        self.tick = 0
        self.last_tick = round(self.params["duration"] / self.dt)
        self._last_send = 0.0
        self.diag = Diagnostics(self, "floor plant",
                                values=lambda: {"tick": self.tick, "t [s]": self.tick * self.dt})
        self._steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(0.005, self._start_when_matched, clock=self._steady)
        self.get_logger().info("floor plant: the topics and handshake of plant, no science")

    def _start_when_matched(self) -> None:
        n = int(self.params["start_after_subscribers"])
        if self.pub_strain.get_subscription_count() < n or (
                n and self.sub_cmd.get_publisher_count() < 1):
            return
        self.destroy_timer(self._timer)
        self._timer = self.create_timer(0.01, self._resend, clock=self._steady)
        self.get_logger().info("plant: first tick")
        self._publish()

    def _on_command(self, msg: VoltageCommand) -> None:
        if int(msg.tick) != self.tick or self.shutdown_requested:
            return
        self.tick += 1
        self._publish()
        if self.last_tick > 0 and self.tick >= self.last_tick:
            self.get_logger().info(f"plant: duration {self.params['duration']} s reached at "
                                   f"tick {self.tick}")
            self.get_logger().info(f"floor plant: {self.diag.counters.get('lockstep_resends', 0)}"
                                   " re-sends of a strain sample without its command")
            self.shutdown_requested = True

    def _resend(self) -> None:
        if time.monotonic() - self._last_send >= self.params["lockstep_resend_s"]:
            self.diag.count("lockstep_resends")
            self._publish()

    def _publish(self) -> None:
        stamp = tick_stamp(self.tick, self.dt)
        self.strain.header.stamp = stamp
        self.strain.tick = self.tick
        self.pub_strain.publish(self.strain)
        if self.tick % self.params["lockstep_clock_every"] == 0:
            self.pub_clock.publish(Clock(clock=stamp))
        if self.pub_state.get_subscription_count() > 0:
            self.state.header = self.strain.header
            self.state.tick = self.tick
            self.pub_state.publish(self.state)
        self._last_send = time.monotonic()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    role = argv[1] if len(argv) > 1 else ""
    if role not in ROLES:
        print(f"usage: python -m sma_controller.graph.floor {{{','.join(ROLES)}}} "
              "--ros-args ...", file=sys.stderr)
        return 2
    return spin(FloorPlant if role == "plant" else functools.partial(FloorNode, role), argv)


if __name__ == "__main__":
    raise SystemExit(main())
