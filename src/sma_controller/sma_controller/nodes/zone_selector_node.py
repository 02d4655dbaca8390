"""zone_selector_node: the control zone selector as a ROS 2 node (thin wrapper of
:class:`sma_controller.control.zones.ZoneSelector`, MODEL.md section 9).

Subscribes ``estimate`` (sma_msgs/EstimatedState), ``strain`` (sma_msgs/StrainMeasurement)
and ``reference`` (sma_msgs/StrainReference); once the three messages of tick k are in
(:class:`~sma_plant.ros.node_util.TickSync`, in both clocks) it publishes ``zone``
(sma_msgs/ControlZone) of tick k, with the strain sample's header. Per tick it makes the
call of the offline loop (:mod:`sma_controller.experiments.loop`), with the same arguments::

    zone = selector.update(est.T1, est.sigma, est.xi, est.xi_s,
                           strain_error(r, y), y,
                           reference_changed=reference_changed(prev_index, index),
                           estimator_zone=est.zone)

y = strain.strain (measured), r = reference.strain, index = reference.step_index,
est.zone = estimate.estimator_zone. The message carries ``zone``, ``transformation_zone``
(the selector's transformation zone, which the estimator uses at tick k+1) and ``held``.
After a gap of lost ticks (real time only) dt = gap * sample_time is passed.

Inputs: a non-finite estimate, strain or reference value is rejected by the selector
itself (the zone is kept, its differences restart at the next good tick), counted
(``rejected_nonfinite_*``) and reported as a warning on /diagnostics; an estimator zone
code outside 0..3 is ignored (the selector's own transformation zone is used) and counted.
A stale estimate (predict-only) is used as it is (it is the best estimate there is) and
counted. A message for the tick already answered (lockstep re-send) makes the node
re-publish that tick's zone; a strain tick below the last one means a new run: the
selector is reset.

Parameters: the ZoneSelector's (``derivative_cutoff_hz``, ``hold_s``, ``xi_tolerance``,
``strain_rate_cutoff_hz``, ``strain_rate_deadband``, ``use_estimator_zone``,
``hold_after_cooling``, ``error_deadband``, ``heat_when_too_long``, ``leave_hold_beyond``,
``hold_after_free_heating``, ``hold_after_free_cooling``; changeable at run time, the
selector's filter states are
kept; the defaults are the ZoneSelector's, i.e. the P6 tuning ``hold_after_cooling:
true``, ``error_deadband: 5e-4`` and issue 15's ``heat_when_too_long: true``, with
``leave_hold_beyond: 0.0``, ``hold_after_free_heating: false`` and
``hold_after_free_cooling: true`` (issue 15's "trim_contract_hold" tuning, the default
since session 10; its "limits" tuning, the default before, has it false; its "recovery"
tuning sets 1e-3 and true, its "trim" tuning 0.0 and true): set the first three to false,
0.0 and false (:data:`sma_controller.control.zones.THESIS_ZONE_SELECTOR`) for the MODEL.md
section 9 table exactly), ``sample_time`` (the selector's dt; ``model.t_s`` is not used) and the
model parameters ``model.*`` (the selector reads A_S, A_F, M_S, M_F, C_A, C_M,
sigma_S_cr, sigma_F_cr; they should equal the estimator's). There is no ``clock``
parameter: the behaviour is the same in both clocks.
"""

from __future__ import annotations

import inspect
import math
from typing import Any

from sma_msgs.msg import ControlZone as ControlZoneMsg
from sma_msgs.msg import EstimatedState, StrainMeasurement, StrainReference

from sma_controller.nodes.inputs import EstimateView, TickInputsNode
from sma_controller.control.zones import ZoneSelector, reference_changed, strain_error
from sma_plant.ros.node_util import (
    Diagnostics,
    LoopNode,
    ParamSpec,
    TickSync,
    loop_specs,
    model_from_values,
    model_param_specs,
    spin,
    validator,
)

# the defaults of the ZoneSelector keyword arguments (written once, in zones.py)
_D = {k: p.default for k, p in inspect.signature(ZoneSelector).parameters.items()
      if p.default is not inspect.Parameter.empty}

# ZoneSelector keyword arguments exposed as parameters (name = the keyword)
SELECTOR_SPECS = [
    ParamSpec("derivative_cutoff_hz", _D["derivative_cutoff_hz"], "cut-off of the low-pass "
              "on the rates of T1 and sigma (thesis 7.5: 50 Hz)", "Hz", 1e-3, 1e6),
    ParamSpec("hold_s", _D["hold_s"], "zone hold after a sign change of the strain rate "
              "(thesis 7.5)", "s", 0.0, 10.0),
    ParamSpec("xi_tolerance", _D["xi_tolerance"], "zones f, g: xi within this of 0 or 1 "
              "(< 0.5)", "fraction", 0.0, 0.49),
    ParamSpec("strain_rate_cutoff_hz", _D["strain_rate_cutoff_hz"], "cut-off of the "
              "low-pass on the measured strain rate (hold trigger)", "Hz", 1e-3, 1e6),
    ParamSpec("strain_rate_deadband", _D["strain_rate_deadband"], "half-width of the "
              "Schmitt trigger on the strain rate sign", "1/s", 0.0, 1.0),
    ParamSpec("use_estimator_zone", _D["use_estimator_zone"], "use the estimator's "
              "transformation zone (else the one computed here from the filtered rates)"),
    ParamSpec("hold_after_cooling", _D["hold_after_cooling"], "extension (P6 tuning): zone "
              "h also after a cooling (b, c) reaches the reference; false: MODEL.md 9 (h "
              "entered from a only)"),
    ParamSpec("error_deadband", _D["error_deadband"], "strain error band treated as zero "
              "(P6 tuning 5e-4 = 5.7 std of the measurement noise; 0: the MODEL.md 9 table "
              "exactly)", "strain fraction", 0.0, 0.01),
    ParamSpec("heat_when_too_long", _D["heat_when_too_long"], "extension (issue 15): a b or "
              "c transformation zone while the wire is too long (e < -error_deadband) gives "
              "zone d (full voltage); false: MODEL.md 9 and the P6 tuning"),
    ParamSpec("leave_hold_beyond", _D["leave_hold_beyond"], "extension (issue 15): zone h "
              "is left when the wire is too long by more than this (e < -it: the hold has "
              "lost the wire); 0: never (the default, MODEL.md 9; recovery tuning 1e-3)",
              "strain fraction",
              0.0, 0.01),
    ParamSpec("hold_after_free_heating", _D["hold_after_free_heating"], "extension (issue "
              "15): zone d goes on while e < 0 and enters h at the reference, as a does; "
              "false (the default, MODEL.md 9): d becomes e inside the error deadband"),
    ParamSpec("hold_after_free_cooling", _D["hold_after_free_cooling"], "extension (issue "
              "15): zone h is also entered from e when the error reaches 0 after an "
              "elongation (as from b or c; the default, trim_contract_hold tuning); false "
              "(MODEL.md 9, limits tuning): never from e"),
]
SELECTOR_KEYS = tuple(s.name for s in SELECTOR_SPECS)

