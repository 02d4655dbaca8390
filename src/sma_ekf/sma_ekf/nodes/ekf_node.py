"""ekf_node: the state and parameter estimator as a ROS 2 node (thin wrapper of
sma_ekf.filter.StateEstimator).

Issue 14: the filter is :class:`sma_ekf.filter.adaptive.AdaptiveEstimator`: with
``use_resistance`` (default) a sample's ``resistance`` / ``resistance_variance`` is fused as
a second measurement when it is finite (strain only otherwise: with a strain-only source
the numbers are bitwise those of StateEstimator); ``adapt`` adds parameter corrections
(reported in ``estimate`` and /diagnostics); a per-channel windowed NIS test WARNs on
/diagnostics when the innovations stay inconsistent for ``mismatch_hold``.

Subscribes ``strain`` (sma_msgs/StrainMeasurement), ``zone`` (sma_msgs/ControlZone) and,
with ``voltage_source: command``, ``voltage_cmd``; publishes ``estimate``
(sma_msgs/EstimatedState: the nine quantities and their 9x9 covariance) at the strain rate
and /diagnostics (NIS consistency, stale input, rejected samples, divergence).

Tick k (GRAPH.md): ``estimate(k) = estimator.step(voltage(k-1), strain(k), zone(k-1))``
exactly as the offline runner (sma_controller.experiments.loop.ClosedLoop): voltage(k-1) is the
voltage
the plant held over [k-1, k) (``StrainMeasurement.voltage_applied``) or, with
``voltage_source: command``, the latest ``voltage_cmd``; zone(k-1) is the zone selector's
transformation zone of tick k-1 (0 at k = 0) with ``use_zone: true``; by default
(``use_zone: false``, as the offline runner) the estimator picks its own zone. With
``use_zone: true`` in lockstep, strain(k) waits for zone(k-1) (DDS does not order topics);
in real time the latest zone is used. When strain stops for longer than ``strain_timeout`` the
filter coasts (prediction only, ``stale`` estimates, one per missed tick); when samples
return, the missed ticks are predicted first, so the filter's time stays the plant's.
"""

from __future__ import annotations

import copy
import math
import time
from collections import deque
from typing import Any

from rclpy.clock import Clock, ClockType
from sma_msgs.msg import ControlZone, EstimatedState, StrainMeasurement, VoltageCommand
from sma_plant.model import NOISE_CUTOFF_HZ, NOISE_VARIANCE
from sma_plant.ros.node_util import (
    EXECUTOR_SPEC,
    QOS_DEPTH_SPEC,
    Diagnostics,
    LoopNode,
    ParamSpec,
    TickSync,
    clock_spec,
    memory_from_values,
    memory_param_spec,
    model_from_values,
    model_param_specs,
    sample_time_spec,
    spin,
    validator,
)

from sma_ekf.filter.adaptive import ADAPTABLE, AdaptiveEstimator
from sma_ekf.filter import (DEFAULT_UNDERWEIGHTING, DEFAULT_UNDERWEIGHTING_RATIO,
                            INTERNAL_STATE, EstimatorDivergence, StateEstimator)

#: the parameter corrections (sma_ekf.filter.adaptive.ADAPTABLE order): adapt name,
#: EstimatedState field (its std: + "_std"; AdaptiveEstimate: name + "_correction[_std]"),
#: unit on /diagnostics
CORRECTIONS = (("eps_L", "eps_l_correction", "strain"), ("rho", "rho_correction", "1"),
               ("dT", "dt_correction", "degC"), ("dT_A", "dt_a_correction", "degC"),
               ("dT_M", "dt_m_correction", "degC"), ("T_inf", "t_inf_correction", "degC"),
               ("c2", "c2_correction", "1"), ("P_in", "p_in_correction", "1"))

#: CORRECTIONS as attribute names: (estimate's correction, its std, message field, its std)
_CORRECTION_ATTRS = tuple((f"{a}_correction", f"{a}_correction_std", field, f"{field}_std")
                          for a, field, _unit in CORRECTIONS)

