"""serial_driver_node: the hardware driver of an SMA actuator board, a drop-in for
plant_node (GRAPH.md "Hardware swap").

Talks to the board over a serial port (pyserial) with the line protocol of
:mod:`sma_plant.board.protocol` (``src/sma_plant/PROTOCOL.md``); publishes ``strain``
(sma_msgs/StrainMeasurement) once per board sample (200 Hz) and subscribes ``voltage_cmd``
(sma_msgs/VoltageCommand), with the same types, QoS and rate as plant_node; there is no
ground-truth topic. The node is named ``plant`` like the simulated plant, so that the
bring-up, /diagnostics consumers and ``ros2 param`` paths do not change with the swap.

* Clock: real time only (the wire cannot be paused: ``clock: lockstep`` is refused).
* Samples: each valid ``$D`` line becomes one StrainMeasurement: ``tick`` = the host tick
  (starts at 1 with the first published sample and follows the board tick; a board reset
  or a reconnect continues it by the elapsed wall time, so downstream ticks stay
  increasing), ``strain`` [fraction], ``voltage_applied`` [V] (held over the last tick),
  ``current`` [A], ``resistance`` = V / I [ohm] and ``resistance_variance`` [ohm^2] (the
  noise model of :mod:`sma_plant.model.self_sensing` with ``voltage_noise_std`` and
  ``current_noise_std``) when I >= max(``current_threshold``, 20 ``current_noise_std``),
  else NaN (too small a current to divide by).
  Lines with a bad checksum, garbled lines, samples with a non-finite or out-of-range
  strain or voltage, or with the board's SENSOR_FAULT flag, are rejected, counted and
  reported on /diagnostics; nothing is published for them (downstream sees a tick gap).
* Commands: each voltage_cmd is sanitised like plant_node (non-finite -> 0 V, outside
  [0, V_max] clamped, both counted; V_max = min(model.V_SAT, the board's v_max)) and sent
  at once as ``$V``. Every ``$V`` is the heartbeat; the current value is re-sent when
  nothing was sent for ``heartbeat_period``. Host watchdog: when no voltage_cmd arrived for
  ``watchdog_timeout`` the driver sends 0 V (and the board falls back to 0 V by itself when
  the host's heartbeats stop: a dead driver cannot leave the wire powered).
* Link: the port is opened at start and, whenever it fails (device vanished, read or write
  error), closed and reopened every ``reconnect_period`` (/diagnostics ERROR meanwhile; no
  sample is invented). On each (re)connect the input is flushed, ``$Q`` asks the board's
  protocol version, sample period, v_max and heartbeat timeout; the first ``$V`` is 0 V
  unless a fresh voltage_cmd is pending. ``sample_timeout`` without a valid sample marks
  the link silent (ERROR) without closing it.

Log lines shared with plant_node (the bring-up reads them): ``plant: first tick``,
``plant: duration ... reached at tick N`` and the ``plant timing: ...`` line at exit.
"""

from __future__ import annotations

import math
import select
import threading
import time
from collections import deque
from typing import Any

from sma_msgs.msg import StrainMeasurement, VoltageCommand

from sma_plant.ros.node_util import (
    EXECUTOR_SPEC,
    QOS_DEPTH_SPEC,
    Diagnostics,
    LoopNode,
    ParamSpec,
    clock_spec,
    sample_time_spec,
    sanitize_voltage,
    spin,
    timing_line,
)
from sma_plant.model.self_sensing import (
    CURRENT_NOISE_STD,
    MIN_CURRENT_SIGMAS,
    VOLTAGE_NOISE_STD,
    resistance_from_vi,
)
from sma_plant.board.protocol import (
    FLAG_OVERCURRENT,
    FLAG_OVERRUN,
    FLAG_RESET,
    FLAG_SENSOR_FAULT,
    FLAG_WATCHDOG,
    PROTOCOL_VERSION,
    UINT32_MAX,
    Ack,
    ErrorReply,
    Frame,
    Info,
    LineParser,
    Pong,
    Query,
    Rejected,
    Sample,
    VoltageCmd,
    encode,
    flag_names,
)


