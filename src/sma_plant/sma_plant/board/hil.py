"""Hardware in the loop: the board's reference firmware (``src/sma_plant/firmware``),
unmodified, on simavr's emulated ATmega328P, wired to the plant model. No rclpy.

    python -m sma_plant.hil [--link PATH] [--supply 2.0] [--sigma MPa] [--h W/(m^2 K)]
        [--seed N] [--tap FILE] [--control]

builds the firmware and the harness when needed (:mod:`sma_plant.board.firmware_build`),
starts the harness (``firmware/hil/harness.c``: the MCU paced to real time, its UART on a
pty) and prints ``port <path>`` (the ``--link`` symlink, else the pty): give it to the
driver with its baud rate, e.g.

    python -m sma_controller.bringup p6_square --plant serial --port PATH \\
        -p plant.baudrate=500000

Every 5 ms of emulated time the harness sends the gate's mean PWM duty d over the step;
this bridge turns it into the wire's equivalent voltage V = V_supply sqrt(d) (the PWM's
mean Joule power d V_supply^2 / R is that of V on the same wire; the firmware commands
d = (V / V_supply)^2), steps :class:`sma_plant.model.Actuator` (the one equation set) by
the step with V, and answers the three ADC inputs [mV] (pipelined: the MCU keeps the
wall clock and uses the newest answer, so a bridge starved for a moment delays the
sensor readings, not the firmware's clock; the harness waits only when 40 steps are
unanswered):

* ADC0, the displacement sensor: ``SENSOR_V0 + SENSOR_GAIN * strain_measured`` (the
  model's measured strain, with its noise), clamped to 0..5 V;
* ADC1, the shunt amplifier (``SHUNT_V_PER_A``, the firmware's default): the mean
  current d V_supply / R_el of the PWM (the amplifier's RC filter averages it);
* ADC2, the supply through the 10k:10k divider: V_supply / 2.

simavr's ADC converts ``mV * 1023 / 5000`` where the chip converts ``V * 1024 / 5``; the
bridge scales its millivolts by 1024 / 1023 so that the firmware sees the chip's counts.
The firmware's calibration for this sensor is :func:`calibration` (``$C`` keys).

Faults (``--control``, lines on stdin, answered ``ok <line>`` like the emulator's):
``sensor_fault 1|0`` drives ADC0 to 0 V (a broken sensor lead; the wiring's pull-down
does the same on a real board): the firmware's rail check reports ``nan`` and
SENSOR_FAULT; ``reset_midline N`` resets the MCU once it has sent N bytes of its next
line (a board reset mid-line); ``status`` answers ``status t=.. duty=.. voltage=..
strain=.. last_rx=.. last_on=.. resets=.. lag_max_ms=.. late_steps=.. steps=..`` (times
in s of emulated time: the end on the wire of the last '\\n' for the MCU, and the last
instant its gate was driven); ``quit``.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass

from sma_plant.board import firmware_build
from sma_plant.model import NOISE_VARIANCE, Actuator, Parameters

SAMPLE_TIME = 0.005  # s, the harness's step
SENSOR_V0 = 0.7  # V at strain 0 (not the firmware's default 0.5 V: calibrate with $C)
SENSOR_GAIN = 45.0  # V per unit strain (0.45 V per 1 % strain)
SHUNT_V_PER_A = 1.0  # V/A, firmware/core/board_config.h
SUPPLY_DIVIDER = 2.0
ADC_SCALE = 1024.0 / 1023.0  # simavr's ADC vs the chip's


def sensor_volts(strain: float) -> float:
    return min(5.0, max(0.0, SENSOR_V0 + SENSOR_GAIN * strain))


def calibration() -> list[tuple[str, int]]:
    """The ``$C`` settings that calibrate the firmware for this bridge's sensor: the raw
    readings (16-sample mean x 16, i.e. V * 1024 / 5 * 16) of the firmware's two default
    points, strain 0 and 0.08."""
    def raw(strain: float) -> int:
        return round(sensor_volts(strain) * 1024.0 / 5.0 * 16.0)

    return [("cal0_adc", raw(0.0)), ("cal1_adc", raw(0.08))]


def _realtime(priority: int):
    """A preexec_fn giving the harness SCHED_FIFO ``priority`` (0: none; where it is
    not permitted the harness runs at normal priority): the bring-up runs the graph under
    SCHED_FIFO in real time, and a board emulated at normal priority below it would
    starve on a loaded machine (a real board has its own CPU)."""
    def apply() -> None:
        if priority > 0:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            except (PermissionError, OSError):
                pass
    return apply


@dataclass
class Status:
    t: float = 0.0  # emulated time [s]
    duty: float = 0.0  # over the latest step
    voltage: float = 0.0  # equivalent voltage applied to the model [V]
    strain: float = math.nan  # the model's strain [fraction]
    last_rx: float = -1.0  # emulated end of the last '\n' for the MCU on the wire [s]
    last_on: float = -1.0  # emulated time the gate was last driven [s]
    resets: int = 0
    lag_max_ms: float = 0.0  # largest lag of the emulation behind the wall clock
    late_steps: int = 0  # steps that ended more than 1 ms behind the wall clock
    steps: int = 0
    v_clamped: int = 0  # steps whose equivalent voltage exceeded V_SAT (clamped)

    def line(self) -> str:
        return "status " + " ".join(f"{k}={v}" for k, v in self.__dict__.items())


class Bridge:
    """The harness process and the model loop (module docstring)."""

    def __init__(self, supply: float = 2.0, sigma: float = 200.0, h: float = 15.0,
                 seed: int | None = 1, noise_variance: float = NOISE_VARIANCE,
                 params: Parameters | None = None, link: str | None = None,
                 tap: str | None = None, pace: bool = True,
                 rt_priority: int = 0) -> None:
        self.params = params or Parameters.thesis()
        self.actuator = Actuator(self.params, sigma=sigma, h=h, noise=noise_variance > 0,
                                 noise_seed=seed, noise_variance=noise_variance)
        self.supply = float(supply)
        self.link = link
        self.tap = tap
        self.pace = pace
        self.rt_priority = int(rt_priority)
        self.status = Status(strain=self.actuator.state.strain_measured)
        self.sensor_fault = False
        self._reset_after: int | None = None
        self._lock = threading.Lock()
        self.proc: subprocess.Popen | None = None
        self.pty: str | None = None
        self.error: str | None = None
        self._thread: threading.Thread | None = None
        self._stopping = False

    @property
    def path(self) -> str:
        return self.link or self.pty or ""

    def start(self) -> str:
        elf, _ = firmware_build.build_firmware()
        harness = firmware_build.build_harness()
        cmd = [str(harness), str(elf)] + (["--tap", self.tap] if self.tap else []) + \
            ([] if self.pace else ["--no-pace"])
        self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True, bufsize=1,
                                     preexec_fn=_realtime(self.rt_priority))
        first = self.proc.stdout.readline().split()
        if len(first) != 2 or first[0] != "P":
            raise RuntimeError(f"harness did not start: {first!r}")
        self.pty = first[1]
        if self.link:
            tmp = f"{self.link}.{os.getpid()}.tmp"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.pty, tmp)
            os.replace(tmp, self.link)
        self._reply(self._adc_line())  # inputs for the first step
        self._thread = threading.Thread(target=self._run, name="hil-bridge", daemon=True)
        self._thread.start()
        return self.path

    def stop(self) -> None:
        self._stopping = True
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(3)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)

    def __enter__(self) -> Bridge:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- faults ----------------------------------------------------------------------
    def set_sensor_fault(self, on: bool) -> None:
        with self._lock:
            self.sensor_fault = bool(on)

    def reset_midline(self, nbytes: int = 12) -> None:
        with self._lock:
            self._reset_after = int(nbytes)

    def get_status(self) -> Status:
        with self._lock:
            return Status(**self.status.__dict__)

    # ---- the loop ----------------------------------------------------------------------
    def _adc_line(self) -> str:
        st = self.actuator.state
        mv0 = 0.0 if self.sensor_fault else sensor_volts(st.strain_measured) * 1000.0
        current = self.status.duty * self.supply / st.r_el
        mv1 = min(5000.0, current * SHUNT_V_PER_A * 1000.0)
        mv2 = self.supply / SUPPLY_DIVIDER * 1000.0
        line = "A " + " ".join(str(int(round(v * ADC_SCALE))) for v in (mv0, mv1, mv2))
        if self._reset_after is not None:
            line += f" R{self._reset_after}"
            self._reset_after = None
        return line

    def _reply(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def _run(self) -> None:
        v_sat = self.params.V_SAT
        try:
            for raw in self.proc.stdout:
                f = raw.split()
                if not f or f[0] != "S":
                    continue
                t = int(f[2]) * 1e-9
                duty = float(f[3])
                v = self.supply * math.sqrt(max(0.0, duty))
                with self._lock:
                    s = self.status
                    if v > v_sat:
                        s.v_clamped += 1
                        v = v_sat
                    state = self.actuator.step(v, SAMPLE_TIME)
                    s.t, s.duty, s.voltage, s.strain = t, duty, v, state.strain
                    s.last_rx = int(f[6]) * 1e-9 if int(f[6]) >= 0 else -1.0
                    s.last_on = int(f[7]) * 1e-9 if int(f[7]) >= 0 else -1.0
                    s.resets = int(f[8])
                    lag = int(f[9]) * 1e-3
                    s.lag_max_ms = max(s.lag_max_ms, lag)
                    s.late_steps += lag > 1.0
                    s.steps += 1
                    line = self._adc_line()
                self._reply(line)
        except (OSError, ValueError) as exc:
            if not self._stopping:
                self.error = repr(exc)
        if self._stopping:
            return
        if self.error is None and self.proc.poll() not in (None, 0, -signal.SIGTERM):
            self.error = f"harness exited with {self.proc.returncode}"


def _control(bridge: Bridge, stop: threading.Event, out: queue.Queue) -> None:
    for raw in sys.stdin:
        words = raw.split()
        if not words:
            continue
        cmd, args = words[0], words[1:]
        try:
            if cmd == "sensor_fault":
                bridge.set_sensor_fault(bool(int(args[0])))
            elif cmd == "reset_midline":
                bridge.reset_midline(int(args[0]) if args else 12)
            elif cmd == "status":
                print(bridge.get_status().line(), flush=True)
                continue
            elif cmd == "quit":
                print("ok quit", flush=True)
                break
            else:
                print(f"error unknown command {cmd!r}", flush=True)
                continue
        except (IndexError, ValueError) as exc:
            print(f"error {raw.strip()!r}: {exc}", flush=True)
            continue
        print(f"ok {raw.strip()}", flush=True)
    stop.set()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sma_plant.hil",
                                 description="the reference firmware on an emulated "
                                             "ATmega328P (simavr) with the plant model")
    ap.add_argument("--link", default=None, metavar="PATH",
                    help="a symlink PATH -> the pty (the path to give the driver)")
    ap.add_argument("--supply", type=float, default=2.0, help="wire supply [V]")
    ap.add_argument("--sigma", type=float, default=200.0, help="dead load [MPa]")
    ap.add_argument("--h", type=float, default=15.0, help="convection [W/(m^2 K)]")
    ap.add_argument("--seed", type=int, default=1, help="strain noise seed (-1: random)")
    ap.add_argument("--noise-variance", type=float, default=NOISE_VARIANCE,
                    help="[strain^2] (MODEL.md 7)")
    ap.add_argument("--tap", default=None, metavar="FILE",
                    help="write every line the MCU sends to FILE")
    ap.add_argument("--rt-priority", type=int, default=50, metavar="N",
                    help="SCHED_FIFO priority of the harness and this bridge where "
                         "permitted (root), like the bring-up's graph; 0: normal")
    ap.add_argument("--control", action="store_true",
                    help="fault commands on stdin (sensor_fault 0|1, reset_midline N, "
                         "status, quit)")
    ns = ap.parse_args(argv)
    bridge = Bridge(supply=ns.supply, sigma=ns.sigma, h=ns.h,
                    seed=None if ns.seed < 0 else ns.seed, noise_variance=ns.noise_variance,
                    link=ns.link, tap=ns.tap, rt_priority=ns.rt_priority)
    _realtime(ns.rt_priority)()  # the model loop, too
    try:
        path = bridge.start()
    except firmware_build.ToolchainMissing as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(f"port {path}", flush=True)
    if ns.link:
        print(f"pty {bridge.pty}", flush=True)
    if ns.control:
        threading.Thread(target=_control, args=(bridge, stop, queue.Queue()),
                         daemon=True).start()
    try:
        while not stop.is_set() and bridge.error is None and bridge.proc.poll() is None:
            stop.wait(0.2)
    finally:
        bridge.stop()
    if bridge.error is not None:
        print(f"error: {bridge.error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
