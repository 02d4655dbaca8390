"""Shared ROS 2 plumbing of the SMA nodes (the only sma_plant module besides nodes that
imports rclpy; the science modules never do).

* :class:`ParamSpec` / :class:`ParameterSet`: parameters declared with descriptors, units and
  ranges, loaded from YAML by the usual ``--ros-args --params-file``, validated at start and
  at run time; an invalid value is refused with a reason and the old value kept.
* :func:`control_qos`: the QoS of the 200 Hz loop (reliable, keep-last, volatile), overridable
  per topic through the standard ``qos_overrides.<topic>.<publisher|subscription>.*``
  parameters.
* :class:`Diagnostics`: a /diagnostics publisher with counters.
* :class:`TickSync`: collects the messages of one tick from several topics.
* :class:`DeadlineTicker`: a real-time 200 Hz loop on absolute deadlines, with statistics.
* :func:`spin`: runs a node with the EventsExecutor (or the single-threaded one) and shuts
  down cleanly on SIGINT / SIGTERM; :func:`spin_until`: the executor's own loop until a
  condition holds.
* :class:`LoopNode`: the common start of every loop node (namespace, parameters, dt, loop
  QoS, publishers and subscriptions with overridable QoS); the parameters they all have
  (:func:`loop_specs`, :func:`sample_time_spec`, :func:`clock_spec`,
  :data:`QOS_DEPTH_SPEC`, :data:`EXECUTOR_SPEC`) and :func:`validator`, the
  ``validate_all`` that builds the node's core object from the values.
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions, QoSPolicyKind

from sma_plant.ros import fast_cdr, intra_process

# -------------------------------------------------------------------------------------
# QoS


def control_qos(depth: int = 10) -> QoSProfile:
    """QoS of the control loop topics: RELIABLE (lockstep must not lose a sample),
    KEEP_LAST(depth) (a late reader gets the freshest samples, bounded memory), VOLATILE
    (old ticks are useless to a late joiner). Users override it per topic with
    ``qos_overrides./sma/strain.publisher.reliability: best_effort`` and so on."""
    return QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        durability=DurabilityPolicy.VOLATILE,
    )


def qos_overrides() -> QoSOverridingOptions:
    """Allow the reliability, history, depth and durability of a topic to be overridden by
    parameters (read once at start, as in rclcpp)."""
    return QoSOverridingOptions(
        policy_kinds=(QoSPolicyKind.RELIABILITY, QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                      QoSPolicyKind.DURABILITY))


def clock_qos() -> QoSProfile:
    """QoS of /clock as rosgraph expects it (best effort is the ROS default for /clock, but a
    lost clock sample in lockstep would stall nobody: clocks are monotone)."""
    return QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                      history=HistoryPolicy.KEEP_LAST, depth=1)


def tick_stamp(tick: int, dt: float):
    """The header stamp of lockstep tick ``tick`` [tick count] of period ``dt`` [s]: the
    tick time k dt as builtin_interfaces/Time (nanoseconds rounded)."""
    sec, nanosec = divmod(int(round(tick * dt * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


# -------------------------------------------------------------------------------------
# Parameters

_TYPES = {
    float: Parameter.Type.DOUBLE,
    int: Parameter.Type.INTEGER,
    bool: Parameter.Type.BOOL,
    str: Parameter.Type.STRING,
}


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default, description and unit, optional range or choices.

    ``default`` fixes the type (float, int, bool, str, or a list of float/str). Ranges are
    declared in the descriptor (so tools show them) and also enforced by this module.
    A ``validator`` returns ``None`` or the reason a value is refused.
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    validator: Callable[[Any], str | None] | None = None

    def descriptor(self) -> ParameterDescriptor:
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += " (one of: " + ", ".join(self.choices) + ")"
        d = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        if isinstance(self.default, bool):
            return d
        if isinstance(self.default, float) and (self.low is not None or self.high is not None):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(self.low if self.low is not None else -math.inf),
                to_value=float(self.high if self.high is not None else math.inf), step=0.0)]
        elif isinstance(self.default, int) and (self.low is not None or self.high is not None):
            d.integer_range = [IntegerRange(
                from_value=int(self.low if self.low is not None else -(2 ** 62)),
                to_value=int(self.high if self.high is not None else 2 ** 62), step=1)]
        return d

    def check(self, value: Any) -> str | None:
        """The reason ``value`` is refused, or None."""
        want = type(self.default)
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(self.default, list):
            if not isinstance(value, (list, tuple)):
                return f"{self.name}: expected a list, got {value!r}"
            values = list(value)
            if not self.default or isinstance(self.default[0], float):
                if any(not isinstance(v, (int, float)) or not math.isfinite(v) for v in values):
                    return f"{self.name}: every element must be a finite number"
        elif not isinstance(value, want) or (want is int and isinstance(value, bool)):
            return f"{self.name}: expected {want.__name__}, got {value!r}"
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name}: must be finite, got {value}"
        if self.low is not None and isinstance(value, (int, float)) and value < self.low:
            return f"{self.name}: {value} is below the minimum {self.low} {self.unit}".rstrip()
        if self.high is not None and isinstance(value, (int, float)) and value > self.high:
            return f"{self.name}: {value} is above the maximum {self.high} {self.unit}".rstrip()
        if self.choices is not None and value not in self.choices:
            return f"{self.name}: {value!r} is not one of {', '.join(self.choices)}"
        if self.validator is not None:
            return self.validator(value)
        return None


class ParameterError(ValueError):
    """A parameter given at start is invalid (the node refuses to start)."""


class ParameterSet:
    """Declares ``specs`` on ``node`` and keeps a validated dict of their values.

    At start, values given by a params file or ``-p`` are checked: an invalid one raises
    :class:`ParameterError` with the reason (the node does not start with it). At run time
    ``ros2 param set`` goes through :meth:`_on_set`: each value is checked, then
    ``on_change(new_values) -> reason | None`` may refuse the whole change (e.g. a model
    parameter set that fails cross-field validation); a refused change keeps the old
    values. ``values`` is replaced atomically after a successful change.
    """

    def __init__(self, node: Node, specs: Sequence[ParamSpec],
                 on_change: Callable[[dict[str, Any]], str | None] | None = None,
                 validate_all: Callable[[dict[str, Any]], str | None] | None = None) -> None:
        self._node = node
        self._specs = {s.name: s for s in specs}
        self._on_change = on_change
        self._validate_all = validate_all
        values: dict[str, Any] = {}
        _widen_integer_overrides(node, specs)
        for s in specs:
            try:
                initial = Parameter.Type.DOUBLE_ARRAY if s.default == [] else s.default
                param = node.declare_parameter(s.name, initial, s.descriptor())
            except Exception as exc:  # rclpy refuses out-of-range / wrong-type overrides
                raise ParameterError(f"{s.name}: {exc}") from exc
            value = _plain(param.value)
            if value is None and s.default == []:
                value = []
            reason = s.check(value)
            if reason:
                raise ParameterError(reason)
            values[s.name] = _coerce(s, value)
        if validate_all is not None:
            reason = validate_all(values)
            if reason:
                raise ParameterError(reason)
        self.values = values
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        new = dict(self.values)
        changed: dict[str, Any] = {}
        for prm in params:
            spec = self._specs.get(prm.name)
            if spec is None:
                continue  # not ours (qos_overrides, use_sim_time, ...)
            if spec.read_only:
                return SetParametersResult(successful=False, reason=f"{prm.name} is read-only")
            value = _plain(prm.value)
            if value is None and spec.default == []:
                value = []
            reason = spec.check(value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            new[prm.name] = changed[prm.name] = _coerce(spec, value)
        if not changed:
            return SetParametersResult(successful=True)
        if self._validate_all is not None:
            reason = self._validate_all(new)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if self._on_change is not None:
            reason = self._on_change(changed | {"__all__": new})
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        self.values = new
        return SetParametersResult(successful=True)


def _widen_integer_overrides(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Start-up overrides given as integers for floating-point parameters (``-p h:=35``
    on the command line, ``h: 35`` in a params file) become doubles, as a user means them;
    rclpy would refuse them with a type error. (``ros2 param set`` at run time still needs
    ``35.0``: rclpy checks the declared type before any callback.)"""
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return
    for s in specs:
        prm = overrides.get(s.name)
        if prm is None:
            continue
        if isinstance(s.default, float) and prm.type_ == Parameter.Type.INTEGER:
            overrides[s.name] = Parameter(s.name, Parameter.Type.DOUBLE, float(prm.value))
        elif (isinstance(s.default, list) and (not s.default or isinstance(s.default[0], float))
              and prm.type_ == Parameter.Type.INTEGER_ARRAY):
            overrides[s.name] = Parameter(s.name, Parameter.Type.DOUBLE_ARRAY,
                                          [float(v) for v in prm.value])