def _no_lockstep(value: str) -> str | None:
    if value != "realtime":
        return ("clock: the serial driver runs in real time only: a real wire cannot wait "
                "for the controller (lockstep); use plant_node for lockstep runs")
    return None


def _port_check(value: str) -> str | None:
    if not value.strip():
        return "port: give the serial device (e.g. /dev/ttyACM0 or the emulator's path)"
    return None


DRIVER_SPECS = [
    clock_spec("real time only (lockstep is refused)", validator=_no_lockstep),
    ParamSpec("port", "/dev/ttyACM0", "serial device of the board", read_only=True,
              validator=_port_check),
    ParamSpec("baudrate", 921600, "serial line speed (ignored by USB CDC and ptys)", "baud",
              1200, 12_000_000, read_only=True),
    sample_time_spec("expected board sample period t_s (checked against the board's $I "
                     "reply)"),
    ParamSpec("watchdog_timeout", 0.03, "0 V when no voltage_cmd arrived for this long "
              "(shorter than plant_node's 0.04 s: the board applies a command one tick "
              "later)", "s", 0.005, 10.0),
    ParamSpec("heartbeat_period", 0.01, "re-send the current command when nothing was sent "
              "for this long (must stay well below the board's heartbeat timeout)", "s",
              0.001, 0.025),
    ParamSpec("reconnect_period", 0.25, "retry opening the port this often while the link "
              "is down", "s", 0.01, 60.0),
    ParamSpec("sample_timeout", 0.1, "link reported silent (ERROR) after this long without a "
              "valid sample", "s", 0.01, 60.0),
    ParamSpec("current_threshold", 1e-3, "resistance = V / I only above this current "
              "(NaN below)", "A", 0.0, 10.0),
    ParamSpec("voltage_noise_std", VOLTAGE_NOISE_STD, "std of the board's voltage "
              "measurement (resistance variance, sma_plant.model.self_sensing)", "V", 0.0, 10.0),
    ParamSpec("current_noise_std", CURRENT_NOISE_STD, "std of the board's current "
              "measurement; resistance only above max(current_threshold, 20 x this)", "A",
              0.0, 10.0),
    ParamSpec("strain_max_abs", 0.2, "samples with |strain| beyond this are rejected",
              "strain", 0.001, 1.0),
    ParamSpec("model.V_SAT", 1.0, "largest voltage the driver sends (MODEL.md V_SAT; also "
              "limited by the board's v_max)", "V", 0.0, 100.0),
    ParamSpec("duration", 0.0, "stop after this wall time from the first published sample "
              "(0: run until stopped)", "s", 0.0, 1e7),
    ParamSpec("start_after_subscribers", 0, "publish nothing until 'strain' has this many "
              "matched subscriptions and 'voltage_cmd' a publisher (0: at once)", "", 0, 1000,
              read_only=True),
    ParamSpec("frame_id", "sma_wire", "frame_id of the headers"),
    QOS_DEPTH_SPEC,
    EXECUTOR_SPEC,
]

LINK_DOWN, LINK_CONNECTING, LINK_UP, LINK_SILENT, LINK_INCOMPATIBLE = (
    "disconnected", "connecting", "connected", "silent", "incompatible")