ZONE_SPECS = [*SELECTOR_SPECS, *loop_specs("tick period t_s (the selector's dt)"),
              *model_param_specs()]


def make_selector(values: dict[str, Any]) -> ZoneSelector:
    """The ZoneSelector the parameter values describe (ValueError with the reason)."""
    model = model_from_values(values)
    return ZoneSelector(model, dt=float(values["sample_time"]),
                        **{k: values[k] for k in SELECTOR_KEYS})


class ZoneSelectorNode(TickInputsNode, LoopNode):
    """See the module docstring."""

    RESET_TEXT = "selector reset"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("zone_selector", ZONE_SPECS, on_change=self._on_change,
                         validate_all=validator(make_selector), **kwargs)
        v = self.params.values
        self.selector = make_selector(v)
        self._prev_index: int | None = None
        self.pub = self.loop_publisher(ControlZoneMsg, "zone")
        self._subscribe_inputs((("estimate", EstimatedState), ("strain", StrainMeasurement),
                                ("reference", StrainReference)), TickSync)
        self.diag = Diagnostics(self, "zone selector", values=self._diag_values)
        self.get_logger().info(
            "zone selector: " + ", ".join(f"{k}={v[k]}" for k in SELECTOR_KEYS))

    # ---- parameters --------------------------------------------------------------
    def _on_change(self, changed: dict[str, Any]) -> str | None:
        try:
            fresh = make_selector(changed["__all__"])
        except ValueError as exc:
            return str(exc)
        # configuration only: the running selector keeps its filters, hold and memories
        zs = self.selector
        zs.params = fresh.params
        for key in SELECTOR_KEYS:
            setattr(zs, key, getattr(fresh, key))
        self.diag.count("parameter_changes")
        return None

    # ---- inputs (the rest in TickInputsNode) ------------------------------------
    def _reset_run(self) -> None:
        self.selector.reset()
        self._prev_index = None

    # ---- one tick ----------------------------------------------------------------
    def _on_tick(self, tick: int, msgs: dict[str, Any]) -> None:
        strain_msg: StrainMeasurement = msgs["strain"]
        ref: StrainReference = msgs["reference"]
        est = EstimateView(msgs["estimate"])
        dt = self._tick_dt(tick)
        y = float(strain_msg.strain)
        r = float(ref.strain)
        index = int(ref.step_index)
        changed = reference_changed(self._prev_index, index)
        self._prev_index = index
        zs = self.selector
        zone = zs.update(est.T1, est.sigma, est.xi, est.xi_s, strain_error(r, y), y,
                         reference_changed=changed, estimator_zone=est.zone, dt=dt)
        out = self.output_message(ControlZoneMsg)  # every field set below
        out.header = strain_msg.header
        out.tick = tick
        out.zone = int(zone)
        out.transformation_zone = int(zs.transformation_zone)
        out.held = bool(zs.held)
        self._publish_output(self.pub, out)  # re-published for a duplicate of the tick
        self._check_inputs(tick, est, y, r)  # after the zone, which the controller waits for

    def _check_inputs(self, tick: int, est: EstimateView, y: float, r: float) -> None:
        """Count and report what the selector rejected (it kept the zone)."""
        problems = []
        needed = (est.T1, est.sigma, est.xi, est.xi_s)
        if not all(map(math.isfinite, needed)):
            self.diag.count("rejected_nonfinite_estimate")
            problems.append("estimate")
        if not math.isfinite(y):
            self.diag.count("rejected_nonfinite_strain")
            problems.append("strain")
        if not math.isfinite(r):
            self.diag.count("rejected_nonfinite_reference")
            problems.append("reference")
        if est.zone not in (0, 1, 2, 3):
            self.diag.count("invalid_estimator_zone")
            problems.append(f"estimator zone {est.zone}")
        if est.stale:
            self.diag.count("stale_estimates")
        self._report_fault(tick, f"tick {tick}: rejected non-finite/invalid "
                           f"{', '.join(problems)}; zone kept" if problems else None)

    def _diag_values(self) -> dict[str, Any]:
        zs = self.selector
        out: dict[str, Any] = {"zone": int(zs.zone), "transformation_zone":
                               int(zs.transformation_zone), "held": zs.held,
                               **self._input_counts()}
        if self._last_out is not None:
            out["tick"] = self._last_out.tick
        return out


def main(args: list[str] | None = None) -> int:
    return spin(ZoneSelectorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