def _plain(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (tuple, list)):
        return list(value)
    return value


def _coerce(spec: ParamSpec, value: Any) -> Any:
    if isinstance(spec.default, float) and isinstance(value, int):
        return float(value)
    if isinstance(spec.default, list) and (not spec.default or isinstance(spec.default[0], float)):
        return [float(v) for v in value]
    return value


def model_param_specs(prefix: str = "model.") -> list[ParamSpec]:
    """One ROS parameter per field of :class:`sma_plant.model.Parameters`
    (``model.A_S`` ...), defaults from thesis Table 4, plus ``model.parameter_set``."""
    from sma_plant.model import Parameters

    units = {
        "M_F": "degC", "M_S": "degC", "A_S": "degC", "A_F": "degC", "eps_L": "fraction",
        "D_A": "MPa", "D_M": "MPa", "sigma_S_cr": "MPa", "sigma_F_cr": "MPa",
        "C_A": "MPa/degC", "C_M": "MPa/degC", "Theta": "MPa/degC", "chi": "fraction",
        "density_niti": "kg/m^3", "rho_A": "ohm m", "rho_M": "ohm m", "c1": "J/(kg K)",
        "L_h": "J/kg", "nu": "-", "density_si": "kg/m^3", "c2": "J/(kg K)",
        "k_si": "W/(m K)", "L0": "m", "d_wire": "m", "t_coat": "m", "T_inf": "degC",
        "V_SAT": "V", "t_s": "s", "sigma_nominal": "MPa", "h_nominal": "W/(m^2 K)",
        "h_min": "W/(m^2 K)", "h_max": "W/(m^2 K)",
    }
    base = Parameters.thesis().to_dict()
    specs = [ParamSpec(f"{prefix}parameter_set", "thesis",
                       "named base set the model.* values override", choices=("thesis", "dsc"))]
    for name, default in base.items():
        specs.append(ParamSpec(f"{prefix}{name}", float(default),
                               f"model parameter {name} (MODEL.md section 2)", units.get(name, "")))
    return specs