# chi-square(1) quantiles: a scalar NIS lies in [0.000982, 5.024] with probability 95 %
NIS_LOW = 0.000982
NIS_HIGH = 5.024


def _cov_check(name: str):
    n_full = len(INTERNAL_STATE)

    def check(values: list[float]) -> str | None:
        ok = {0, n_full - 1, n_full, (n_full - 1) ** 2, n_full ** 2}
        if len(values) not in ok:
            return (f"{name}: give {n_full} (diagonal) or {n_full ** 2} (full) values in the "
                    f"order {', '.join(INTERNAL_STATE)} (without the noise state: "
                    f"{n_full - 1} or {(n_full - 1) ** 2}); got {len(values)}")
        if len(values) in (n_full - 1, n_full) and any(v < 0 for v in values):
            return f"{name}: variances must be >= 0"
        return None
    return check


EKF_SPECS = [
    clock_spec("realtime: latest zone; lockstep: wait for zone(k-1)"),
    sample_time_spec(),
    ParamSpec("sigma0", 200.0, "initial estimate of the load", "MPa", 0.0, 1000.0,
              read_only=True),
    ParamSpec("h0", 15.0, "initial estimate of the convection coefficient", "W/(m^2 K)",
              0.5, 1000.0, read_only=True),
    ParamSpec("t_inf", 25.0, "ambient temperature (initial T1, T2)", "degC", -50.0, 100.0,
              read_only=True),
    ParamSpec("conditioning_delay", 120.0, "time at 0 V before actuation so that sigma "
              "converges (thesis 8.3.5); reported on /diagnostics, the reference generator "
              "enforces it", "s", 0.0, 1e5),
    ParamSpec("q", [], "process noise per step, order T1, T2, xi_s, xi_t, sigma, h, noise "
              "(diagonal or full); empty = tuned defaults", "MODEL.md 1 units squared",
              read_only=True, validator=_cov_check("q")),
    ParamSpec("p0", [], "initial covariance, same order and forms as q; empty = defaults",
              "MODEL.md 1 units squared", read_only=True, validator=_cov_check("p0")),
    ParamSpec("r", 0.0, "white measurement noise variance (0 = default)", "strain^2",
              0.0, 1.0, read_only=True),
    ParamSpec("noise_variance", NOISE_VARIANCE, "variance of the white strain noise before "
              "the low-pass (MODEL.md 7)", "strain^2", 0.0, 1e-4, read_only=True),
    ParamSpec("noise_cutoff_hz", NOISE_CUTOFF_HZ, "cut-off of the noise low-pass (0: treat "
              "the noise as white)", "Hz", 0.0, 1000.0, read_only=True),
    ParamSpec("discretisation", "heun", "prediction scheme", choices=("heun", "euler"),
              read_only=True),
    ParamSpec("underweighting", DEFAULT_UNDERWEIGHTING, "beta of the measurement "
              "underweighting: the gain uses R + beta S_x where the state's "
              "part S_x of the innovation variance exceeds underweighting_ratio times the "
              "noise's (sma_ekf.filter.StateEstimator); 0 = the plain EKF update", "1",
              0.0, 100.0, read_only=True),
    ParamSpec("underweighting_ratio", DEFAULT_UNDERWEIGHTING_RATIO, "S_x / S_n above "
              "which the underweighting applies", "1", 0.0, 1e6, read_only=True),
    ParamSpec("use_zone", False, "predict with the zone selector's transformation zone of "
              "tick k-1 (thesis 7.1); false: the estimator decides the zone of [k-1, k) "
              "itself with voltage(k-1), the default of sma_controller.experiments.loop (see "
              "ESTIMATOR_ZONE_FROM_SELECTOR there for why)", read_only=True),
    ParamSpec("voltage_source", "applied", "voltage(k-1): applied (from the strain sample) "
              "or command (latest voltage_cmd)", choices=("applied", "command"),
              read_only=True),
    ParamSpec("strain_timeout", 0.05, "realtime: coast (predict only) when no strain "
              "arrived for this long", "s", 0.006, 60.0),
    ParamSpec("strain_max_abs", 0.2, "strain samples beyond this magnitude are rejected",
              "strain", 0.001, 1.0),
    ParamSpec("nis_window", 2000, "window of the NIS consistency figure", "ticks", 10,
              1_000_000),
    ParamSpec("use_resistance", True, "fuse StrainMeasurement.resistance (self-sensing) "
              "as a second measurement whenever a sample carries it (strain only when "
              "NaN)", read_only=True),
    ParamSpec("r_resistance_model", 1e-8, "model variance added to each resistance "
              "sample's own", "ohm^2", 0.0, 1.0, read_only=True),
    ParamSpec("adapt", [""], "parameter corrections estimated as random-walk states: "
              "eps_L (recoverable strain), rho (common resistivity scale), dT (common "
              "offset of A_S, A_F, M_S, M_F) or dT_A and dT_M (A_S, A_F / M_S, M_F "
              "separately), T_inf (ambient offset, experimental); empty = none "
              "(sma_ekf.filter.adaptive)", read_only=True,
              validator=lambda v: (
                  f"adapt: names among {list(ADAPTABLE)}, got {list(v)}"
                  if not set(v) <= set(ADAPTABLE) | {""} else
                  f"adapt: dT or dT_A / dT_M, not both, got {list(v)}"
                  if "dT" in v and ("dT_A" in v or "dT_M" in v) else None)),
    ParamSpec("mismatch_window", 200, "window of the per-channel NIS mismatch test",
              "samples", 10, 100_000, read_only=True),
    ParamSpec("mismatch_hold", 10.0, "WARN when a channel's windowed NIS stays outside "
              "its 95 % bounds for this long", "s", 0.01, 1e5, read_only=True),
    QOS_DEPTH_SPEC,
    EXECUTOR_SPEC,
] + model_param_specs() + [memory_param_spec()]


