"""open_loop_node: an open-loop voltage source in the controller's place (protocols P1-P3).

On every ``strain`` sample (sma_msgs/StrainMeasurement) of tick k it publishes
``voltage_cmd`` (sma_msgs/VoltageCommand) for tick k (in lockstep with
``wait_for_estimate``, once ``estimate`` of tick k is in as well: the estimator then is in
the lockstep handshake, as it is through the controller in closed loop; else the
plant would outrun it): ``level`` [V] inside the intervals
[on, off) of ``pulses`` ([on0, off0, on1, off1, ...] in s), 0 V elsewhere, at
t = k * ``sample_time``: :class:`sma_controller.experiments.loop.PulseTrain` through
:class:`sma_controller.experiments.loop.OpenLoopVoltage`, the objects of the offline runner, so that
a
lockstep run is the offline open-loop run bitwise. A strain sample of a tick already
answered (the lockstep re-send) is answered again with the same command. The header is the
strain sample's (stamp = tick time).

Parameters: ``pulses`` (s, pairs, increasing, on < off), ``level`` (V, 0..10; the plant
clamps to its V_SAT), ``clock``, ``wait_for_estimate``, ``sample_time`` (s),
``qos_depth``, ``executor``. Invalid values are
refused with the reason (at start: exit code 2).
"""

from __future__ import annotations

import threading
from typing import Any

from sma_msgs.msg import EstimatedState, StrainMeasurement, VoltageCommand
from sma_plant.ros.node_util import (
    Diagnostics,
    LoopNode,
    ParamSpec,
    TickSync,
    clock_spec,
    loop_specs,
    spin,
)

from sma_controller.experiments.loop import OpenLoopVoltage, PulseTrain
from sma_controller.nodes.inputs import LastOutput


def _pulses_check(values: list[float]) -> str | None:
    if len(values) % 2:
        return f"pulses: needs [on0, off0, on1, off1, ...] pairs, got {len(values)} numbers"
    if any(v < 0 for v in values):
        return "pulses: times must be >= 0 s"
    if any(b <= a for a, b in zip(values, values[1:])):
        return "pulses: times must increase strictly (on < off < next on)"
    return None


OPEN_LOOP_SPECS = [
    ParamSpec("pulses", [], "voltage on over [on, off) intervals: [on0, off0, on1, off1, ...]",
              "s", validator=_pulses_check),
    ParamSpec("level", 1.0, "voltage inside the pulses", "V", 0.0, 10.0),
    clock_spec("lockstep: answer strain(k) once estimate(k) is in too (with "
               "wait_for_estimate)"),
    ParamSpec("wait_for_estimate", True, "lockstep: keep the estimator in the handshake",
              read_only=True),
    *loop_specs("tick period t_s: tick k is at t = k * t_s"),
]


def source_from_values(values: dict[str, Any]) -> OpenLoopVoltage:
    p = list(values["pulses"])
    return OpenLoopVoltage(PulseTrain(list(zip(p[0::2], p[1::2])), float(values["level"])))


class OpenLoopNode(LastOutput, LoopNode):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("open_loop", OPEN_LOOP_SPECS, on_change=self._on_change, **kwargs)
        self._lock = threading.RLock()  # the sync fires _answer under the lock
        v = self.params.values
        self.source = source_from_values(v)
        self.pub = self.loop_publisher(VoltageCommand, "voltage_cmd")
        self.loop_subscription(StrainMeasurement, "strain", self._on_strain)
        self._sync = None
        if v["clock"] == "lockstep" and v["wait_for_estimate"]:
            self._sync = TickSync(("strain", "estimate"), self._on_tick)
            self.loop_subscription(EstimatedState, "estimate", self._on_estimate)
        self.diag = Diagnostics(self, "open-loop voltage", values=self._diag_values)
        self.get_logger().info(f"open_loop: {len(v['pulses']) // 2} pulses at "
                               f"{v['level']} V, t_s={self.dt} s")

    def _on_change(self, changed: dict[str, Any]) -> str | None:
        with self._lock:
            self.source = source_from_values(changed["__all__"])
        return None

    def _on_estimate(self, msg: EstimatedState) -> None:
        with self._lock:
            self._sync.put("estimate", int(msg.tick), msg)

    def _on_tick(self, tick: int, msgs: dict[str, Any]) -> None:
        self._answer(msgs["strain"])

    def _on_strain(self, msg: StrainMeasurement) -> None:
        tick = int(msg.tick)
        with self._lock:
            if self._republish(tick):  # the lockstep re-send of the tick answered last
                return
            if self._sync is not None:
                last = self._last_out
                if last is not None and tick < last.tick:
                    self._sync.reset()  # a new run
                self._sync.put("strain", tick, msg)
                return
        self._answer(msg)

    def _answer(self, msg: StrainMeasurement) -> None:
        tick = int(msg.tick)
        with self._lock:
            out = VoltageCommand()
            out.header = msg.header
            out.tick = tick
            out.voltage = float(self.source.command(tick * self.dt, 0.0, 0.0, 0, None))
            self._publish_output(self.pub, out)

    def _diag_values(self) -> dict[str, Any]:
        last = self._last_out
        return {} if last is None else {"tick": last.tick, "voltage [V]": last.voltage}


def main(args: list[str] | None = None) -> int:
    return spin(OpenLoopNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