def memory_param_spec(prefix: str = "model.") -> ParamSpec:
    """``model.memory``: the transformation memory rule of MODEL.md 6 (issue 12), one of
    :data:`sma_plant.model.MEMORY_RULES`; the same name on the plant and the estimator."""
    from sma_plant.model import DEFAULT_MEMORY, MEMORY_RULES

    return ParamSpec(f"{prefix}memory", DEFAULT_MEMORY,
                     "transformation memory (MODEL.md 6): return_point (resume a law's "
                     "anchor, forward only; default), zone_entry (the thesis: renew every "
                     "anchor at every zone change) or return_point_crossing (return_point "
                     "with a law entered across its window's start anchored at the start)",
                     choices=MEMORY_RULES, read_only=True)


def memory_from_values(values: dict[str, Any], prefix: str = "model.") -> str:
    """The memory rule of a ParameterSet's values (the default when absent)."""
    from sma_plant.model import DEFAULT_MEMORY, check_memory

    return check_memory(values.get(f"{prefix}memory", DEFAULT_MEMORY))


def model_from_values(values: dict[str, Any], prefix: str = "model.",
                      defaults_of_set: bool = True):
    """Build :class:`Parameters` from a ParameterSet's values (raises ParameterError of the
    model, a ValueError, naming the bad field).

    A ``model.<field>`` equal to the thesis default is taken from the named
    ``parameter_set`` (so ``model.parameter_set: dsc`` alone selects Table 1)."""
    from sma_plant.model import Parameters

    base = Parameters.named(values.get(f"{prefix}parameter_set", "thesis"))
    thesis = Parameters.thesis().to_dict()
    given = {}
    for name in Parameters.field_names():
        key = f"{prefix}{name}"
        if key in values and (not defaults_of_set or values[key] != thesis[name]):
            given[name] = values[key]
    return Parameters.from_dict(given, base)


# -------------------------------------------------------------------------------------
# Diagnostics