class SerialDriverNode(LoopNode):
    """See the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("plant", DRIVER_SPECS, **kwargs)
        v = self.params.values
        self.pub_strain = self.loop_publisher(StrainMeasurement, "strain")
        self.sub_cmd = self.loop_subscription(VoltageCommand, "voltage_cmd", self._on_command)
        self._lock = threading.Lock()  # command and sample state
        self._io = threading.Lock()  # the port: open / close / write
        self._ser = None
        self.link = LINK_DOWN
        self.link_message = "not opened yet"
        self._parser = LineParser()
        self._seq = 0
        self._first_seq_of_link = 0
        # command state
        self._cmd_voltage = 0.0  # sanitised latest voltage_cmd
        self._cmd_tick = -1
        self._cmd_wall: int | None = None  # monotonic ns of the latest voltage_cmd
        self._target = 0.0  # what the board is told to hold
        self._target_tick = -1
        self._last_sent_ns = 0
        self._watchdog_active = False
        self.watchdog_trips = 0
        # board state
        self.board_info: Info | None = None
        self.board_v_max = math.inf
        self._board_tick: int | None = None  # latest board tick (any valid sample)
        self._board_flags = 0
        self._board_watchdog = False
        self._board_reset = False
        self._sample_wall: int | None = None  # monotonic ns of the latest valid sample
        self.host_tick = 0  # tick of the latest published (or skipped) sample
        self._offset: int | None = None  # host tick - board tick
        self._last_board_seen: int | None = None  # board tick of the latest sample, any link
        self._last_seen_ns = 0
        self.last_sample: StrainMeasurement | None = None
        self.published = 0
        self.reconnects = 0
        self.connects = 0
        self.missed_commands = 0
        self.lost_samples = 0
        self._first_pub_ns: int | None = None
        self._last_pub_ns: int | None = None
        self._published_ns: dict[int, int] = {}
        self.latencies_s: deque[float] = deque(maxlen=200_000)
        self._last_reject_ns = 0
        self._last_reject_text = ""
        self._board_error_text = ""
        self._board_error_ns = 0
        self.started = int(v["start_after_subscribers"]) == 0
        self.diag = Diagnostics(self, "serial driver", f"sma_plant/serial:{v['port']}",
                                values=self._diag_values)
        from rclpy.clock import Clock as RclClock
        from rclpy.clock import ClockType

        self._steady = RclClock(clock_type=ClockType.STEADY_TIME)
        self._status_timer = self.create_timer(0.25, self._refresh_status, clock=self._steady)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._link_loop, name="serial_link",
                                        daemon=True)
        self._thread.start()
        self.get_logger().info(f"plant: serial driver on {v['port']} (real time, "
                               f"watchdog {v['watchdog_timeout']} s)")

    # ---- commands (executor thread) ---------------------------------------------------
    def _v_max(self) -> float:
        return min(float(self.params["model.V_SAT"]), self.board_v_max)

    def _sanitize(self, voltage: float) -> float:
        return sanitize_voltage(voltage, self._v_max(), self.diag, self._note_reject)

    def _on_command(self, msg: VoltageCommand) -> None:
        voltage = self._sanitize(float(msg.voltage))
        tick = int(msg.tick)
        now = time.monotonic_ns()
        with self._lock:
            if tick < self._cmd_tick:
                self.diag.count("out_of_order_commands")
                return
            self._cmd_voltage = voltage
            self._cmd_tick = tick
            self._cmd_wall = now
            self._target = voltage
            self._target_tick = tick
            if self._watchdog_active:
                self._watchdog_active = False
                self.get_logger().info("commands resumed")
            sent = self._published_ns.pop(tick, None)
        if sent is not None:
            self.latencies_s.append((now - sent) * 1e-9)
        self._send_target()

    def _board_tick_of(self, host_tick: int) -> int:
        off = self._offset
        if host_tick < 0 or off is None:
            return -1
        b = host_tick - off
        return b if 0 <= b <= UINT32_MAX else -1

    def _send_target(self) -> None:
        with self._lock:
            volts, tick = self._target, self._board_tick_of(self._target_tick)
        self._send_voltage(volts, tick)

    def _send_voltage(self, volts: float, board_tick: int) -> bool:
        with self._io:
            if self._ser is None or self.link == LINK_INCOMPATIBLE:
                return False
            seq = self._seq
            self._seq = (self._seq + 1) & UINT32_MAX
            return self._write(encode(VoltageCmd(seq, board_tick, volts)))

    def _write(self, line: bytes) -> bool:
        """Write one line (the caller holds self._io); a failure drops the link."""
        try:
            self._ser.write(line)
        except Exception as exc:  # SerialException, SerialTimeoutException, OSError
            self._drop(f"write failed: {exc}")
            return False
        self._last_sent_ns = time.monotonic_ns()
        return True

    # ---- the link (its own thread) ----------------------------------------------------
    def _open(self) -> bool:
        import serial

        port = self.params["port"]
        try:
            ser = serial.Serial(port, int(self.params["baudrate"]), timeout=0,
                                write_timeout=0.05, exclusive=True)
            ser.reset_input_buffer()
        except Exception as exc:  # SerialException, OSError, ValueError
            msg = f"cannot open {port}: {exc}"
            if msg != self.link_message:
                self.get_logger().warn(msg)
            self.link_message = msg
            return False
        with self._io:
            self._ser = ser
            self._parser.reset()
            self.link = LINK_CONNECTING
            self.link_message = f"{port} open, waiting for the board"
            self._first_seq_of_link = self._seq
            self._board_tick = None
            self._board_watchdog = False
            self._board_reset = False
            self.connects += 1
            if self.connects > 1:
                self.reconnects += 1
                self.diag.count("reconnects")
            seq = self._seq
            self._seq = (self._seq + 1) & UINT32_MAX
            self._write(encode(Query(seq)))
        self.get_logger().info(f"link: opened {port}")
        self._refresh_status()
        # the first command of a link: the pending one only if fresh, else 0 V
        self._housekeeping(force_send=True)
        return True

    def _drop(self, why: str) -> None:
        """Close the port after an error (the caller may hold self._io)."""
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:
                pass
        if self.link != LINK_DOWN:
            self.get_logger().error(f"link lost: {why}; reopening every "
                                    f"{self.params['reconnect_period']} s")
            self.diag.count("link_losses")
        self.link = LINK_DOWN
        self.link_message = f"link lost: {why}"
        self._sample_wall = None

    def _link_loop(self) -> None:
        next_open = 0.0
        while not self._stop.is_set():
            if self._ser is None:
                now = time.monotonic()
                if now < next_open:
                    self._stop.wait(min(next_open - now, 0.05))
                    continue
                next_open = now + float(self.params["reconnect_period"])
                if not self._open():
                    self._refresh_status()
                continue
            ser = self._ser
            try:
                fd = ser.fileno()
                r, _, _ = select.select([fd], [], [], self._wait_s())
                data = ser.read(4096) if r else b""
            except Exception as exc:  # device vanished: EIO, no data, closed fd
                with self._io:
                    if self._ser is ser:
                        self._drop(f"read failed: {exc}")
                self._refresh_status()
                continue
            if data:
                for item in self._parser.feed(data):
                    self._handle(item)
            self._housekeeping()
        with self._io:
            ser, self._ser = self._ser, None
        if ser is not None:
            try:
                for _ in range(3):  # leave the wire unpowered (the board's fallback too)
                    ser.write(encode(VoltageCmd(self._seq, -1, 0.0)))
                    self._seq = (self._seq + 1) & UINT32_MAX
                ser.flush()
            except Exception:
                pass
            try:
                ser.close()
            except Exception:
                pass

    def _wait_s(self) -> float:
        """How long the link thread may block: until the next heartbeat or watchdog
        deadline, at most one sample time."""
        now = time.monotonic_ns()
        due = self._last_sent_ns + int(self.params["heartbeat_period"] * 1e9)
        wait = min(due - now, int(self.dt * 1e9))
        with self._lock:
            if self._cmd_wall is not None and not self._watchdog_active:
                trip = self._cmd_wall + int(self.params["watchdog_timeout"] * 1e9)
                wait = min(wait, trip - now + 100_000)
        return max(wait, 0) * 1e-9

    def _housekeeping(self, force_send: bool = False) -> None:
        now = time.monotonic_ns()
        tripped = False
        with self._lock:
            age = None if self._cmd_wall is None else (now - self._cmd_wall) * 1e-9
            if age is not None and age > self.params["watchdog_timeout"]:
                if not self._watchdog_active:
                    self._watchdog_active = True
                    self.watchdog_trips += 1
                    tripped = True
                self._target, self._target_tick = 0.0, -1
            elif age is None:
                self._target, self._target_tick = 0.0, -1
        if tripped:
            self.diag.count("watchdog_trips")
            self.get_logger().warn(f"watchdog: no voltage_cmd for {age * 1e3:.0f} ms, 0 V sent")
            self._send_target()
            self._refresh_status()
            return
        period = int(self.params["heartbeat_period"] * 1e9)
        if force_send or now - self._last_sent_ns >= period:
            self._send_target()
        if (self._sample_wall is not None and self.link == LINK_UP
                and now - self._sample_wall > self.params["sample_timeout"] * 1e9):
            self.link = LINK_SILENT
            self.link_message = (f"no valid sample for more than "
                                 f"{self.params['sample_timeout']} s")
            self.get_logger().error(f"link: {self.link_message}")
            self._refresh_status()
        if self.params["duration"] > 0.0 and self._first_pub_ns is not None and \
                (now - self._first_pub_ns) * 1e-9 >= self.params["duration"] - 1e-9 and \
                not self.shutdown_requested:
            self.get_logger().info(f"plant: duration {self.params['duration']} s reached at "
                                   f"tick {self.host_tick}")
            self.shutdown_requested = True

    # ---- frames from the board ---------------------------------------------------------
    def _note_reject(self, text: str) -> None:
        self._last_reject_ns = time.monotonic_ns()
        self._last_reject_text = text

    def _handle(self, item: Frame | Rejected) -> None:
        if isinstance(item, Rejected):
            key = {"checksum": "rejected_checksum", "unknown": "rejected_unknown_frames"
                   }.get(item.reason, "rejected_garbled")
            self.diag.count(key)
            self._note_reject(f"line rejected ({item.reason}: {item.detail})")
            return
        if isinstance(item, Sample):
            self._on_sample(item)
        elif isinstance(item, Info):
            self._on_info(item)
        elif isinstance(item, ErrorReply):
            self.diag.count(f"board_errors_{item.code}")
            self._board_error_text = f"board refused frame {item.seq}: {item.code} {item.text}"
            self._board_error_ns = time.monotonic_ns()
        elif isinstance(item, (Ack, Pong)):
            pass
        else:  # a host frame echoed back (wrong wiring, a loopback plug)
            self.diag.count("rejected_unknown_frames")
            self._note_reject(f"unexpected {item.TYPE} frame from the board")

    def _on_info(self, info: Info) -> None:
        self.board_info = info
        if info.protocol != PROTOCOL_VERSION:
            with self._io:
                self.link = LINK_INCOMPATIBLE
                self.link_message = (f"board speaks protocol {info.protocol}, driver "
                                     f"{PROTOCOL_VERSION}: nothing is sent")
            self.get_logger().error(self.link_message)
        else:
            self.board_v_max = info.v_max if math.isfinite(info.v_max) and info.v_max > 0 \
                else 0.0
            period = info.period_us * 1e-6
            if abs(period - self.dt) > 0.01 * self.dt:
                self.diag.count("sample_time_mismatch")
                self.get_logger().warn(f"board samples every {period} s, sample_time is "
                                       f"{self.dt} s")
            if self.params["heartbeat_period"] * 1e3 > 0.5 * info.hb_ms:
                self.get_logger().warn(
                    f"heartbeat_period {self.params['heartbeat_period']} s is more than half "
                    f"the board's heartbeat timeout {info.hb_ms} ms")
            self.get_logger().info(
                f"link: board {info.board} firmware {info.firmware} protocol {info.protocol}"
                f", {info.period_us} us, v_max {info.v_max} V, heartbeat {info.hb_ms} ms")
        self._refresh_status()

    def _on_sample(self, s: Sample) -> None:
        now = time.monotonic_ns()
        if self.link == LINK_INCOMPATIBLE:
            return
        self._sample_wall = now
        if self.link in (LINK_CONNECTING, LINK_SILENT):
            self.link = LINK_UP
            self.link_message = "connected"
            self._refresh_status()
        self._check_flags(s)
        if not self.started:
            if not self._matched():
                return  # not published: the host tick starts with the first published one
            self.started = True
        with self._lock:
            host = self._host_tick_of(s, now)
            if host is None:
                return
            self.host_tick = host
            self._board_flags = s.flags
        reason = self._sample_problem(s)
        if reason is not None:
            key, text = reason
            self.diag.count(key)
            self._note_reject(f"sample of board tick {s.tick} rejected: {text}")
            return
        self._publish(s, host, now)

    def _host_tick_of(self, s: Sample, now: int) -> int | None:
        """Host tick of board sample ``s`` (None: a duplicate). Follows the board tick
        (a gap is counted as lost samples while connected); when the board tick goes back
        (board reset, wrap) the host tick advances by the wall time since the last
        sample, so the published ticks always increase. Caller holds self._lock."""
        last, last_ns = self._last_board_seen, self._last_seen_ns
        same_link = self._board_tick is not None
        if last is None:
            host = 1
        elif s.tick == last and same_link:
            self.diag.count("duplicate_samples")
            return None
        elif s.tick > last:
            host = self.host_tick + (s.tick - last)
            if same_link:
                self.lost_samples += s.tick - last - 1
        else:
            self.diag.count("tick_rebases")
            host = self.host_tick + max(1, round((now - last_ns) * 1e-9 / self.dt))
        self._board_tick = self._last_board_seen = s.tick
        self._last_seen_ns = now
        self._offset = host - s.tick
        return host

    def _sample_problem(self, s: Sample) -> tuple[str, str] | None:
        if s.flags & FLAG_SENSOR_FAULT:
            return "rejected_sensor_fault", "the board flags its strain reading invalid"
        if not math.isfinite(s.strain):
            return "rejected_nonfinite_strain", f"strain {s.strain}"
        if not math.isfinite(s.voltage):
            return "rejected_nonfinite_voltage", f"voltage {s.voltage}"
        if abs(s.strain) > self.params["strain_max_abs"]:
            return "rejected_out_of_range_strain", f"|strain| {s.strain:g} > " \
                f"{self.params['strain_max_abs']}"
        if s.voltage < -1e-6 or s.voltage > self._v_max() * 1.01 + 1e-6:
            return "rejected_out_of_range_voltage", f"voltage {s.voltage:g} V"
        return None

    def _check_flags(self, s: Sample) -> None:
        if s.flags & FLAG_OVERRUN:
            self.diag.count("board_overruns")
        if s.flags & FLAG_OVERCURRENT:
            self.diag.count("board_overcurrent_samples")
        reset = bool(s.flags & FLAG_RESET)
        if reset and not self._board_reset:
            self.diag.count("board_resets")
            self.get_logger().info("board: reset flag (tick restarted)")
        self._board_reset = reset
        wd = bool(s.flags & FLAG_WATCHDOG)
        # the board's own heartbeat fallback, once it had applied a command of this link
        ours = s.cmd_seq >= self._first_seq_of_link and s.cmd_seq >= 0
        if wd and not self._board_watchdog and ours:
            self.diag.count("board_watchdog_trips")
            self.get_logger().warn("board: heartbeat fallback active (0 V): the host's "
                                   "commands do not reach it in time")
        self._board_watchdog = wd and ours

    def _matched(self) -> bool:
        n = int(self.params["start_after_subscribers"])
        return (self.pub_strain.get_subscription_count() >= n
                and self.sub_cmd.get_publisher_count() >= 1)

    def _publish(self, s: Sample, host: int, now: int) -> None:
        m = StrainMeasurement()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = self.params["frame_id"]
        m.tick = host
        m.strain = float(s.strain)
        m.voltage_applied = float(s.voltage)
        if math.isfinite(s.current):
            m.current = float(s.current)
            i_std = float(self.params["current_noise_std"])
            m.resistance, m.resistance_variance = resistance_from_vi(
                float(s.voltage), float(s.current), float(self.params["voltage_noise_std"]),
                i_std, max(float(self.params["current_threshold"]),
                           MIN_CURRENT_SIGMAS * i_std, 1e-9))
        else:
            self.diag.count("nonfinite_current_samples")
            m.current = math.nan
            m.resistance = m.resistance_variance = math.nan
        with self._lock:
            if self.published > 0 and self._cmd_tick < self.last_sample.tick:
                self.missed_commands += 1
            self._published_ns[host] = time.monotonic_ns()
            if len(self._published_ns) > 400:
                for old in sorted(self._published_ns)[:-200]:
                    del self._published_ns[old]
            self.published += 1
            self.last_sample = m
            if self._first_pub_ns is None:
                self._first_pub_ns = now
            self._last_pub_ns = now
        if self.published == 1:
            self.get_logger().info("plant: first tick")
        try:
            self.pub_strain.publish(m)
        except Exception:
            if self.context.ok():
                raise
            self._stop.set()  # SIGINT shut the context down: the link thread ends

    # ---- status --------------------------------------------------------------------------
    def _refresh_status(self) -> None:
        now = time.monotonic_ns()
        if self.link != LINK_UP:
            self.diag.error(f"link {self.link}: {self.link_message}")
        elif self._watchdog_active:
            self.diag.error("watchdog: no voltage_cmd, 0 V sent")
        elif self._board_watchdog:
            self.diag.warn("board heartbeat fallback active (0 V)")
        elif now - self._board_error_ns < 1_000_000_000:
            self.diag.warn(self._board_error_text)
        elif now - self._last_reject_ns < 1_000_000_000:
            self.diag.warn(self._last_reject_text)
        else:
            self.diag.ok("connected")

    def rate_hz(self) -> float:
        """Mean rate of the published samples [Hz]."""
        if self.published < 2 or self._first_pub_ns is None or self._last_pub_ns is None:
            return 0.0
        span = (self._last_pub_ns - self._first_pub_ns) * 1e-9
        return (self.published - 1) / span if span > 0 else 0.0

    def _diag_values(self) -> dict[str, Any]:
        m = self.last_sample
        info = self.board_info
        out: dict[str, Any] = {
            "link": self.link, "port": self.params["port"], "tick": self.host_tick,
            "t [s]": self.host_tick * self.dt,
            "voltage [V]": m.voltage_applied if m is not None else 0.0,
            "strain": m.strain if m is not None else math.nan,
            "board_tick": self._board_tick if self._board_tick is not None else -1,
            "board_flags": ",".join(flag_names(self._board_flags)) or "none",
            "board": f"{info.board} {info.firmware} protocol {info.protocol}" if info
            else "unknown",
            "reconnects": self.reconnects, "watchdog_trips": self.watchdog_trips,
            "rate [Hz]": self.rate_hz(), "missed_commands": self.missed_commands,
            "lost_samples": self.lost_samples, "published": self.published,
        }
        return out

    def timing_report(self) -> dict[str, float]:
        """Real-time figures: rate, missed commands, latency p50/p99/max [s]."""
        lat = sorted(self.latencies_s)

        def pct(q: float) -> float:
            return lat[min(len(lat) - 1, int(q * len(lat)))] if lat else math.nan

        return {"ticks": float(self.host_tick), "rate_hz": self.rate_hz(),
                "late_ticks": float(self.lost_samples),
                "missed_commands": float(self.missed_commands),
                "watchdog_trips": float(self.watchdog_trips),
                "latency_p50_s": pct(0.5), "latency_p99_s": pct(0.99),
                "latency_max_s": lat[-1] if lat else math.nan}

    def close(self) -> None:
        """Stop the link thread (it sends 0 V and closes the port), report the timing."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        from rclpy.duration import Duration

        try:
            self.pub_strain.wait_for_all_acked(Duration(seconds=1.0))
        except Exception:
            pass
        rep = self.timing_report()
        if self.published > 0:
            # same format as plant_node (the bring-up parses it); late ticks = samples the
            # board numbered but the host never received
            self.get_logger().info(timing_line(rep))


def main(args: list[str] | None = None) -> int:
    return spin(SerialDriverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