class EkfNode(LoopNode):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("ekf", EKF_SPECS, validate_all=validator(self._make_estimator),
                         **kwargs)
        v = self.params.values
        self.estimator = self._make_estimator(v)
        self.lockstep = v["clock"] == "lockstep"
        self.use_zone = bool(v["use_zone"])
        self.pub = self.loop_publisher(EstimatedState, "estimate")
        self.loop_subscription(StrainMeasurement, "strain", self._on_strain)
        self.loop_subscription(ControlZone, "zone", self._on_zone)
        self._cmd_voltage = 0.0
        if v["voltage_source"] == "command":
            self.loop_subscription(VoltageCommand, "voltage_cmd", self._on_command)
        self._zone_latest = 0  # realtime: the latest transformation zone
        self._zones: dict[int, int] = {}  # lockstep: transformation zone per tick
        self._sync = TickSync(("strain", "zone"), self._on_tick)
        self.last_tick = -1  # tick of the last processed strain sample
        self.filter_tick = -1  # tick the filter state belongs to (coasting advances it)
        self._last_msg: EstimatedState | None = None
        self._last_wall = None
        self._nis: deque[bool] = deque(maxlen=int(v["nis_window"]))
        self.divergences = 0
        self._mismatch: tuple = ()
        self.stale = False
        self._pre_coast: tuple[StateEstimator, int] | None = None
        self.diag = Diagnostics(self, "state estimator", "sma_ekf", values=self._diag_values)
        if not self.lockstep:
            self._watch = self.create_timer(self.dt, self._check_timeout,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"ekf: clock={v['clock']} sigma0={v['sigma0']} MPa h0={v['h0']} W/(m^2 K) "
            f"discretisation={v['discretisation']} memory={v['model.memory']}")

    # ---- set-up --------------------------------------------------------------------
    @staticmethod
    def _make_estimator(v: dict[str, Any]) -> StateEstimator:
        cutoff = float(v["noise_cutoff_hz"])
        dt = float(v["sample_time"])
        return AdaptiveEstimator(
            model_from_values(v), use_resistance=bool(v["use_resistance"]),
            adapt=tuple(a for a in v["adapt"] if a),
            r_resistance_model=float(v["r_resistance_model"]),
            nis_window=int(v["mismatch_window"]),
            nis_hold=max(1, int(round(float(v["mismatch_hold"]) / dt))),
            sigma0=float(v["sigma0"]), h0=float(v["h0"]),
            t_inf=float(v["t_inf"]), dt=float(v["sample_time"]),
            q=list(v["q"]) or None, r=float(v["r"]) or None, p0=list(v["p0"]) or None,
            noise_variance=float(v["noise_variance"]),
            noise_cutoff_hz=cutoff if cutoff > 0.0 else None,
            discretisation=str(v["discretisation"]), memory=memory_from_values(v),
            underweighting=float(v["underweighting"]),
            underweighting_ratio=float(v["underweighting_ratio"]))

    # ---- inputs -----------------------------------------------------------------------
    def _on_command(self, msg: VoltageCommand) -> None:
        v = float(msg.voltage)
        if not math.isfinite(v):
            self.diag.count("rejected_nonfinite_commands")
            return
        self._cmd_voltage = v

    def _on_zone(self, msg: ControlZone) -> None:
        z = int(msg.transformation_zone)
        if z not in (0, 1, 2, 3):
            self.diag.count("rejected_zones")
            return
        if not self.lockstep:
            self._zone_latest = z
            return
        # zone(k-1) completes strain(k)
        self._sync.put("zone", int(msg.tick) + 1, z)

    def _on_strain(self, msg: StrainMeasurement) -> None:
        tick = int(msg.tick)
        y = float(msg.strain)
        if not math.isfinite(y) or abs(y) > self.params["strain_max_abs"]:
            self.diag.count("rejected_strain")
            self.diag.warn(f"strain sample {y!r} at tick {tick} rejected")
            return
        if tick <= self.last_tick:
            if tick == self.last_tick and self._last_msg is not None:
                self.pub.publish(self._last_msg)  # lockstep re-send: answer again
            else:
                self.diag.count("old_strain_samples")
            return
        if self.lockstep:
            if tick == 0 or not self.use_zone:
                self._sync.put("zone", tick, 0)
            self._sync.put("strain", tick, msg)
        else:
            self._process(msg, self._zone_latest)

    def _on_tick(self, tick: int, msgs: dict[str, Any]) -> None:
        self._process(msgs["strain"], msgs["zone"])

    # ---- the filter -------------------------------------------------------------------
    def _voltage(self, msg: StrainMeasurement) -> float:
        if self.params["voltage_source"] == "command":
            return self._cmd_voltage
        v = float(msg.voltage_applied)
        return v if math.isfinite(v) else 0.0

    def _process(self, msg: StrainMeasurement, zone: int) -> None:
        tick = int(msg.tick)
        z = zone if self.use_zone else None
        V = self._voltage(msg)
        if self._pre_coast is not None:
            # a real sample after coasting: restart from the last real sample and predict
            # the ticks in between, so the coasted predictions are replaced by the truth
            self.estimator, self.filter_tick = self._pre_coast
            self._pre_coast = None
        try:
            # ticks missed without coasting (dropped samples): predict them first
            if self.filter_tick >= 0:
                for _ in range(tick - self.filter_tick - 1):
                    self.estimator.predict_only(V, z)
            est = self.estimator.step(V, float(msg.strain), z,
                                      resistance=float(msg.resistance),
                                      resistance_variance=float(msg.resistance_variance))
        except EstimatorDivergence as exc:
            self.divergences += 1
            self.diag.count("divergences")
            self.diag.error(f"estimator diverged at tick {tick}: {exc}; estimate kept")
            self.last_tick = self.filter_tick = tick
            return
        self.last_tick = self.filter_tick = tick
        self._publish(est, tick, msg.header.stamp)  # first: the tick's chain waits for it
        if self.stale:
            self.stale = False
            self.diag.ok("strain samples resumed")
        self._last_wall = time.monotonic()
        self._nis.append(NIS_LOW <= est.nis <= NIS_HIGH)
        if math.isfinite(est.nis_resistance):
            self.diag.count("resistance_samples")
        self._check_mismatch(est)

    def _check_mismatch(self, est) -> None:
        """WARN on /diagnostics while a channel's windowed NIS test is in alarm
        (sma_ekf.filter.adaptive.NisMonitor), back to OK when it clears."""
        mism = tuple(est.mismatch)
        if mism == self._mismatch:
            return
        if mism:
            self.diag.count("mismatch_alarms")
            self.diag.warn("model mismatch: " + "; ".join(self.estimator.mismatch_reasons()))
        elif self._mismatch:
            self.diag.ok("innovations consistent again")
        self._mismatch = mism

    def _check_timeout(self) -> None:
        """Real time: coast while strain is missing (one prediction per missed tick)."""
        if self._last_wall is None or self.filter_tick < 0:
            return
        gap = time.monotonic() - self._last_wall
        if gap < self.params["strain_timeout"]:
            return
        due = self.last_tick + int(gap / self.dt)
        if not self.stale:
            self.stale = True
            # keep the filter as it was at the last real sample: if the samples were only
            # late (e.g. this process stalled), they are replayed from here, so coasting
            # never leaves the filter ahead of the plant
            self._pre_coast = (copy.deepcopy(self.estimator), self.filter_tick)
            self.diag.count("strain_timeouts")
            self.diag.warn(f"no strain for {gap * 1e3:.0f} ms: coasting (prediction only)")
        while self.filter_tick < due:
            try:
                est = self.estimator.predict_only(self._cmd_voltage if
                                                  self.params["voltage_source"] == "command"
                                                  else 0.0,
                                                  self._zone_latest if self.use_zone else None)
            except EstimatorDivergence:
                self.diag.count("divergences")
                return
            self.filter_tick += 1
            self._publish(est, self.filter_tick, self.get_clock().now().to_msg())

    # ---- output -------------------------------------------------------------------
    def _publish(self, est, tick: int, stamp) -> None:
        m = self.output_message(EstimatedState)  # every field set below
        m.header.stamp = stamp
        m.header.frame_id = "sma_wire"
        m.tick = tick
        m.t1, m.t2 = est.T1, est.T2
        m.xi_s, m.xi_t, m.xi = est.xi_s, est.xi_t, est.xi
        m.strain, m.r_el, m.sigma, m.h = est.strain, est.r_el, est.sigma, est.h
        m.covariance = est.covariance.ravel().copy()  # float64[81]: the same values
        m.estimator_zone = int(est.zone)
        m.innovation = float(est.innovation)
        m.nis = float(est.nis)
        m.stale = bool(est.stale)
        m.nis_resistance = float(est.nis_resistance)
        for corr, std, field, field_std in _CORRECTION_ATTRS:  # each and its std (NaN: off)
            setattr(m, field, float(getattr(est, corr)))
            setattr(m, field_std, float(getattr(est, std)))
        m.mismatch = (1 if "strain" in est.mismatch else 0) | (
            2 if "resistance" in est.mismatch else 0)
        self._last_msg = m
        self.pub.publish(m)

    def nis_inside_95(self) -> float:
        """Share of the NIS window inside the 95 % chi-square(1) bounds."""
        return sum(self._nis) / len(self._nis) if self._nis else math.nan

    def _diag_values(self) -> dict[str, Any]:
        e = self.estimator.estimate
        t = max(self.last_tick, 0) * self.dt
        delay = self.params["conditioning_delay"]
        d = {"tick": self.last_tick, "sigma [MPa]": e.sigma, "h [W/(m^2 K)]": e.h,
             "T1 [degC]": e.T1, "nis_inside_95": self.nis_inside_95(),
             "stale": self.stale, "divergences": self.divergences,
             "conditioning": t < delay, "sync_dropped": self._sync.dropped}
        for a, _field, unit in CORRECTIONS:
            d[f"{a} correction [{unit}]"] = getattr(e, f"{a}_correction")
            d[f"{a} correction std [{unit}]"] = getattr(e, f"{a}_correction_std")
        d.update({"strain NIS window mean": self.estimator.monitors["strain"].mean,
                  "resistance NIS window mean": self.estimator.monitors["resistance"].mean,
                  "mismatch": ",".join(e.mismatch) or "none"})
        return d


def main(args: list[str] | None = None) -> int:
    return spin(EkfNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