class Diagnostics:
    """Publishes one DiagnosticStatus on /diagnostics every ``period_s`` (wall clock).

    ``count(key)`` increments a counter shown as a key/value; ``warn``/``error`` raise the
    level until ``clear``; ``values`` is a callable returning extra key/values.
    """

    def __init__(self, node: Node, name: str, hardware_id: str = "",
                 period_s: float = 1.0,
                 values: Callable[[], dict[str, Any]] | None = None) -> None:
        self._node = node
        self.name = f"{node.get_name()}: {name}"
        self.hardware_id = hardware_id
        self.counters: dict[str, int] = {}
        self._level = DiagnosticStatus.OK
        self._message = "ok"
        self._values = values
        self._lock = threading.Lock()
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
        from rclpy.clock import Clock, ClockType

        # wall-clock timer: diagnostics must flow even when sim time is paused
        self._timer = node.create_timer(period_s, self.publish,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self.counters[key] = self.counters.get(key, 0) + n

    def set(self, level: int, message: str) -> None:
        with self._lock:
            self._level = level
            self._message = message

    def ok(self, message: str = "ok") -> None:
        self.set(DiagnosticStatus.OK, message)

    def warn(self, message: str) -> None:
        self.set(DiagnosticStatus.WARN, message)

    def error(self, message: str) -> None:
        self.set(DiagnosticStatus.ERROR, message)

    @property
    def level(self) -> int:
        return int.from_bytes(self._level, "little") if isinstance(self._level, bytes) \
            else int(self._level)

    def status(self) -> DiagnosticStatus:
        with self._lock:
            kv = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
            level, message = self._level, self._message
        if self._values is not None:
            kv += [KeyValue(key=k, value=_fmt(v)) for k, v in self._values().items()]
        return DiagnosticStatus(level=level, name=self.name, message=message,
                                hardware_id=self.hardware_id, values=kv)

    def publish(self) -> None:
        if not self._node.context.ok():  # timer fired during shutdown (SIGINT)
            return
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [self.status()]
        try:
            self._pub.publish(msg)
        except Exception:
            if self._node.context.ok():
                raise  # a real error; during shutdown the publisher may be gone


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def has_readers(pub: Any) -> bool:
    """Whether a publication of ``pub`` can reach anyone: False for a VOLATILE publisher
    (the loop's QoS) without a matched subscription (a late joiner gets no volatile
    sample, so skipping it changes nothing anybody sees); True otherwise."""
    if pub.qos_profile.durability != DurabilityPolicy.VOLATILE:
        return True
    return pub.get_subscription_count() > 0


# -------------------------------------------------------------------------------------
# Tick synchronisation


class TickSync:
    """Collects, per tick, one message from each of ``keys`` and calls
    ``callback(tick, {key: msg})`` once all have arrived, in tick order.

    Older incomplete ticks are dropped when a newer one completes (counted in
    ``dropped``); at most ``max_pending`` ticks are buffered. Used in lockstep, where
    the order of arrival across topics is not guaranteed by DDS but the result must be.
    """

    def __init__(self, keys: Iterable[str], callback: Callable[[int, dict[str, Any]], None],
                 max_pending: int = 64) -> None:
        self.keys = frozenset(keys)
        self._callback = callback
        self._pending: dict[int, dict[str, Any]] = {}
        self._max = max_pending
        self.last_fired = -1
        self.dropped = 0

    def put(self, key: str, tick: int, msg: Any) -> bool:
        """Add a message; returns True when it completed (and fired) its tick."""
        if tick <= self.last_fired:
            return False
        slot = self._pending.setdefault(tick, {})
        slot[key] = msg
        if len(slot) < len(self.keys):
            if len(self._pending) > self._max:
                oldest = min(self._pending)
                del self._pending[oldest]
                self.dropped += 1
            return False
        for t in [t for t in self._pending if t < tick]:
            del self._pending[t]
            self.dropped += 1
        del self._pending[tick]
        self.last_fired = tick
        self._callback(tick, slot)
        return True

    def reset(self) -> None:
        self._pending.clear()
        self.last_fired = -1


# -------------------------------------------------------------------------------------
# Real-time loop


class DeadlineTicker:
    """Calls ``callback(k)`` at t0 + k * period on the monotonic clock, in its own thread.

    Deadlines are absolute, so the mean rate is exact whatever the jitter; a tick that
    starts more than ``late_tolerance_s`` after its deadline counts as late, and if the
    loop falls a whole period behind, the ticks are run back to back (none skipped, so the
    simulated time never drifts from the wall clock). The thread sleeps until
    ``spin_s`` before the deadline, then spins for accuracy, yielding the GIL on every
    turn. The default is no spin: a Python busy wait holds the GIL against the executor
    thread that takes the commands in (measured: 0.3 ms of spin missed 24-32 commands in
    30 s of P6; the sleep alone starts the tick 0.05-0.1 ms late, well inside a period).
    """

    def __init__(self, period_s: float, callback: Callable[[int], None],
                 late_tolerance_s: float | None = None, spin_s: float = 0.0,
                 name: str = "tick") -> None:
        if not period_s > 0.0:
            raise ValueError("period_s must be > 0")
        self.period_ns = int(round(period_s * 1e9))
        self._callback = callback
        self.late_tolerance_ns = int((late_tolerance_s if late_tolerance_s is not None
                                      else 0.5 * period_s) * 1e9)
        self.spin_ns = int(spin_s * 1e9)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.ticks = 0
        self.late = 0
        self.max_lateness_s = 0.0
        self.start_ns = 0
        self.first_tick_ns = 0  # monotonic start time of tick 0
        self.last_tick_ns = 0  # monotonic start time of the latest tick
        self._lateness: list[float] = []
        self.error: BaseException | None = None

    def start(self) -> None:
        self.start_ns = time.monotonic_ns() + self.period_ns
        self._thread.start()

    def stop(self, timeout: float = 1.0) -> None:
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive()

    def _run(self) -> None:
        k = 0
        try:
            while not self._stop.is_set():
                deadline = self.start_ns + k * self.period_ns
                now = time.monotonic_ns()
                wait = deadline - now - self.spin_ns
                if wait > 0:
                    if self._stop.wait(wait * 1e-9):
                        break
                while time.monotonic_ns() < deadline:
                    time.sleep(0)  # releases the GIL: the executor thread may run
                started = time.monotonic_ns()
                lateness = started - deadline
                if k == 0:
                    self.first_tick_ns = started
                self.last_tick_ns = started
                if lateness > self.late_tolerance_ns:
                    self.late += 1
                if len(self._lateness) < 2_000_000:
                    self._lateness.append(lateness * 1e-9)
                self.max_lateness_s = max(self.max_lateness_s, lateness * 1e-9)
                self._callback(k)
                self.ticks = k + 1
                k += 1
        except BaseException as exc:  # reported by the owner (diagnostics, exit code)
            self.error = exc

    def rate_hz(self) -> float:
        """Mean tick rate [Hz]: ticks started per second between the start of the first
        and of the latest tick (exact after the loop stopped, too)."""
        if self.ticks < 2:
            return 0.0
        elapsed = (self.last_tick_ns - self.first_tick_ns) * 1e-9
        return (self.ticks - 1) / elapsed if elapsed > 0 else 0.0

    def lateness_percentiles(self, qs: Sequence[float] = (50, 99)) -> list[float]:
        """Start-time lateness [s] at the given percentiles."""
        if not self._lateness:
            return [0.0 for _ in qs]
        data = sorted(self._lateness)
        return [data[min(len(data) - 1, int(q / 100.0 * len(data)))] for q in qs]


def timing_line(rep: dict[str, float]) -> str:
    """The real-time summary a plant or driver logs at exit (the bring-up parses it):
    rate [Hz], late ticks, missed commands, strain-to-voltage latency p50/p99 [ms]."""
    return (f"plant timing: rate {rep.get('rate_hz', 0.0):.3f} Hz, late ticks "
            f"{rep.get('late_ticks', 0):.0f}, missed commands {rep['missed_commands']:.0f}, "
            f"latency p50 {rep['latency_p50_s'] * 1e3:.3f} ms "
            f"p99 {rep['latency_p99_s'] * 1e3:.3f} ms")


# -------------------------------------------------------------------------------------
# Running a node


#: the executors of :func:`make_executor`
EXECUTORS = ("events", "single", "lean")


def make_executor(kind: str = "events"):
    """``events`` (rclpy.experimental.EventsExecutor: about half the CPU), ``single``
    (rclpy's SingleThreadedExecutor) or ``lean``
    (:class:`sma_plant.ros.lean_executor.LeanExecutor`: one wait set reused)."""
    if kind == "lean":
        from sma_plant.ros.lean_executor import LeanExecutor

        return LeanExecutor()
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:  # older rclpy
            pass
    return SingleThreadedExecutor()


#: ``sys.setswitchinterval`` of every node process [s] (see :func:`spin`)
SWITCH_INTERVAL_S = 0.0005


def spin(node_factory: Callable[[], Node], args: list[str] | None = None,
         executor: str | None = None) -> int:
    """Standard main(): init, build the node (a ParameterError ends it with exit code 2 and
    the reason), spin until SIGINT/SIGTERM or until the node calls ``request_shutdown``,
    then destroy and shut down. Returns the process exit code.

    SIGINT and SIGTERM only ask the loop to stop (rclpy's own handler is off): the
    context is shut down after the last callback has returned, so that no callback
    publishes on a context that a signal already invalidated."""
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set())
                for s in (signal.SIGINT, signal.SIGTERM)} \
        if threading.current_thread() is threading.main_thread() else {}
    node = None
    ex = None
    code = 0
    try:
        try:
            node = node_factory()
        except (ParameterError, ValueError) as exc:
            print(f"[FATAL] invalid parameters: {exc}", flush=True)
            return 2
        ex = make_executor(executor or _executor_from(node))
        ex.add_node(node)
        # everything built so far lives as long as the node: move it out of the
        # collector's generations, so that a full collection does not stall the 200 Hz
        # loop for 10-25 ms (measured in the graph runs)
        gc.freeze()
        # a node's second Python thread (the plant's 200 Hz ticker, the driver's serial
        # reader) waits at most this long for the GIL held by the other (default 5 ms:
        # a whole period)
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:
            spin_until(ex, node, lambda: stop.is_set()
                       or getattr(node, "shutdown_requested", False))
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        code = int(getattr(node, "exit_code", 0))
    finally:
        if ex is not None:
            # stop the executor's own threads before the node and the context go (an
            # EventsExecutor left running could keep the process from exiting)
            try:
                ex.shutdown(timeout_sec=1.0)
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        if node is not None:
            closer = getattr(node, "close", None)
            if closer is not None:
                closer()
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
    return code


