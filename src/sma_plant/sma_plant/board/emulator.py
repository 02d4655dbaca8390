"""A device emulator of the SMA actuator board: serves the serial line protocol
(:mod:`sma_plant.board.protocol`, ``src/sma_plant/PROTOCOL.md``) on a pseudo-terminal and
runs the :class:`sma_plant.model.Actuator` behind it, for tests and for users without
hardware. No rclpy.

    python -m sma_plant.emulator [--sigma MPa] [--h W/(m^2 K)] [--seed N] [--link PATH]
        [--heartbeat-ms 50] [--garble-every N] [--bad-crc-every N] [--nonfinite-every N]
        [--control]

prints the path to give the driver (``serial_driver_node --ros-args -p port:=PATH``) on
its first stdout line, ``port <path>`` (the ``--link`` path, else the pty itself), then
serves until SIGINT / SIGTERM.

The board loop runs in its own thread on absolute deadlines (t0 + j * t_s on the monotonic
clock; if it falls behind it runs the ticks back to back, with the OVERRUN flag, so the
model's time never drifts from the wall clock). At deadline j it applies the latest valid
voltage command, steps the model over one sample time and sends the sample ``$D`` of tick
j + 1 (the voltage field is the voltage held over that step), exactly what plant_node
publishes in real time. Board-side heartbeat (PROTOCOL.md): when no valid ``$V`` arrived
for ``heartbeat_ms`` the emulator applies 0 V by itself and sets the WATCHDOG flag, until
the next valid ``$V``.

Reconnects by path: a pseudo-terminal cannot be reopened at the same path once closed, so
with ``link=PATH`` (``--link``) the emulator keeps a symbolic link PATH -> /dev/pts/N; a
*vanish* closes the pty and removes the link (the driver's reads fail, its reopen attempts
find no device); on return a new pty is opened and the link re-pointed at it atomically,
so a driver that reopens PATH finds the board again. The model keeps running while the
device is away (the wire does not stop being physical), at 0 V after the heartbeat
timeout.

Faults for tests (methods of :class:`BoardEmulator`, and lines on stdin with
``--control``: ``garble N``, ``badcrc N``, ``nan N``, ``pause S``, ``vanish S [reset]``,
``quit``; each answered with ``ok <line>`` on stdout, a vanish also with ``back <path>``;
``status`` answers ``status tick=.. voltage=.. fallback=0|1 fallback_since=.. last_valid=..
watchdog_trips=..``, times in s on the system's monotonic clock):
garbled lines (no ``$`` or truncated frames) between samples, samples with a wrong
checksum, samples whose strain is ``nan`` with a valid checksum, a pause of the sample
stream (ticks go on: the host sees a gap), and a vanish of the device (optionally with a
board reset: the tick restarts at 0, with the RESET flag until the host's first
valid frame).
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import random
import select
import signal
import sys
import threading
import time
import tty
from dataclasses import dataclass, field

from sma_plant.model import NOISE_VARIANCE, Actuator, Parameters
from sma_plant.board.protocol import (
    DEFAULT_HEARTBEAT_MS,
    FLAG_OVERRUN,
    FLAG_RESET,
    FLAG_RX_ERROR,
    FLAG_WATCHDOG,
    PROTOCOL_VERSION,
    Ack,
    Config,
    ErrorReply,
    Frame,
    Info,
    LineParser,
    Ping,
    Pong,
    Query,
    Rejected,
    Sample,
    VoltageCmd,
    encode,
)
from sma_plant.board.protocol import CONFIG_KEYS as _CONFIG_KEYS

BOARD_ID = "sma-emulator"
FIRMWARE = "emu-1.0"
_TX_LIMIT = 8192  # bytes buffered towards a slow reader before lines are dropped
_REJECT_CODES = {"checksum": "CRC", "garbled": "SYNTAX", "unknown": "UNKNOWN",
                 "overflow": "OVERFLOW"}


@dataclass
class EmulatorStats:
    """Counters of the board (read with :meth:`BoardEmulator.stats`)."""

    ticks: int = 0  # board ticks run (model steps)
    samples_sent: int = 0
    commands: int = 0  # valid V frames
    frames_rx: int = 0  # valid host frames of any type
    errors_sent: dict[str, int] = field(default_factory=dict)
    watchdog_trips: int = 0  # rising edges of the heartbeat fallback
    overruns: int = 0
    tx_dropped: int = 0  # lines dropped because nobody read the pty
    vanishes: int = 0
    injected: dict[str, int] = field(default_factory=dict)


class BoardEmulator:
    """The emulated board (module docstring). ``start()`` returns the path to open."""

    def __init__(self, sigma: float = 200.0, h: float = 15.0, seed: int | None = 1,
                 params: Parameters | None = None, coated: bool = True,
                 t_inf: float = 25.0, noise_variance: float = NOISE_VARIANCE,
                 sample_time: float = 0.005, heartbeat_ms: int = DEFAULT_HEARTBEAT_MS,
                 v_max: float | None = None, link: str | None = None,
                 fault_seed: int = 12345) -> None:
        self.params = params or Parameters.thesis()
        self.actuator = Actuator(self.params, sigma=sigma, h=h, coated=coated, t_inf=t_inf,
                                 noise=noise_variance > 0.0, noise_seed=seed,
                                 noise_variance=noise_variance)
        if not sample_time > 0.0:
            raise ValueError("sample_time must be > 0 s")
        lo, hi = _CONFIG_KEYS["hb_ms"]
        if not lo <= int(heartbeat_ms) <= hi:
            raise ValueError(f"heartbeat_ms must be in {lo}..{hi}")
        self.dt = float(sample_time)
        self.period_ns = int(round(sample_time * 1e9))
        self.heartbeat_ms = int(heartbeat_ms)
        self.v_max = float(self.params.V_SAT if v_max is None else v_max)
        self.link = link
        self._rng = random.Random(fault_seed)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._master: int | None = None
        self._slave: int | None = None
        self.pty_path: str | None = None
        self._tx = bytearray()
        self._parser = LineParser()
        # board state
        self.tick = 0  # board tick of the latest sample
        self.voltage_cmd = 0.0  # latest valid command [V]
        self.cmd_seq = -1
        self._last_valid_ns: int | None = None
        self._fallback = True  # no heartbeat yet: 0 V
        self.fallback_since_ns: int | None = None  # monotonic ns of the latest fallback
        self.voltage_applied = 0.0  # over the latest tick [V]
        self._rx_error = False
        self._reset_flag = True  # from power-up until the first valid host frame
        self.streaming = True
        self.calibration: dict[str, int] = {}  # $C cal* values received
        # faults
        self._pending = {"garble": 0, "badcrc": 0, "nan": 0}
        self.every = {"garble": 0, "badcrc": 0, "nan": 0}
        self._pause_until_ns = 0
        self._away_until_ns = 0
        self._reset_on_return = False
        self._on_return = None
        self._s = EmulatorStats()
        self.error: BaseException | None = None

    # ---- the pty -----------------------------------------------------------------------
    def _open_pty(self) -> str:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line discipline: a plain byte pipe
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.pty_path = os.ttyname(slave)
        self._tx.clear()
        self._parser.reset()
        if self.link:
            tmp = f"{self.link}.{os.getpid()}.tmp"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.pty_path, tmp)
            os.replace(tmp, self.link)  # atomic re-point
        return self.path

    def _close_pty(self) -> None:
        if self.link:
            try:
                if os.path.islink(self.link):
                    os.unlink(self.link)
            except OSError:
                pass
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    @property
    def path(self) -> str:
        """What the driver opens: the link when there is one, else the pty."""
        return self.link or self.pty_path or ""

    # ---- life cycle ----------------------------------------------------------------------
    def start(self) -> str:
        path = self._open_pty()
        self._thread = threading.Thread(target=self._run, name="board", daemon=True)
        self._thread.start()
        return path

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(2.0)
        with self._lock:
            self._close_pty()

    def __enter__(self) -> BoardEmulator:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # ---- faults ------------------------------------------------------------------------
    def garble(self, n: int = 1) -> None:
        """Send ``n`` garbled lines (one after each of the next n samples)."""
        with self._lock:
            self._pending["garble"] += int(n)

    def bad_checksum(self, n: int = 1) -> None:
        """Send the next ``n`` samples with a wrong checksum."""
        with self._lock:
            self._pending["badcrc"] += int(n)

    def nonfinite(self, n: int = 1) -> None:
        """Send the next ``n`` samples with strain = nan (valid checksum, no flag)."""
        with self._lock:
            self._pending["nan"] += int(n)

    def pause(self, seconds: float) -> None:
        """Send no samples for ``seconds`` (the board keeps ticking)."""
        with self._lock:
            self._pause_until_ns = time.monotonic_ns() + int(seconds * 1e9)

    def vanish(self, seconds: float, reset: bool = False, on_return=None) -> None:
        """Close the pty (and remove the link) now, come back on a new pty after
        ``seconds``; with ``reset`` the board restarts its tick at 0 (RESET flag).
        ``on_return(path)`` is called from the board thread when it is back."""
        with self._lock:
            self._close_pty()
            self._s.vanishes += 1
            self._away_until_ns = time.monotonic_ns() + int(seconds * 1e9)
            self._reset_on_return = reset
            self._on_return = on_return

    @property
    def away(self) -> bool:
        return self._master is None

    def status(self) -> dict[str, float | int]:
        """The board's state now: tick, voltage held over the latest tick [V], heartbeat
        fallback active (0/1), monotonic times [s] of the fallback's start and of the last
        valid V (-1: never), fallback trips."""
        with self._lock:
            def sec(ns: int | None) -> float:
                return ns * 1e-9 if ns is not None else -1.0

            return {"tick": self.tick, "voltage": self.voltage_applied,
                    "fallback": int(self._fallback),
                    "fallback_since": sec(self.fallback_since_ns),
                    "last_valid": sec(self._last_valid_ns),
                    "watchdog_trips": self._s.watchdog_trips}

    def stats(self) -> EmulatorStats:
        with self._lock:
            s = self._s
            return EmulatorStats(s.ticks, s.samples_sent, s.commands, s.frames_rx,
                                 dict(s.errors_sent), s.watchdog_trips, s.overruns,
                                 s.tx_dropped, s.vanishes, dict(s.injected))

    # ---- the loop ------------------------------------------------------------------------
    def _run(self) -> None:
        try:
            t0 = time.monotonic_ns() + self.period_ns
            j = 0
            while not self._stop.is_set():
                deadline = t0 + j * self.period_ns
                self._serve_until(deadline)
                if self._stop.is_set():
                    break
                lateness = time.monotonic_ns() - deadline
                with self._lock:
                    self._tick(overrun=lateness > self.period_ns // 2)
                j += 1
        except BaseException as exc:  # reported to the owner (CLI: exit code 1)
            self.error = exc
            raise

    def _serve_until(self, deadline: int) -> None:
        """Read and answer host frames until the monotonic ``deadline`` [ns]."""
        first = True
        while not self._stop.is_set():
            left = deadline - time.monotonic_ns()
            if left <= 0:
                if not first:
                    return
                left = 0  # late: still read what arrived, so a heartbeat is not missed
            first = False
            fd = self._master
            if fd is None or self._tx:
                wr = [fd] if fd is not None and self._tx else []
            else:
                wr = []
            try:
                r, w, _ = select.select([fd] if fd is not None else [], wr, [],
                                        min(left * 1e-9, 0.05))
            except (OSError, ValueError):  # fd closed by vanish() from another thread
                time.sleep(min(left * 1e-9, 0.001))
                continue
            with self._lock:
                if fd != self._master:
                    continue
                if w:
                    self._flush()
                if r:
                    try:
                        data = os.read(fd, 4096)
                    except BlockingIOError:
                        continue
                    except OSError as exc:
                        if exc.errno == errno.EIO:  # no reader on the slave side
                            time.sleep(0.001)
                            continue
                        raise
                    for item in self._parser.feed(data):
                        self._handle(item)

    def _handle(self, item: Frame | Rejected) -> None:
        if isinstance(item, Rejected):
            self._rx_error = True
            self._error(-1, _REJECT_CODES.get(item.reason, "SYNTAX"), item.reason)
            return
        self._s.frames_rx += 1
        self._reset_flag = False  # the host has seen the board since its reset
        if isinstance(item, VoltageCmd):
            v = item.volts
            if not (math.isfinite(v) and 0.0 <= v <= self.v_max):
                self._rx_error = True
                self._error(item.seq, "RANGE", f"volts {v:g} outside 0..{self.v_max:g}")
                return
            self.voltage_cmd = v
            self.cmd_seq = item.seq
            self._last_valid_ns = time.monotonic_ns()
            self._s.commands += 1
        elif isinstance(item, Ping):
            self._send(Pong(item.seq, self.tick))
        elif isinstance(item, Query):
            self._send(Info(item.seq, PROTOCOL_VERSION, BOARD_ID, FIRMWARE,
                            int(round(self.dt * 1e6)), self.v_max, self.heartbeat_ms))
        elif isinstance(item, Config):
            rng = _CONFIG_KEYS.get(item.key)
            if rng is None:
                self._error(item.seq, "UNKNOWN", f"config key {item.key}")
            elif not rng[0] <= item.value <= rng[1]:
                self._error(item.seq, "RANGE", f"{item.key} outside {rng[0]}..{rng[1]}")
            else:
                if item.key == "hb_ms":
                    self.heartbeat_ms = item.value
                elif item.key == "stream":
                    self.streaming = bool(item.value)
                else:  # calibration: kept and echoed (the model's strain needs none)
                    self.calibration[item.key] = item.value
                self._send(Ack(item.seq, item.key, item.value))
        else:  # a board frame sent to the board
            self._error(-1, "UNKNOWN", f"{item.TYPE} is not a host frame")

    def _error(self, seq: int, code: str, text: str) -> None:
        self._s.errors_sent[code] = self._s.errors_sent.get(code, 0) + 1
        self._send(ErrorReply(seq, code, text[:64]))

    def _tick(self, overrun: bool) -> None:
        now = time.monotonic_ns()
        if self._master is None and self._away_until_ns and now >= self._away_until_ns:
            self._away_until_ns = 0
            if self._reset_on_return:
                self.tick = -1  # the next sample is tick 0
                self._reset_flag = True
                self.cmd_seq = -1
            self._open_pty()
            if self._on_return is not None:
                self._on_return(self.path)
        # board-side heartbeat: 0 V when no valid V within heartbeat_ms
        hb_ns = self.heartbeat_ms * 1_000_000
        fallback = self._last_valid_ns is None or now - self._last_valid_ns > hb_ns
        if fallback and not self._fallback:
            self._s.watchdog_trips += 1
            self.fallback_since_ns = now
        self._fallback = fallback
        voltage = 0.0 if fallback else self.voltage_cmd
        self.voltage_applied = voltage
        state = self.actuator.step(voltage, self.dt)
        self.tick += 1
        self._s.ticks += 1
        if overrun:
            self._s.overruns += 1
        flags = ((FLAG_WATCHDOG if fallback else 0) | (FLAG_RX_ERROR if self._rx_error else 0)
                 | (FLAG_OVERRUN if overrun else 0) | (FLAG_RESET if self._reset_flag else 0))
        current = voltage / state.r_el if voltage > 0.0 else 0.0
        if self._master is None or not self.streaming or now < self._pause_until_ns:
            return
        strain = state.strain_measured
        if self._take("nan"):
            strain = math.nan
        line = encode(Sample(self.tick, strain, current, voltage, flags, self.cmd_seq))
        if self._take("badcrc"):
            line = self._corrupt_crc(line)
        self._write(line)
        self._s.samples_sent += 1
        self._rx_error = False
        if self._take("garble"):
            self._write(self._garbage(line))

    def _take(self, kind: str) -> bool:
        """Whether a fault of ``kind`` is injected into this sample."""
        hit = False
        if self._pending[kind] > 0:
            self._pending[kind] -= 1
            hit = True
        elif self.every[kind] > 0 and self.tick % self.every[kind] == 0:
            hit = True
        if hit:
            self._s.injected[kind] = self._s.injected.get(kind, 0) + 1
        return hit

    @staticmethod
    def _corrupt_crc(line: bytes) -> bytes:
        star = line.rindex(b"*")
        crc = int(line[star + 1:star + 3], 16) ^ 0x5A
        return line[:star + 1] + f"{crc:02X}".encode() + b"\n"

    def _garbage(self, line: bytes) -> bytes:
        """One line the host must reject as garbled: a truncated frame or random bytes
        without '$' (never empty, never a valid frame)."""
        if self._rng.random() < 0.5:
            cut = self._rng.randrange(2, max(3, line.index(b"*")))
            return line[:cut] + b"\n"
        allowed = [b for b in range(256) if b not in (0x0A, 0x0D, 0x24)]
        n = self._rng.randrange(4, 40)
        return bytes(self._rng.choice(allowed) for _ in range(n)) + b"\n"

    # ---- output ------------------------------------------------------------------------
    def _send(self, frame: Frame) -> None:
        self._write(encode(frame))

    def _write(self, line: bytes) -> None:
        if self._master is None:
            return
        if len(self._tx) + len(line) > _TX_LIMIT:
            self._s.tx_dropped += 1
            return
        self._tx += line
        self._flush()

    def _flush(self) -> None:
        if self._master is None or not self._tx:
            return
        try:
            n = os.write(self._master, self._tx)
        except BlockingIOError:
            return
        except OSError as exc:
            if exc.errno == errno.EIO:
                self._tx.clear()
                return
            raise
        del self._tx[:n]


# -------------------------------------------------------------------------------------
# Command line


def _control(emu: BoardEmulator, stop: threading.Event) -> None:
    """Fault commands from stdin (``--control``), one per line."""
    for raw in sys.stdin:
        words = raw.split()
        if not words:
            continue
        cmd, args = words[0], words[1:]
        try:
            if cmd == "garble":
                emu.garble(int(args[0]) if args else 1)
            elif cmd == "badcrc":
                emu.bad_checksum(int(args[0]) if args else 1)
            elif cmd == "nan":
                emu.nonfinite(int(args[0]) if args else 1)
            elif cmd == "pause":
                emu.pause(float(args[0]))
            elif cmd == "vanish":
                emu.vanish(float(args[0]), reset="reset" in args[1:],
                           on_return=lambda p: print(f"back {p}", flush=True))
            elif cmd == "status":
                print("status " + " ".join(f"{k}={v}" for k, v in emu.status().items()),
                      flush=True)
                continue
            elif cmd == "quit":
                print("ok quit", flush=True)
                stop.set()
                return
            else:
                print(f"error unknown command {cmd!r}", flush=True)
                continue
        except (IndexError, ValueError) as exc:
            print(f"error {raw.strip()!r}: {exc}", flush=True)
            continue
        print(f"ok {raw.strip()}", flush=True)
    stop.set()  # stdin closed: the test harness is gone


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sma_plant.emulator",
                                 description="SMA actuator board emulator on a pty "
                                             "(protocol: src/sma_plant/PROTOCOL.md)")
    ap.add_argument("--sigma", type=float, default=200.0, help="dead load [MPa]")
    ap.add_argument("--h", type=float, default=15.0, help="convection [W/(m^2 K)]")
    ap.add_argument("--seed", type=int, default=1, help="strain noise seed (-1: random)")
    ap.add_argument("--noise-variance", type=float, default=NOISE_VARIANCE,
                    help="[strain^2] (MODEL.md 7)")
    ap.add_argument("--naked", action="store_true", help="wire without coating")
    ap.add_argument("--t-inf", type=float, default=25.0, help="ambient [degC]")
    ap.add_argument("--parameter-set", choices=("thesis", "dsc"), default="thesis")
    ap.add_argument("--heartbeat-ms", type=int, default=DEFAULT_HEARTBEAT_MS,
                    help="board-side fallback to 0 V after this long without a valid V")
    ap.add_argument("--link", default=None, metavar="PATH",
                    help="keep a symlink PATH -> the pty (re-pointed after a vanish); "
                         "the path to give the driver")
    ap.add_argument("--garble-every", type=int, default=0, metavar="N",
                    help="a garbled line after every N-th sample")
    ap.add_argument("--bad-crc-every", type=int, default=0, metavar="N",
                    help="every N-th sample with a wrong checksum")
    ap.add_argument("--nonfinite-every", type=int, default=0, metavar="N",
                    help="every N-th sample with strain = nan")
    ap.add_argument("--control", action="store_true",
                    help="read fault commands from stdin (garble N, badcrc N, nan N, "
                         "pause S, vanish S [reset], status, quit)")
    ns = ap.parse_args(argv)
    try:
        emu = BoardEmulator(sigma=ns.sigma, h=ns.h, seed=None if ns.seed < 0 else ns.seed,
                            params=Parameters.named(ns.parameter_set), coated=not ns.naked,
                            t_inf=ns.t_inf, noise_variance=ns.noise_variance,
                            heartbeat_ms=ns.heartbeat_ms, link=ns.link)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    emu.every.update(garble=ns.garble_every, badcrc=ns.bad_crc_every,
                     nan=ns.nonfinite_every)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    path = emu.start()
    print(f"port {path}", flush=True)
    if ns.link:
        print(f"pty {emu.pty_path}", flush=True)
    if ns.control:
        threading.Thread(target=_control, args=(emu, stop), daemon=True).start()
    try:
        while not stop.is_set() and emu.error is None:
            stop.wait(0.2)
    finally:
        emu.stop()
    if emu.error is not None:
        print(f"error: board loop failed: {emu.error!r}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
