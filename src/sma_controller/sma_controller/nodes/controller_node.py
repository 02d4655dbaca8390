"""controller_node: the fixed and the variable PID as a ROS 2 node (thin wrapper of
:class:`sma_controller.control.pid.SwitchedController`, MODEL.md section 9, thesis 6.2 and 9.1).

Subscribes ``strain`` (sma_msgs/StrainMeasurement), ``estimate`` (sma_msgs/EstimatedState),
``zone`` (sma_msgs/ControlZone) and ``reference`` (sma_msgs/StrainReference); once the four
messages of tick k are in (:class:`~sma_plant.ros.node_util.TickSync`, both clocks) it
publishes ``voltage_cmd`` (sma_msgs/VoltageCommand, tick k, V in [0, V_SAT], never NaN)
and ``controller/status`` (sma_msgs/ControllerStatus), both with the strain sample's
header.

One tick, the decision in this order:

1. strain or reference value non-finite: 0 V, the controller is not stepped (its state is
   kept), counted (``rejected_nonfinite_strain`` / ``_reference``), a warning;
2. variable PID only (the fixed PID uses no estimate): a non-finite estimate (counted
   ``rejected_nonfinite_estimate``), a stale estimate (``EstimatedState.stale``, a
   predict-only step: counted ``stale_estimates``) or a zone code outside 0..8 (counted
   ``invalid_zone``): 0 V, the controller not stepped. 0 V is the safe output of a
   heating actuator; the next good tick continues from the kept state;
3. reference not active (its initial delay): the controller is not stepped and keeps its
   state, exactly as the offline loop (:mod:`sma_controller.experiments.loop`); the
   output is 0 V, or ``excursion.voltage`` on the ticks of the calibration excursion
   (issue 14: one full heating into austenite before the reference starts pins sigma,
   README "Calibrating a wire from a recorded bag"): ``excursion.start <= k * t_s <
   excursion.start + excursion.duration`` with the 1e-9 s tolerance of
   :class:`~sma_controller.experiments.loop.PulseTrain` (which computes it: the offline
   loop's ``ClosedLoop(rest_voltage=PulseTrain(...))``), counted ``excursion_ticks``.
   The reasons of 1 and 2 win over the excursion (0 V), and it never acts while the
   reference is active (an excursion reaching past the delay is cut there);
4. else the call of the offline loop, with the same arguments:
   ``controller.command(k * t_s, r, y, zone, estimate)``, y = strain.strain (measured),
   r = reference.strain, zone = zone.zone, estimate = the EstimatedState seen as
   ``sma_ekf.filter.Estimate`` (:class:`~sma_controller.nodes.inputs.EstimateView`). The
   fixed PID acts on r - y; the variable PID, with the default
   ``variable.error_source: estimate``, on r - estimate.strain (else r - y).
   After a gap of lost ticks (real time only) dt = gap * sample_time is passed.

The output is checked once more (non-finite -> 0 V, outside [0, V_SAT] -> clamped, both
counted; the cores never produce either). ``controller/status`` has the zone (the zone
selector's, for both controllers), reference, the strain the acting controller compared
with it and the error e = r - strain (``SwitchedController.strain_used``: y, or the
estimated strain with ``variable.error_source: estimate``), the gains, integral,
integral term and saturation of the acting controller, the voltage and the power
V^2 / R_el with the estimated R_el (NaN when the estimate has none and V > 0). When the
controller is not stepped (cases 1-3) the status shows the tick's voltage (0 V, or the
excursion's), gains 0 and the kept integral term.

A message for the tick already answered (the lockstep re-send) makes the node re-publish
that tick's voltage_cmd (not the status: one status per tick in the bags). A strain tick
below the last one means a new run: both controllers are reset.

Parameters (all changeable at run time unless read-only; validated, an invalid change is
refused with the reason and the old values kept; gains take effect at the next tick,
bumpless, see :mod:`sma_controller.control.pid`):

* ``controller``: variable | fixed. A switch hands the integral term [V] over to the new
  controller (clamped into its bounds) and clears its derivative and zone memories;
  nothing else is reset (:class:`~sma_controller.control.pid.SwitchedController`);
* fixed PID: ``kp`` [V], ``ki`` [V/s], ``kd`` [V s] (per unit strain error, <= 0),
  ``integral_min``, ``integral_max`` [strain s] (the clamp of the integral of e);
* variable PID: every field of :class:`~sma_controller.control.pid.VariablePidGains` as
  ``variable.<field>`` (e.g. ``variable.a_kp``), validated together;
  ``variable.conditional_integration`` (read-only); the
  :class:`~sma_controller.control.pid.VariablePidOptions` as ``variable.error_source``
  (estimate | measured), ``variable.approach`` (bool), ``variable.approach_tolerance``
  and ``variable.contraction_overshoot`` [strain fraction, 0 <= x < 0.01],
  ``variable.return_across_zones`` (bool), ``variable.measured_guard`` and
  ``variable.measured_clamp`` [strain fraction], ``variable.measured_cutoff_hz`` [Hz],
  ``variable.return_after_free_heating`` (bool; the "trim" tuning's, with
  ``variable.hold_ki_trim`` and the zone selector's ``hold_after_free_heating``),
  ``variable.heat_pending_contraction`` (bool; the "trim_contract" tuning's),
  ``variable.trim_window_guard`` (bool; the "trim_window" tuning's, off by default). The
  defaults are the library's, i.e. the "trim_contract_hold" tuning
  (``sma_controller.experiments.protocols_control``, issue 15, since session 10; the
  "limits" tuning, the defaults before, is the same with ``variable.hold_ki_trim: 0.0``,
  ``variable.return_after_free_heating: false``, ``variable.heat_pending_contraction:
  false`` and the zone selector's ``hold_after_free_cooling: false``; the P6 tuning of
  issue 5 is the limits with ``variable.contraction_overshoot: 8.0e-4``,
  ``variable.return_across_zones: false``, ``variable.measured_guard: 0.0``,
  ``variable.measured_clamp: 0.0``); thesis
  9.1 as implemented before it: ``variable.a_kp: -1000.0``, ``variable.hold_margin:
  2.0``, ``variable.error_source: measured``, ``variable.approach: false``,
  ``variable.contraction_overshoot: 0.0``, ``variable.return_across_zones: false``,
  ``variable.measured_guard: 0.0``, ``variable.measured_clamp: 0.0``
  (``VariablePidGains.thesis()``,
  ``VariablePidOptions.thesis()``; the zone selector's thesis values are in
  ``zone_selector_node``);
* ``excursion.start`` [s] (0..1e6, default 0), ``excursion.duration`` [s] (0..1e6,
  default 0: none) and ``excursion.voltage`` [V] (0..model.V_SAT, default 1.0; 0: none;
  checked against ``model.V_SAT`` when duration > 0): the calibration excursion of
  case 3, in the time of the tick k * t_s (of the run, as the reference's delay).
  Changeable at run time like the reference's ``delay`` (the next tick uses it): an
  operator can end an excursion early (``excursion.duration: 0.0``) on a hot wire; the
  ``voltage_applied`` of the strain samples records what was held, which is what the
  calibration replays. The bring-up's ``--excursion S`` sets them (README);
* ``sample_time`` (the controllers' dt; ``model.t_s`` is not used), ``model.*`` (V_SAT and
  the variable PID's model quantities; they should equal the estimator's).

There is no ``clock`` parameter: the behaviour is the same in both clocks.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from sma_msgs.msg import ControllerStatus, EstimatedState, StrainMeasurement, VoltageCommand
from sma_msgs.msg import ControlZone as ControlZoneMsg
from sma_msgs.msg import StrainReference

from sma_controller.experiments.loop import PulseTrain
from sma_controller.nodes.inputs import EstimateView, TickInputsNode
from sma_controller.control.pid import (
    CONTROLLER_KINDS,
    ERROR_SOURCES,
    FixedPid,
    SwitchedController,
    VariablePid,
    VariablePidGains,
    VariablePidOptions,
)
from sma_controller.control.zones import ControlZone, strain_error
from sma_plant.ros.node_util import (
    Diagnostics,
    LoopNode,
    ParamSpec,
    TickSync,
    has_readers,
    loop_specs,
    model_from_values,
    model_param_specs,
    spin,
    validator,
)

VARIABLE_PREFIX = "variable."
FIXED_KEYS = ("kp", "ki", "kd", "integral_min", "integral_max")

# unit and description of every VariablePidGains field (pid.VariablePidGains docstring)
_GAIN_DOC: dict[str, tuple[str, str]] = {
    "a_kp": ("V", "zone a: Kp (per unit strain error, <= 0)"),
    "a_ki_high_h": ("V/s", "zone a: Ki at h >= h_high"),
    "a_ki_low_h": ("V/s", "zone a: Ki at h <= h_low"),
    "a_kd": ("V s", "zone a: Kd"),
    "h_low": ("W/(m^2 K)", "zone a: h of a_ki_low_h"),
    "h_high": ("W/(m^2 K)", "zone a: h of a_ki_high_h"),
    "t2_cold": ("degC", "zone a: T2 of t2_factor_cold"),
    "t2_hot": ("degC", "zone a: T2 of t2_factor_hot"),
    "t2_factor_cold": ("-", "zone a: gain factor at T2 <= t2_cold"),
    "t2_factor_hot": ("-", "zone a: gain factor at T2 >= t2_hot"),
    "bc_kp": ("V", "zones b, c: Kp"),
    "bc_ki": ("V/s", "zones b, c: Ki"),
    "bc_kd": ("V s", "zones b, c: Kd"),
    "d_kp": ("V", "zone d: Kp (P only, full voltage)"),
    "e_kp": ("V", "zone e: Kp"),
    "e_ki": ("V/s", "zone e: Ki"),
    "e_kd": ("V s", "zone e: Kd"),
    "f_kp": ("V", "zone f: Kp"),
    "f_ki": ("V/s", "zone f: Ki"),
    "g_kp": ("V", "zone g: Kp on the strain beyond eps_max"),
    "eps_max": ("strain fraction", "zone g: strain limit eps_MAX (0 < eps_max < 0.2)"),
    "hold_kt": ("W/K", "zone h: proportional gain on T1"),
    "hold_margin": ("degC", "zone h: margin above the martensite start on cooling"),
    "hold_cooling_margin": ("degC", "zone h: margin above the entry T1 after a cooling"),
    "hold_ke": ("degC", "zone h: target shift per unit strain error beyond the deadband"),
    "hold_deadband": ("strain fraction", "zone h: strain error dead zone half-width (the "
                      "wire too long)"),
    "hold_short_deadband": ("strain fraction", "zone h: dead zone half-width when the wire "
                            "is too short (e > 0)"),
    "hold_ki_short": ("degC/s", "zone h: the target falls at this rate per unit strain "
                      "error beyond hold_short_deadband (the wire too short; at most "
                      "hold_kc_max)"),
    "hold_kc": ("degC", "zone h: target shift per unit strain of creep beyond "
                "hold_kc_deadband"),
    "hold_kc_deadband": ("strain fraction", "zone h: dead zone half-width of the creep"),
    "hold_kc_max": ("degC", "zone h: bound of the creep target shift and of the too-short "
                    "integral's"),
    "hold_kc_delay": ("s", "zone h: time after the start of a hold from which its creep "
                      "is measured"),
    "hold_ki_trim": ("degC/s", "zone h: measured trim, the target moves at this rate per "
                     "unit of the bias-corrected (measured) strain error beyond its dead "
                     "zone (issue 15; 3000, the default; 0: off, limits tuning)"),
    "hold_trim_deadband": ("strain fraction", "zone h: measured trim dead zone half-width "
                           "once the move has reached r"),
    "hold_trim_reach": ("strain fraction", "zone h: measured trim dead zone half-width "
                        "until the move has reached r (<= hold_trim_deadband)"),
    "hold_trim_max": ("degC", "zone h: bound of the measured trim's target rise"),
    "hold_trim_max_cool": ("degC", "zone h: bound of the measured trim's target fall"),
    "hold_trim_cutoff_hz": ("Hz", "zone h: the measured trim reads the estimated error plus "
                            "the low-pass at this cut-off of measured - estimated error"),
    "integral_min": ("V", "lower clamp of the integral term"),
    "integral_max": ("V", "upper clamp of the integral term"),
    "t_max": ("degC", "T_MAX: the estimated T1 must not exceed it"),
    "t_max_band": ("degC", "voltage ceiling falls from V_SAT to 0 over this band below "
                   "T_MAX"),
}
_GAIN_FIELDS = frozenset(VariablePidGains._GAINS)

# unit, description, range and choices of every VariablePidOptions field (its docstring)
_OPTION_DOC: dict[str, tuple[str, str, float | None, float | None, tuple[str, ...] | None]] = {
    "error_source": ("", "the strain compared with the reference: estimate (the "
                     "estimator's, P6 tuning) or measured (thesis 6.2)", None, None,
                     ERROR_SOURCES),
    "approach": ("", "zone h first finishes the move that led there, at the ceiling or "
                 "0 V, to within approach_tolerance (P6 tuning; false: thesis 9.1)", None,
                 None, None),
    "approach_tolerance": ("strain fraction", "error at which an approach of zone h is "
                           "complete (< 0.01)", 0.0, 0.01, None),
    "contraction_overshoot": ("strain fraction", "with approach: a contraction aims at "
                              "r - this, then elongates back to r on the martensite "
                              "branch (issue 15: 6e-4; P6 tuning 8e-4; 0: none; < 0.01)",
                              0.0, 0.01, None),
    "return_across_zones": ("", "with approach: the elongation that finishes a move stops "
                            "at r also while the zone selector is in b or c, then holds "
                            "(issue 15; false: P6 tuning and thesis 9.1)", None, None, None),
    "measured_guard": ("strain fraction", "with approach: the approach phases also end on "
                       "the measured error, shifted by this margin (issue 15: 1.5e-4; 0: "
                       "off, P6 tuning and thesis 9.1; < 0.01)", 0.0, 0.01, None),
    "measured_clamp": ("strain fraction", "the error acted on is kept within this of the "
                       "measured error (issue 15: 4e-4; 0: off, P6 tuning and thesis 9.1; "
                       "< 0.01)", 0.0, 0.01, None),
    "measured_cutoff_hz": ("Hz", "the measured guard and clamp read the estimated error "
                                 "plus the low-pass at this cut-off of measured - estimated "
                                 "(issue 15: 2)", 1e-3, 1e6, None),
    "return_after_free_heating": ("", "with approach: a hold entered from d starts with the "
                                  "return at 0 V, not the contraction overshoot at the "
                                  "ceiling (issue 15; default true; limits tuning: false)",
                                  None, None, None),
    "heat_pending_contraction": ("", "a contraction not yet at r is heated at the ceiling "
                                 "in zones b, c, e and h (issue 15; default true; "
                                 "limits tuning: false)", None, None, None),
    "trim_window_guard": ("", "the measured trim does not cool the estimate into its own "
                          "martensite window: no target fall below T_cool(estimated "
                          "sigma), no approach at 0 V on by the trim's error below it "
                          "(issue 15; default false; trim_window tuning: true)", None, None,
                          None),
}
OPTION_KEYS = tuple(f.name for f in fields(VariablePidOptions))
assert set(OPTION_KEYS) == set(_OPTION_DOC), "every VariablePidOptions field is a parameter"


def _variable_specs() -> list[ParamSpec]:
    defaults = VariablePidGains()
    specs = []
    for f in fields(VariablePidGains):
        unit, text = _GAIN_DOC.get(f.name, ("", f.name))
        high = 0.0 if f.name in _GAIN_FIELDS else None
        low = 0.0 if f.name not in _GAIN_FIELDS and f.name not in (
            "t2_cold", "t2_hot", "integral_min", "integral_max") else None
        specs.append(ParamSpec(VARIABLE_PREFIX + f.name, float(getattr(defaults, f.name)),
                               "variable PID " + text, unit, low, high))
    specs.append(ParamSpec(VARIABLE_PREFIX + "conditional_integration", True,
                           "variable PID: anti-windup by conditional integration at the "
                           "ceiling", read_only=True))
    opts = VariablePidOptions()
    for name, (unit, text, low, high, choices) in _OPTION_DOC.items():
        specs.append(ParamSpec(VARIABLE_PREFIX + name, getattr(opts, name),
                               "variable PID option: " + text, unit, low, high, choices))
    return specs


EXCURSION_PREFIX = "excursion."
EXCURSION_SPECS = [
    ParamSpec(EXCURSION_PREFIX + "start", 0.0, "calibration excursion: its start, in the "
              "time of the tick k t_s; acts only while the reference is not active", "s",
              0.0, 1e6),
    ParamSpec(EXCURSION_PREFIX + "duration", 0.0, "calibration excursion: its length "
              "(0: none)", "s", 0.0, 1e6),
    ParamSpec(EXCURSION_PREFIX + "voltage", 1.0, "calibration excursion: the open-loop "
              "voltage, at most model.V_SAT (0: none)", "V", 0.0, 10.0),
]


CONTROLLER_SPECS = [
    ParamSpec("controller", "variable", "acting controller: variable (zone-scheduled PID, "
              "thesis 9.1) or fixed (reference PID, thesis 6.2)", choices=CONTROLLER_KINDS),
    ParamSpec("kp", -200.0, "fixed PID: Kp (per unit strain error, <= 0)", "V", None, 0.0),
    ParamSpec("ki", -20.0, "fixed PID: Ki (<= 0)", "V/s", None, 0.0),
    ParamSpec("kd", 0.0, "fixed PID: Kd (<= 0)", "V s", None, 0.0),
    ParamSpec("integral_min", -0.08, "fixed PID: lower clamp of the integral of e",
              "strain s"),
    ParamSpec("integral_max", 0.0, "fixed PID: upper clamp of the integral of e",
              "strain s"),
    *_variable_specs(),
    *EXCURSION_SPECS,
    *loop_specs("tick period t_s (the controllers' dt)"),
] + model_param_specs()

_ZONES = frozenset(int(z) for z in ControlZone)


def fixed_gains(values: dict[str, Any]) -> dict[str, float]:
    return {k: float(values[k]) for k in FIXED_KEYS}


def variable_gains(values: dict[str, Any]) -> VariablePidGains:
    """VariablePidGains from the ``variable.*`` values (ValueError with the reason)."""
    return VariablePidGains(**{f.name: float(values[VARIABLE_PREFIX + f.name])
                               for f in fields(VariablePidGains)})


def variable_options(values: dict[str, Any]) -> VariablePidOptions:
    """VariablePidOptions from the ``variable.*`` values (ValueError with the reason)."""
    return VariablePidOptions(**{k: values[VARIABLE_PREFIX + k] for k in OPTION_KEYS})


def make_excursion(values: dict[str, Any]) -> PulseTrain | None:
    """The calibration excursion the ``excursion.*`` values describe: excursion.voltage
    [V] over [start, start + duration) [s] (PulseTrain), None when there is none (duration
    or voltage 0); ValueError with the reason (a voltage above model.V_SAT)."""
    start = float(values[EXCURSION_PREFIX + "start"])
    duration = float(values[EXCURSION_PREFIX + "duration"])
    voltage = float(values[EXCURSION_PREFIX + "voltage"])
    for name, x in (("start", start), ("duration", duration), ("voltage", voltage)):
        if not math.isfinite(x) or x < 0.0:
            raise ValueError(f"{EXCURSION_PREFIX}{name}: must be finite and >= 0, got {x!r}")
    if duration == 0.0 or voltage == 0.0:
        return None
    v_sat = float(model_from_values(values).V_SAT)
    if voltage > v_sat:
        raise ValueError(f"{EXCURSION_PREFIX}voltage: {voltage:g} V is above model.V_SAT "
                         f"({v_sat:g} V)")
    return PulseTrain([(start, start + duration)], voltage)


def _make_node_objects(values: dict[str, Any]) -> tuple[SwitchedController,
                                                         PulseTrain | None]:
    return make_controller(values), make_excursion(values)


def make_controller(values: dict[str, Any]) -> SwitchedController:
    """The SwitchedController the parameter values describe (ValueError with the reason)."""
    model = model_from_values(values)
    dt = float(values["sample_time"])
    fixed = FixedPid(v_sat=model.V_SAT, dt=dt, **fixed_gains(values))
    variable = VariablePid(model, variable_gains(values), dt=dt, conditional_integration=bool(
        values[VARIABLE_PREFIX + "conditional_integration"]),
        options=variable_options(values))
    return SwitchedController(model, values["controller"], fixed, variable)


class ControllerNode(TickInputsNode, LoopNode):
    """See the module docstring."""

    RESET_TEXT = "controllers reset"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("controller", CONTROLLER_SPECS, on_change=self._on_change,
                         validate_all=validator(_make_node_objects), **kwargs)
        self.controller = make_controller(self.params.values)
        self.excursion = make_excursion(self.params.values)
        self._last_status: ControllerStatus | None = None
        self._status_args: tuple | None = None  # the last tick's inputs of _status
        self.pub_cmd = self.loop_publisher(VoltageCommand, "voltage_cmd")
        self.pub_status = self.loop_publisher(ControllerStatus, "controller/status")
        self._subscribe_inputs((("strain", StrainMeasurement), ("estimate", EstimatedState),
                                ("zone", ControlZoneMsg), ("reference", StrainReference)),
                               TickSync)
        self.diag = Diagnostics(self, "controller", values=self._diag_values)
        self.get_logger().info(f"controller: {self.controller.kind}, V_SAT="
                               f"{self.controller.params.V_SAT} V, t_s={self.dt} s, "
                               f"excursion: {self._excursion_text()}")

    # ---- parameters --------------------------------------------------------------
    def _on_change(self, changed: dict[str, Any]) -> str | None:
        new = changed["__all__"]
        keys = set(changed) - {"__all__"}
        ctrl = self.controller
        try:  # validated by make_controller already: these cannot fail
            if any(k.startswith("model.") for k in keys):
                ctrl.set_model(model_from_values(new))
            if keys & set(FIXED_KEYS):
                ctrl.fixed.set_gains(**fixed_gains(new))
            if any(k.startswith(VARIABLE_PREFIX) for k in keys):
                ctrl.variable.set_gains(variable_gains(new))
                options = variable_options(new)
                if options != ctrl.variable.options:
                    ctrl.variable.set_options(options)
            if any(k.startswith(EXCURSION_PREFIX) for k in keys):
                self.excursion = make_excursion(new)
                self.get_logger().info(f"excursion: {self._excursion_text()}")
        except ValueError as exc:
            return str(exc)
        if "controller" in keys and ctrl.select(new["controller"]):
            self.get_logger().info(f"controller switched to {ctrl.kind}")
            self.diag.count("controller_switches")
        self.diag.count("parameter_changes")
        return None

    # ---- inputs (the rest in TickInputsNode) ------------------------------------
    def _reset_run(self) -> None:
        self.controller.reset()

    # ---- one tick ----------------------------------------------------------------
    def _on_tick(self, tick: int, msgs: dict[str, Any]) -> None:
        strain_msg: StrainMeasurement = msgs["strain"]
        ref: StrainReference = msgs["reference"]
        zone = int(msgs["zone"].zone)
        est = EstimateView(msgs["estimate"])
        dt = self._tick_dt(tick)
        y = float(strain_msg.strain)
        r = float(ref.strain)
        ctrl = self.controller
        problem = self._problem(est, y, r, zone)
        stepped = False
        if problem is not None:
            voltage = 0.0
        elif not ref.active:
            # the offline loop does not call the controller either (its rest_voltage)
            voltage = self._rest_voltage(tick)
        else:
            voltage = ctrl.command(tick * self.dt, r, y, zone, est, dt)
            stepped = True
        voltage = self._sanitize(voltage)

        cmd = self.output_message(VoltageCommand)  # every field set below
        cmd.header = strain_msg.header
        cmd.tick = tick
        cmd.voltage = voltage
        self._publish_output(self.pub_cmd, cmd)  # re-published for a duplicate of the tick
        # after the command, which the plant waits for
        self._report_fault(tick, None if problem is None else f"tick {tick}: {problem}: 0 V")
        # the tick's status, built when it is wanted (published, or on /diagnostics):
        # nobody reads controller/status without a bag, and nothing is written then
        self._last_status = None
        self._status_args = (strain_msg, tick, zone, r, y, est, voltage, stepped)
        if has_readers(self.pub_status):
            self.pub_status.publish(self._current_status())

    def _current_status(self) -> ControllerStatus | None:
        """The ControllerStatus of the last tick (None before the first), built once."""
        if self._last_status is None and self._status_args is not None:
            self._last_status = self._status(*self._status_args)
        return self._last_status

    def _rest_voltage(self, tick: int) -> float:
        """The voltage of a tick while the reference is not active: the excursion's on
        its ticks (counted), else 0 V."""
        exc = self.excursion
        if exc is None:
            return 0.0
        voltage = exc(tick * self.dt)
        if voltage != 0.0:  # PulseTrain: its level (> 0) inside, 0 V outside
            self.diag.count("excursion_ticks")
        return voltage

    def _excursion_text(self) -> str:
        exc = self.excursion
        if exc is None:
            return "none"
        (a, b), = exc.pulses
        return f"{exc.level:g} V over [{a:g}, {b:g}) s while the reference is inactive"

    def _problem(self, est: EstimateView, y: float, r: float, zone: int) -> str | None:
        """Why this tick gets 0 V without stepping the controller (None: no reason)."""
        if not math.isfinite(y):
            self.diag.count("rejected_nonfinite_strain")
            return "non-finite strain"
        if not math.isfinite(r):
            self.diag.count("rejected_nonfinite_reference")
            return "non-finite reference"
        if self.controller.kind == "variable":
            if not est.finite():
                self.diag.count("rejected_nonfinite_estimate")
                return "non-finite estimate (" + ", ".join(est.bad_fields()) + ")"
            if est.stale:
                self.diag.count("stale_estimates")
                return "stale estimate"
            if zone not in _ZONES:
                self.diag.count("invalid_zone")
                return f"invalid zone code {zone}"
        return None

    def _sanitize(self, voltage: float) -> float:
        v_sat = float(self.controller.params.V_SAT)
        if not math.isfinite(voltage):
            self.diag.count("nonfinite_output")
            self.diag.error("controller gave a non-finite voltage: 0 V")
            return 0.0
        if voltage < 0.0 or voltage > v_sat:
            self.diag.count("clamped_output")
            return min(max(voltage, 0.0), v_sat)
        return voltage

    def _status(self, strain_msg: StrainMeasurement, tick: int, zone: int, r: float, y: float,
                est: EstimateView, voltage: float, stepped: bool) -> ControllerStatus:
        s = self.controller.status()
        m = self.output_message(ControllerStatus)  # every field set below
        m.header = strain_msg.header
        m.tick = tick
        m.controller = self.controller.kind
        m.zone = zone if 0 <= zone <= 255 else 0
        m.reference = r
        used = self.controller.strain_used(y, est)
        m.strain = used
        m.error = strain_error(r, used)
        if stepped:
            m.kp, m.ki, m.kd = float(s.kp), float(s.ki), float(s.kd)
            m.integral = float(s.integral)
            m.saturated = bool(s.saturated)
        else:  # no control law acted: no gains (PidStatus convention: integral 0 at ki 0)
            m.kp = m.ki = m.kd = 0.0
            m.integral = 0.0
            m.saturated = False
        m.integral_term = float(self.controller.active.integral_term)
        m.voltage = voltage
        r_el = est.r_el
        if voltage == 0.0:
            m.power = 0.0
        elif math.isfinite(r_el) and r_el > 0.0:
            m.power = voltage * voltage / r_el
        else:
            m.power = math.nan
        return m

    def _diag_values(self) -> dict[str, Any]:
        out: dict[str, Any] = {"controller": self.controller.kind,
                               "excursion": self._excursion_text(), **self._input_counts()}
        s = self._current_status()
        if s is not None:
            out.update({"tick": s.tick, "zone": s.zone, "voltage [V]": s.voltage,
                        "error": s.error, "integral_term [V]": s.integral_term})
        return out


def main(args: list[str] | None = None) -> int:
    return spin(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
