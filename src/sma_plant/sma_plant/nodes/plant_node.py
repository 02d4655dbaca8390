"""plant_node: the simulated SMA actuator as a ROS 2 node (thin wrapper of sma_plant.model).

Publishes ``strain`` (sma_msgs/StrainMeasurement, measured) and ``plant/state``
(sma_msgs/ActuatorState, ground truth) once per tick, subscribes ``voltage_cmd``
(sma_msgs/VoltageCommand), publishes /diagnostics. Two clocks (GRAPH.md):

* ``clock: realtime``: a 200 Hz loop on absolute deadlines (:class:`DeadlineTicker`) applies
  the latest command; a command older than ``watchdog_timeout`` is replaced by 0 V.
* ``clock: lockstep``: the node publishes /clock (tick k at k * t_s) and advances to tick
  k+1 only once the command answering tick k has arrived; strain(k) is re-sent every
  ``lockstep_resend_s`` until then (late joiners, discovery). Deterministic: the same
  numbers as the offline runner. ``lockstep_clock_every`` N > 1 (an explicit choice; the
  default 1 publishes /clock at every tick, GRAPH.md) publishes /clock at the ticks
  k = 0, N, 2N, ... only: the nodes' ROS time then advances in steps of N * t_s, and the
  four /clock deliveries of the other ticks are saved (issue 16). The loop's results
  stay bitwise the same (no node's lockstep output reads its ROS time: every message
  carries the plant's tick and stamp); what changes is the ROS time the nodes see
  between two /clock samples (the stamps of their /diagnostics, a ROS-time timer).

A command outside [0, V_SAT] is clamped, a non-finite one replaced by 0 V; both are counted
and reported on /diagnostics.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Any

from rosgraph_msgs.msg import Clock
from sma_msgs.msg import ActuatorState as ActuatorStateMsg
from sma_msgs.msg import StrainMeasurement, VoltageCommand

from sma_plant.model import NOISE_CUTOFF_HZ, NOISE_VARIANCE, Actuator, ActuatorState
from sma_plant.model.self_sensing import CURRENT_NOISE_STD, VOLTAGE_NOISE_STD, ResistanceSensor
from sma_plant.ros.node_util import (
    EXECUTOR_SPEC,
    QOS_DEPTH_SPEC,
    DeadlineTicker,
    Diagnostics,
    LoopNode,
    ParamSpec,
    clock_qos,
    clock_spec,
    memory_from_values,
    memory_param_spec,
    model_from_values,
    model_param_specs,
    sanitize_voltage,
    sample_time_spec,
    spin,
    tick_stamp,
    timing_line,
    validator,
)


def _profile_check(name: str):
    def check(values: list[float]) -> str | None:
        if len(values) % 2:
            return (f"{name}: needs time/value pairs [t0, v0, t1, v1, ...], "
                    f"got {len(values)} numbers")
        times = values[0::2]
        if any(b <= a for a, b in zip(times, times[1:])):
            return f"{name}: times must increase strictly"
        if any(t < 0 for t in times):
            return f"{name}: times must be >= 0 s"
        if name == "h_profile" and any(v <= 0 for v in values[1::2]):
            return "h_profile: h values must be > 0 W/(m^2 K)"
        return None
    return check


def profile_value(profile: list[float], t: float, default: float) -> float:
    """Zero-order hold of a [t0, v0, t1, v1, ...] profile at time t [s] (default before t0)."""
    value = default
    for i in range(0, len(profile), 2):
        if profile[i] <= t + 1e-12:
            value = profile[i + 1]
        else:
            break
    return value


PLANT_SPECS = [
    clock_spec("realtime: 200 Hz wall loop; lockstep: publish /clock and wait for each "
               "command"),
    sample_time_spec(),
    ParamSpec("sigma", 200.0, "dead load (stress on the wire)", "MPa", 0.0, 1000.0),
    ParamSpec("h", 15.0, "convection coefficient", "W/(m^2 K)", 0.1, 1000.0),
    ParamSpec("load_profile", [], "load steps [t0, sigma0, t1, sigma1, ...] "
              "(time in s, MPa; empty = constant 'sigma')", "s, MPa"),
    ParamSpec("h_profile", [], "convection steps [t0, h0, t1, h1, ...] (s, W/(m^2 K); "
              "empty = constant 'h')", "s, W/(m^2 K)"),
    ParamSpec("coated", True, "silicone coating present (false: naked wire)", read_only=True),
    ParamSpec("t_inf", 25.0, "ambient temperature", "degC", -50.0, 100.0),
    ParamSpec("noise_variance", NOISE_VARIANCE, "variance of the white strain noise before "
              "the 10 Hz low-pass (0 disables)", "strain^2", 0.0, 1e-4, read_only=True),
    ParamSpec("noise_cutoff_hz", NOISE_CUTOFF_HZ, "cut-off of the noise low-pass", "Hz", 0.1,
              1000.0, read_only=True),
    ParamSpec("noise_seed", 1, "seed of the strain noise (-1: random)", "", -1, 2 ** 31 - 1,
              read_only=True),
    ParamSpec("resistance_voltage_std", VOLTAGE_NOISE_STD, "self-sensing: std of the "
              "simulated voltage measurement (sma_plant.model.self_sensing)", "V", 0.0, 1.0,
              read_only=True),
    ParamSpec("resistance_current_std", CURRENT_NOISE_STD, "self-sensing: std of the "
              "simulated current measurement", "A", 0.0, 1.0, read_only=True),
    ParamSpec("resistance_seed", 2, "seed of the voltage/current noise (-1: random)", "",
              -1, 2 ** 31 - 1, read_only=True),
    ParamSpec("publish_resistance", False, "self-sensing: publish a measured resistance "
              "and its variance in 'strain' (false: NaN, the thesis's strain-only set-up, "
              "which the offline runner reproduces bitwise)", read_only=True),
    ParamSpec("internal_dt", 0.005, "largest internal integration step", "s", 1e-5, 0.1,
              read_only=True),
    ParamSpec("watchdog_timeout", 0.035, "realtime: 0 V when no command arrived for this long",
              "s", 0.005, 10.0),
    ParamSpec("lockstep_resend_s", 0.5, "lockstep: re-send strain(k) after this wall time "
              "without its command", "s", 0.01, 60.0),
    ParamSpec("lockstep_clock_every", 1, "lockstep: publish /clock every this many ticks "
              "(1: every tick, the default; N > 1: the nodes' ROS time in steps of N t_s, "
              "the loop's results unchanged)", "ticks", 1, 1000, read_only=True),
    ParamSpec("duration", 0.0, "stop after this simulated time (0: run until stopped)",
              "s", 0.0, 1e7),
    ParamSpec("start_after_subscribers", 0, "hold the first tick until 'strain' has this "
              "many matched subscriptions and 'voltage_cmd' a publisher (0: start at once)",
              "", 0, 1000, read_only=True),
    ParamSpec("start_after_state_subscribers", 0, "and until 'plant/state' has this many "
              "(e.g. 1 for a bag recorder)", "", 0, 1000, read_only=True),
    ParamSpec("publish_state", True, "publish the ground truth on plant/state"),
    ParamSpec("frame_id", "sma_wire", "frame_id of the headers"),
    QOS_DEPTH_SPEC,
    EXECUTOR_SPEC,
]
# list parameters need their own validators (ParamSpec is frozen: rebuild)
PLANT_SPECS = [
    ParamSpec(s.name, s.default, s.description, s.unit, s.low, s.high, s.choices, s.read_only,
              _profile_check(s.name)) if s.name in ("load_profile", "h_profile") else s
    for s in PLANT_SPECS
] + model_param_specs() + [memory_param_spec()]


class PlantNode(LoopNode):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant", PLANT_SPECS, on_change=self._on_change,
                         validate_all=validator(model_from_values), **kwargs)
        v = self.params.values
        model = model_from_values(v)
        seed = int(v["noise_seed"])
        self.actuator = Actuator(
            model, sigma=float(v["sigma"]), h=float(v["h"]), coated=bool(v["coated"]),
            t_inf=float(v["t_inf"]), noise=v["noise_variance"] > 0.0,
            noise_seed=None if seed < 0 else seed, noise_variance=float(v["noise_variance"]),
            noise_cutoff_hz=float(v["noise_cutoff_hz"]), internal_dt=float(v["internal_dt"]),
            memory=memory_from_values(v))
        rseed = int(v["resistance_seed"])
        self.resistance_sensor = ResistanceSensor(
            float(v["resistance_voltage_std"]), float(v["resistance_current_std"]),
            seed=None if rseed < 0 else rseed, enabled=bool(v["publish_resistance"]))
        self._resistance_sample: tuple[int, tuple[float, float]] = (-1, (math.nan, math.nan))
        self.lockstep = v["clock"] == "lockstep"
        self._clock_every = int(v["lockstep_clock_every"])
        self._lock = threading.Lock()
        self.pub_strain = self.loop_publisher(StrainMeasurement, "strain")
        self.pub_state = self.loop_publisher(ActuatorStateMsg, "plant/state")
        self.sub_cmd = self.loop_subscription(VoltageCommand, "voltage_cmd", self._on_command)
        self.pub_clock = (self.local_publisher(self.create_publisher(Clock, "/clock",
                                                                     clock_qos()))
                          if self.lockstep else None)
        # command state
        self._cmd_voltage = 0.0
        self._cmd_tick = -1
        self._cmd_wall = None  # monotonic time of the last valid command
        self.watchdog_trips = 0
        self._watchdog_active = False
        # latency bookkeeping (realtime): publish wall time per tick -> latency on arrival
        self._published: dict[int, int] = {}
        self.latencies_s: deque[float] = deque(maxlen=200_000)
        self.missed_commands = 0
        self.diag = Diagnostics(self, "simulated plant", "sma_plant/sim", values=self._diag_values)
        self._constant_inputs: dict[str, Any] | None = None  # values applied, no profile
        self._apply_inputs(0.0)
        self._last_state = self.actuator.state
        self.ticker = None
        self.started = False
        from rclpy.clock import Clock as RclClock
        from rclpy.clock import ClockType

        self._steady = RclClock(clock_type=ClockType.STEADY_TIME)
        if v["start_after_subscribers"] > 0 or v["start_after_state_subscribers"] > 0:
            # wait until the graph is matched (no lost first ticks, no missed commands)
            self.get_logger().info(
                f"plant: waiting for {v['start_after_subscribers']} subscriptions of strain "
                "and a publisher of voltage_cmd")
            self._start_timer = self.create_timer(0.005, self._start_when_matched,
                                                  clock=self._steady)
        else:
            self._begin()
        self.get_logger().info(
            f"plant: clock={v['clock']} t_s={self.dt} s sigma={v['sigma']} MPa h={v['h']} "
            f"W/(m^2 K) coated={v['coated']} memory={v['model.memory']}")

    def _start_when_matched(self) -> None:
        n = int(self.params["start_after_subscribers"])
        n_state = int(self.params["start_after_state_subscribers"])
        if (self.pub_strain.get_subscription_count() >= n
                and self.pub_state.get_subscription_count() >= n_state
                and (n == 0 or self.sub_cmd.get_publisher_count() >= 1)):
            self._start_timer.cancel()
            self.destroy_timer(self._start_timer)
            self._begin()

    def _begin(self) -> None:
        """First tick: lockstep publishes tick 0 and waits for its command; real time
        starts the 200 Hz loop."""
        if self.started:
            return
        self.started = True
        if self.lockstep:
            with self._lock:
                self._publish(self._last_state)
                self._last_send = time.monotonic()
            self._resend_timer = self.create_timer(0.01, self._lockstep_resend,
                                                   clock=self._steady)
        else:
            self.ticker = DeadlineTicker(self.dt, self._realtime_tick, name="plant_tick")
            self.ticker.start()
        self.get_logger().info("plant: first tick")

    # ---- parameters --------------------------------------------------------------
    def _on_change(self, changed: dict[str, Any]) -> str | None:
        new = changed["__all__"]
        if any(k.startswith("model.") for k in changed if k != "__all__"):
            with self._lock:
                self.actuator.params = model_from_values(new)
        if "t_inf" in changed:
            with self._lock:
                self.actuator.t_inf = float(new["t_inf"])
        return None

    def _apply_inputs(self, t: float) -> None:
        """Load and h for the step starting at time t (profiles or constant parameters;
        constant ones are set again only after a parameter change)."""
        v = self.params.values
        if v is self._constant_inputs:
            return
        self._constant_inputs = None if v["load_profile"] or v["h_profile"] else v
        sigma = profile_value(v["load_profile"], t, float(v["sigma"]))
        h = profile_value(v["h_profile"], t, float(v["h"]))
        self.actuator.sigma = sigma
        self.actuator.h = h

    # ---- commands ----------------------------------------------------------------
    def _sanitize(self, voltage: float) -> float:
        return sanitize_voltage(voltage, self.actuator.params.V_SAT, self.diag, self.diag.warn)

    def _on_command(self, msg: VoltageCommand) -> None:
        voltage = self._sanitize(float(msg.voltage))
        tick = int(msg.tick)
        now = time.monotonic_ns()
        if self.lockstep:
            with self._lock:
                if tick != self._last_state.tick:
                    if tick < self._last_state.tick:
                        self.diag.count("stale_commands")
                    return
                self._step_and_publish(voltage)
            return
        with self._lock:
            if tick < self._cmd_tick:
                self.diag.count("out_of_order_commands")
                return
            self._cmd_voltage = voltage
            self._cmd_tick = tick
            self._cmd_wall = now
            sent = self._published.pop(tick, None)
        if sent is not None:
            self.latencies_s.append((now - sent) * 1e-9)

    # ---- lockstep -----------------------------------------------------------------
    def _step_and_publish(self, voltage: float) -> None:
        if self.shutdown_requested:
            return
        self._apply_inputs(self.actuator.t)
        state = self.actuator.step(voltage, self.dt)
        self._last_state = state
        self._publish(state)
        self._last_send = time.monotonic()
        self._check_duration(state)

    def _lockstep_resend(self) -> None:
        with self._lock:
            if self.shutdown_requested:
                return
            if time.monotonic() - self._last_send >= self.params["lockstep_resend_s"]:
                self.diag.count("lockstep_resends")
                self._publish(self._last_state)
                self._last_send = time.monotonic()

    # ---- realtime -----------------------------------------------------------------
    def _realtime_tick(self, k: int) -> None:
        now = time.monotonic_ns()
        with self._lock:
            prev_tick = self._last_state.tick
            if k > 0 and self._cmd_tick < prev_tick:
                self.missed_commands += 1
            age = None if self._cmd_wall is None else (now - self._cmd_wall) * 1e-9
            if age is None or age > self.params["watchdog_timeout"]:
                voltage = 0.0
                if age is not None and not self._watchdog_active:
                    self.watchdog_trips += 1
                    self.diag.error(f"watchdog: no command for {age * 1e3:.0f} ms, 0 V applied")
                self._watchdog_active = age is not None
            else:
                voltage = self._cmd_voltage
                if self._watchdog_active:
                    self._watchdog_active = False
                    self.diag.ok("commands resumed")
            self._apply_inputs(self.actuator.t)
            state = self.actuator.step(voltage, self.dt)
            self._last_state = state
            self._published[state.tick] = time.monotonic_ns()
            if len(self._published) > 400:
                for old in sorted(self._published)[:-200]:
                    del self._published[old]
        self._publish(state)
        self._check_duration(state)

    # ---- output -------------------------------------------------------------------
    def _stamp(self, tick: int):
        if self.lockstep:
            return tick_stamp(tick, self.dt)
        return self.get_clock().now().to_msg()

    def _publish(self, s: ActuatorState) -> None:
        stamp = self._stamp(s.tick)
        frame = self.params["frame_id"]
        m = self.output_message(StrainMeasurement)  # every field set below
        m.header.stamp = stamp
        m.header.frame_id = frame
        m.tick = s.tick
        m.strain = s.strain_measured
        m.voltage_applied = s.voltage
        m.current = s.voltage / s.r_el if s.voltage > 0.0 else 0.0
        # self-sensing: R_el of tick k with the voltage held over [k-1, k), with the
        # noise model of sma_plant.model.self_sensing (NaN, NaN below its smallest current)
        # (one draw per tick: a re-sent sample carries the same measurement)
        if self._resistance_sample[0] != s.tick:
            self._resistance_sample = (s.tick, self.resistance_sensor.measure(s.voltage,
                                                                              s.r_el))
        m.resistance, m.resistance_variance = self._resistance_sample[1]
        self.pub_strain.publish(m)
        # /clock after strain: the tick's chain (estimator, zone selector, controller)
        # starts before the four /clock samples are written (no node's lockstep logic
        # reads the ROS time; measured: 1.3-1.5x the lockstep speed of separate processes)
        if self.pub_clock is not None and s.tick % self._clock_every == 0:
            c = self.output_message(Clock)
            c.clock = stamp
            self.pub_clock.publish(c)
        # nobody to read the ground truth (no recorder): not built nor serialised
        if self.params["publish_state"] and self.pub_state.get_subscription_count() > 0:
            g = self.output_message(ActuatorStateMsg)  # every field set below
            g.header.stamp = stamp
            g.header.frame_id = frame
            g.tick = s.tick
            g.t1, g.t2 = s.T1, s.T2
            g.xi_s, g.xi_t, g.xi = s.xi_s, s.xi_t, s.xi
            g.strain, g.strain_measured = s.strain, s.strain_measured
            g.r_el, g.sigma, g.h = s.r_el, s.sigma, s.h
            g.voltage, g.power = s.voltage, s.power
            g.zone = int(s.zone)
            self.pub_state.publish(g)

    def _check_duration(self, s: ActuatorState) -> None:
        duration = self.params["duration"]
        if duration > 0.0 and s.t >= duration - 1e-9:
            self.get_logger().info(f"plant: duration {duration} s reached at tick {s.tick}")
            self.shutdown_requested = True
            if self.ticker is not None:
                self.ticker.stop(timeout=0.0)

    def _diag_values(self) -> dict[str, Any]:
        s = self._last_state
        out: dict[str, Any] = {"tick": s.tick, "t [s]": s.t, "voltage [V]": s.voltage,
                               "strain": s.strain_measured, "T1 [degC]": s.T1,
                               "watchdog_trips": self.watchdog_trips}
        if self.ticker is not None:
            out["rate [Hz]"] = self.ticker.rate_hz()
            out["late_ticks"] = self.ticker.late
            out["missed_commands"] = self.missed_commands
            if self.ticker.error is not None:
                out["tick_error"] = repr(self.ticker.error)
        return out

    def timing_report(self) -> dict[str, float]:
        """Real-time figures: rate, late ticks, missed commands, latency p50/p99/max [s]."""
        lat = sorted(self.latencies_s)

        def pct(q: float) -> float:
            return lat[min(len(lat) - 1, int(q * len(lat)))] if lat else math.nan

        rep = {"ticks": float(self._last_state.tick),
               "missed_commands": float(self.missed_commands),
               "watchdog_trips": float(self.watchdog_trips),
               "latency_p50_s": pct(0.5), "latency_p99_s": pct(0.99),
               "latency_max_s": lat[-1] if lat else math.nan}
        if self.ticker is not None:
            rep["rate_hz"] = self.ticker.rate_hz()
            rep["late_ticks"] = float(self.ticker.late)
        return rep

    def close(self) -> None:
        """Stop the loop and leave the wire unpowered (the last state is republished
        with 0 V in real time by the driver; the simulation just stops)."""
        if self.ticker is not None:
            self.ticker.stop()
        # the last samples must reach every reliable reader before the process exits
        from rclpy.duration import Duration

        for pub in (self.pub_strain, self.pub_state):
            try:
                pub.wait_for_all_acked(Duration(seconds=1.0))
            except Exception:  # context already shut down (SIGINT): nothing to wait for
                pass
        if self.ticker is not None:
            if self.ticker.error is not None:
                self.get_logger().error(f"tick loop failed: {self.ticker.error!r}")
                self.exit_code = 1
        rep = self.timing_report()
        if not self.lockstep and rep["ticks"] > 0:
            self.get_logger().info(timing_line(rep))


def main(args: list[str] | None = None) -> int:
    return spin(PlantNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
