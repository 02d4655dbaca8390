"""reference_node: the strain reference generator as a ROS 2 node (thin wrapper of
:mod:`sma_controller.control.reference`).

On every ``strain`` sample (sma_msgs/StrainMeasurement) of tick k it publishes
``reference`` (sma_msgs/StrainReference) for tick k: the generator's value, step_index and
active flag at t = k * ``sample_time`` (NODES.md tick protocol), with the strain sample's
header (stamp = tick time, frame_id). Only the tick of the strain sample is used, not its
value. A strain sample of a tick already answered (the lockstep re-send) is answered with
the same message again. The generator is stateless (a function of t), so the same tick
always gives the same reference, in lockstep as in real time: there is no ``clock``
parameter.

Parameters (units MODEL.md section 1, strain as a FRACTION: 0.03 = 3 %; values above 0.2
are refused as percent): ``kind`` square | random | constant | csv and the generator's
parameters (``period``, ``time_high``, ``low``, ``high``, ``delay``, ``step_length``,
``seed``, ``value``, ``csv_path``; see ``config/reference.yaml``). Invalid values at start:
the node refuses to start (exit code 2, the reason printed). At run time a change of any
of them rebuilds the generator from the new values; an invalid change is refused with the
reason and the old generator kept.

step_index after a run-time change: the published index stays a counter of value changes.
Until the first change it is the generator's own index (equal to the offline runner's);
at the first tick after a change it is the last published index + 1 if the value or the
active flag changed (else unchanged), and from there on it follows the new generator's
increments.
"""

from __future__ import annotations

import math
import threading
from typing import Any

from sma_msgs.msg import StrainMeasurement, StrainReference

from sma_controller.control import reference as refmod
from sma_controller.nodes.inputs import LastOutput
from sma_plant.ros.node_util import (
    Diagnostics,
    LoopNode,
    ParameterError,
    ParamSpec,
    loop_specs,
    spin,
    validator,
)

KINDS = ("square", "random", "constant", "csv")


def _strain_check(name: str):
    def check(value: float) -> str | None:
        try:
            refmod.check_strain(name, value)
        except ValueError as exc:
            return str(exc)
        return None
    return check


REFERENCE_SPECS = [
    ParamSpec("kind", "square", "reference generator", choices=KINDS),
    ParamSpec("period", 60.0, "square: period (> 0)", "s", 0.0, 1e7),
    ParamSpec("time_high", 20.0, "square: time at 'high' at the start of each period "
              "(0 < time_high <= period)", "s", 0.0, 1e7),
    ParamSpec("low", 0.01, "square, random: low value (also the rest value before 'delay')",
              "strain fraction, 0..0.2", 0.0, validator=_strain_check("low")),
    ParamSpec("high", 0.03, "square, random: high value (> low)", "strain fraction, 0..0.2",
              0.0, validator=_strain_check("high")),
    ParamSpec("delay", 120.0, "initial delay: reference inactive, controllers give 0 V "
              "(the estimator's parameter conditioning, thesis 8.3.5)", "s", 0.0, 1e7),
    ParamSpec("step_length", 120.0, "random: length of each step (> 0)", "s", 0.0, 1e7),
    ParamSpec("seed", 0, "random: seed of numpy.random.default_rng", "", 0, 2 ** 31 - 1),
    ParamSpec("value", 0.02, "constant: value", "strain fraction, 0..0.2", 0.0,
              validator=_strain_check("value")),
    ParamSpec("csv_path", "", "csv: file of 'time [s], value [strain fraction]' rows"),
    *loop_specs("tick period t_s: tick k is at t = k * t_s"),
]


def generator_from_values(values: dict[str, Any]) -> refmod.Reference:
    """The generator that the parameter values describe (raises ValueError with the
    reason)."""
    kind = values["kind"]
    if kind == "square":
        return refmod.Square(period=values["period"], time_high=values["time_high"],
                             low=values["low"], high=values["high"], delay=values["delay"])
    if kind == "random":
        return refmod.RandomSteps(step_length=values["step_length"], low=values["low"],
                                  high=values["high"], delay=values["delay"],
                                  seed=values["seed"])
    if kind == "constant":
        return refmod.Constant(value=values["value"], delay=values["delay"])
    if kind == "csv":
        path = values["csv_path"]
        if not path:
            raise ValueError("csv_path: needed for kind csv")
        try:
            return refmod.CsvReference(path)
        except OSError as exc:
            raise ValueError(f"csv_path: cannot read {path!r}: {exc}") from None
    raise ValueError(f"kind: {kind!r} is not one of {', '.join(KINDS)}")


class ReferenceNode(LastOutput, LoopNode):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("reference", REFERENCE_SPECS, on_change=self._on_change,
                         validate_all=validator(generator_from_values), **kwargs)
        self._lock = threading.Lock()
        try:
            self.generator = generator_from_values(self.params.values)
        except ValueError as exc:  # validate_all passed, so only a race on the CSV file
            raise ParameterError(str(exc)) from exc
        self._offset = 0  # published step_index - generator step_index
        self._rebuilt = False  # a run-time change waits for its first tick
        self.pub = self.loop_publisher(StrainReference, "reference")
        self.loop_subscription(StrainMeasurement, "strain", self._on_strain)
        self.diag = Diagnostics(self, "strain reference", values=self._diag_values)
        self.get_logger().info(f"reference: {self.generator.to_dict()} t_s={self.dt} s")

    # ---- parameters --------------------------------------------------------------
    def _on_change(self, changed: dict[str, Any]) -> str | None:
        try:
            gen = generator_from_values(changed["__all__"])
        except ValueError as exc:
            return str(exc)
        with self._lock:
            self.generator = gen
            self._rebuilt = True
        self.diag.count("reference_changes")
        self.get_logger().info(f"reference changed: {gen.to_dict()}")
        return None

    # ---- one tick ----------------------------------------------------------------
    def reference_at(self, tick: int) -> tuple[float, int, bool]:
        """(value [fraction], published step_index, active) of tick ``tick``."""
        t = tick * self.dt
        g = self.generator
        value = float(g.value(t))
        index = int(g.step_index(t))
        active = bool(g.active(t))
        if self._rebuilt:
            self._rebuilt = False
            last = self._last_out
            if last is None:
                self._offset = 0
            else:
                same = value == last.strain and active == last.active
                self._offset = int(last.step_index) + (0 if same else 1) - index
        return value, max(index + self._offset, 0), active

    def _on_strain(self, msg: StrainMeasurement) -> None:
        tick = int(msg.tick)
        with self._lock:
            if self._republish(tick):  # the lockstep re-send of the tick answered last
                return
            last = self._last_out
            if last is not None and tick < last.tick:
                self.diag.count("tick_restarts")
                self.diag.warn(f"strain tick went back from {last.tick} to {tick}: new run")
            value, index, active = self.reference_at(tick)
            out = self.output_message(StrainReference)  # every field set below
            out.header = msg.header
            out.tick = tick
            out.strain = value
            out.step_index = index
            out.active = active
            if not math.isfinite(value):  # cannot happen: generators are validated
                self.diag.error("non-finite reference")
            self._publish_output(self.pub, out)

    def _diag_values(self) -> dict[str, Any]:
        last = self._last_out
        out: dict[str, Any] = {"kind": self.generator.kind}
        if last is not None:
            out.update({"tick": last.tick, "reference": last.strain,
                        "step_index": last.step_index, "active": last.active})
        return out


def main(args: list[str] | None = None) -> int:
    return spin(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