def spin_until(executor: Any, node: Node, done: Callable[[], bool],
               period_s: float = 0.1) -> None:
    """Spin ``executor`` until ``done()`` (checked every ``period_s`` on the steady clock by
    a timer of ``node``) or the context is shut down. The executor runs its own loop
    (``spin_until_future_complete``): the EventsExecutor does not come back to Python
    between callbacks (a loop of ``spin_once`` costs about 10 % of the tick's CPU)."""
    from rclpy.clock import Clock, ClockType
    from rclpy.task import Future

    finished = Future()

    def check() -> None:
        if done() and not finished.done():
            finished.set_result(True)

    timer = node.create_timer(period_s, check, clock=Clock(clock_type=ClockType.STEADY_TIME))
    try:
        while node.context.ok() and not finished.done() and not done():
            executor.spin_until_future_complete(finished, timeout_sec=1.0)
    finally:
        node.destroy_timer(timer)


def _executor_from(node: Node) -> str:
    try:
        return str(node.get_parameter("executor").value)
    except Exception:
        return "events"


EXECUTOR_SPEC = ParamSpec("executor", "events",
                          "executor: events (rclpy's EventsExecutor, less CPU), single "
                          "(SingleThreadedExecutor) or lean (sma_plant.ros.lean_executor)",
                          choices=EXECUTORS, read_only=True)


def sanitize_voltage(voltage: float, v_max: float, diag: Diagnostics,
                     report: Callable[[str], None]) -> float:
    """A voltage command [V] as a plant or a board may apply it: non-finite -> 0 V
    (counted ``rejected_nonfinite_commands``), outside [0, v_max] -> clamped (counted
    ``clamped_commands``); ``report`` gets the reason (plant: a /diagnostics warning;
    driver: its reject note)."""
    if not math.isfinite(voltage):
        diag.count("rejected_nonfinite_commands")
        report("non-finite voltage command replaced by 0 V")
        return 0.0
    if voltage < 0.0 or voltage > v_max:
        diag.count("clamped_commands")
        report(f"voltage command {voltage:.4g} V clamped to [0, {v_max:g}] V")
        return min(max(voltage, 0.0), v_max)
    return voltage


# -------------------------------------------------------------------------------------
# Loop nodes: the parameters and plumbing every node of the 200 Hz loop has

QOS_DEPTH_SPEC = ParamSpec("qos_depth", 10, "history depth of the loop topics", "", 1, 100000,
                           read_only=True)


def sample_time_spec(description: str = "tick period t_s") -> ParamSpec:
    """``sample_time`` [s]: 0.005 (200 Hz), 1e-4..0.1, read-only; ``description`` says what
    the node does with it."""
    return ParamSpec("sample_time", 0.005, description, "s", 1e-4, 0.1, read_only=True)


def clock_spec(description: str,
               validator: Callable[[Any], str | None] | None = None) -> ParamSpec:
    """``clock``: realtime | lockstep (GRAPH.md), read-only; ``description`` says what each
    means for the node."""
    return ParamSpec("clock", "realtime", description, choices=("realtime", "lockstep"),
                     read_only=True, validator=validator)


def loop_specs(sample_time_description: str = "tick period t_s") -> list[ParamSpec]:
    """``sample_time`` (:func:`sample_time_spec`), ``qos_depth`` and ``executor``."""
    return [sample_time_spec(sample_time_description), QOS_DEPTH_SPEC, EXECUTOR_SPEC]


def validator(make: Callable[[dict[str, Any]], Any]) -> Callable[[dict[str, Any]], str | None]:
    """A ``validate_all`` of :class:`ParameterSet`: the values are valid when
    ``make(values)`` (building the node's core object from them) raises no ValueError;
    else the reason is the error's text."""
    def validate_all(values: dict[str, Any]) -> str | None:
        try:
            make(values)
        except ValueError as exc:
            return str(exc)
        return None
    return validate_all


class LoopNode(Node):
    """A node of the loop, in namespace ``/sma``, with the parameters ``specs`` (which
    include ``sample_time`` and ``qos_depth``) declared as ``self.params``
    (:class:`ParameterSet` with ``on_change`` and ``validate_all``).

    Sets ``dt`` (``sample_time`` [s]), ``loop_qos`` (:func:`control_qos` of ``qos_depth``)
    and ``shutdown_requested`` / ``exit_code`` (read by :func:`spin`);
    :meth:`loop_publisher` and :meth:`loop_subscription` use ``loop_qos``, overridable per
    topic (:func:`qos_overrides`)."""

    def __init__(self, node_name: str, specs: Sequence[ParamSpec],
                 on_change: Callable[[dict[str, Any]], str | None] | None = None,
                 validate_all: Callable[[dict[str, Any]], str | None] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(node_name, namespace="/sma", **kwargs)
        self.params = ParameterSet(self, specs, on_change=on_change, validate_all=validate_all)
        v = self.params.values
        self.dt = float(v["sample_time"])
        self.loop_qos = control_qos(int(v["qos_depth"]))
        self.shutdown_requested = False
        self.exit_code = 0
        # composed graph: the process's intra-process delivery (None: DDS only)
        self.intra_process = intra_process.current()
        if self.intra_process is None:
            fast_cdr.adopt_clock(self)  # /clock decoded without rclpy's message build

    def loop_publisher(self, msg_type: Any, topic: str) -> Any:
        pub = self.create_publisher(msg_type, topic, self.loop_qos,
                                    qos_overriding_options=qos_overrides())
        return self.local_publisher(pub)

    def local_publisher(self, pub: Any) -> Any:
        """``pub`` through the intra-process bus of a composed graph; else ``pub``
        publishing the bytes of :func:`sma_plant.ros.fast_cdr.encoder` (the same
        publication without rclpy's conversion of the message, issue 16)."""
        if self.intra_process is None:
            return fast_cdr.publisher(pub)
        return self.intra_process.publisher(pub)

    def output_message(self, msg_type: Any) -> Any:
        """The node's one message object of ``msg_type``, for an output it fills anew
        every tick (a publisher serialises it at once, so reusing it changes nothing a
        subscriber sees; it saves building the message, its Header and its Time on every
        tick); a new one per call in a composed graph with intra-process delivery (the
        subscribers get the object itself), made by :func:`fast_cdr.constructor`."""
        if self.intra_process is not None:
            return fast_cdr.constructor(msg_type)()
        cache = self.__dict__.setdefault("_out_messages", {})
        msg = cache.get(msg_type)
        if msg is None:
            msg = cache[msg_type] = msg_type()
        return msg

    def loop_subscription(self, msg_type: Any, topic: str,
                          callback: Callable[[Any], None]) -> Any:
        if self.intra_process is not None:
            return self.intra_process.subscription(self, msg_type, topic, callback,
                                                   self.loop_qos,
                                                   qos_overriding_options=qos_overrides())
        return fast_cdr.subscription(self, msg_type, topic, callback, self.loop_qos,
                                     qos_overriding_options=qos_overrides())
