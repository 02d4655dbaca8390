"""Hardware in the loop, the board's faults: the reference firmware, unmodified, on
simavr's emulated ATmega328P (``python -m sma_plant.hil --control``, its own process:
the harness paced to real time, the plant model behind the PWM and the ADC), first with
this test as the host on the board's pty, then with serial_driver_node (real processes):

* replies: $I with the board's v_max, period and heartbeat, $K, $A to the calibration;
* garbled, checksum-failing, over-long, out-of-range and non-finite commands are refused
  with $E (the right code) and are no heartbeat: the gate is never driven;
* a valid V drives the gate at duty (V / V_supply)^2, and when the host goes silent the
  gate is off within 50 ms (emulated time) of the last line it received;
* sensor fault (the bridge drives ADC0 to 0 V, as a broken lead with the wiring's
  pull-down does): samples carry ``nan`` and SENSOR_FAULT; the driver rejects them;
* the MCU reset in the middle of a line it sends: the driver resynchronises (the cut
  line is discarded, the board's RESET flag is counted, samples go on; the calibration
  survives in EEPROM);
* the driver killed (SIGKILL): the board's heartbeat switches the gate off within 50 ms
  (emulated time) of the last command it received.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("serial")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_hardware_faults import (  # noqa: E402
    Emulator,
    Listener,
    Proc,
    _fake_controller,
    _steady_at,
)

from sma_plant.board import firmware_build  # noqa: E402
from sma_plant.board.hil import SENSOR_GAIN, SENSOR_V0, calibration  # noqa: E402
from sma_plant.board.protocol import (  # noqa: E402
    FLAG_RESET,
    FLAG_SENSOR_FAULT,
    FLAG_WATCHDOG,
    Ack,
    Config,
    ErrorReply,
    Info,
    LineParser,
    Ping,
    Pong,
    Query,
    Sample,
    VoltageCmd,
    crc8,
    encode,
)

DEADLINE_S = 0.050
SUPPLY = 2.0
DRIVER = "plant: serial driver"


class Board(Emulator):
    """``python -m sma_plant.hil --control``: the same line protocol on stdin/stdout as the
    board emulator's (test_hardware_faults.Emulator)."""

    module = "sma_plant.hil"
    name = "hil bridge"

    def __init__(self, link: Path, tap: Path) -> None:
        super().__init__(link, "--supply", str(SUPPLY), "--tap", str(tap), "--seed", "4")
        self.tap = tap


class Host:
    """This test as the host on the board's pty."""

    def __init__(self, path: str) -> None:
        import serial

        self.ser = serial.Serial(path, 500000, timeout=0, exclusive=True)
        self.ser.reset_input_buffer()
        self.parser = LineParser()
        self.items: list = []

    def send(self, frame) -> None:
        self.ser.write(encode(frame))

    def raw(self, data: bytes) -> None:
        self.ser.write(data)

    def pump(self, seconds: float, until=None) -> list:
        end = time.monotonic() + seconds
        start = len(self.items)
        while time.monotonic() < end:
            self.items += self.parser.feed(self.ser.read(4096))
            if until is not None and until(self.items[start:]):
                break
            time.sleep(0.002)
        return self.items[start:]

    def close(self) -> None:
        self.ser.close()


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    try:
        firmware_build.build_firmware()
        firmware_build.build_harness()
    except firmware_build.ToolchainMissing as exc:
        pytest.skip(f"hardware-in-the-loop test needs the AVR toolchain and simavr: {exc}")
    d = tmp_path_factory.mktemp("hil")
    b = Board(d / "board", d / "tap.txt")
    b.log_dir = d
    _calibrate(b)
    yield b
    b.stop()


def _calibrate(board: Board) -> None:
    """Store this bridge's sensor calibration in the board's EEPROM (each test may run
    alone: the driver does not send one, and the firmware's default points are not this
    sensor's). Sends no voltage: the board stays at 0 V, its watchdog flag set."""
    host = Host(board.path)
    try:
        host.pump(0.3)
        for i, (key, value) in enumerate(calibration()):
            host.send(Config(100 + i, key, value))
        items = host.pump(2.0, until=lambda it: sum(isinstance(x, Ack) for x in it) >= 2)
        acked = {(x.key, x.value) for x in items if isinstance(x, Ack)}
        assert acked == set(calibration()), f"calibration not acknowledged: {items[-5:]}"
    finally:
        host.close()


def _samples(items) -> list[Sample]:
    return [x for x in items if isinstance(x, Sample)]


def test_board_replies_refuses_bad_commands_and_falls_back(board):
    host = Host(board.path)
    try:
        host.pump(0.3)
        host.send(Query(1))
        host.send(Ping(2))
        for i, (key, value) in enumerate(calibration()):
            host.send(Config(3 + i, key, value))
        items = host.pump(2.0, until=lambda it: sum(isinstance(x, Ack) for x in it) >= 2)
        info = next(x for x in items if isinstance(x, Info))
        assert (info.protocol, info.board, info.period_us, info.v_max, info.hb_ms) == \
            (1, "uno-atmega328p", 5000, 1.0, 50)
        assert any(isinstance(x, Pong) and x.seq == 2 for x in items)
        assert {(x.key, x.value) for x in items if isinstance(x, Ack)} == set(calibration())
        # the samples' strain is the model's through the sensor, the ADC and the
        # calibration (one ADC step is 5/1024 V = 1.1e-4 strain; plus the model's noise)
        time.sleep(0.1)
        st = board.status()
        s = _samples(host.pump(0.05))[-1]
        assert abs(s.strain - st["strain"]) < 1e-3, (s, st)
        assert s.flags & FLAG_WATCHDOG and s.voltage == 0.0  # no V since power-up

        # refused commands: each with its E, none a heartbeat
        v = encode(VoltageCmd(20, -1, 0.5))
        bad_crc = v[:-3] + f"{crc8(v[1:-4]) ^ 0x55:02X}".encode() + b"\n"

        def frame(payload: bytes) -> bytes:
            return b"$" + payload + b"*" + f"{crc8(payload):02X}".encode() + b"\n"

        # one bad frame every 20 ms (a host, not a flood: the board's 256-byte transmit
        # buffer drops whole lines rather than block when replies pile up)
        bad = [b"hello board\n",                      # SYNTAX (no $)
               bad_crc,                               # CRC
               frame(b"V,21,-1,1.500000"),            # RANGE: above v_max
               frame(b"V,22,-1,nan"),                 # RANGE: non-finite
               frame(b"V,23,-1,inf"),                 # RANGE
               frame(b"V,24,-1,-0.100000"),           # RANGE: negative
               frame(b"V,25,-1,0.5x"),                # SYNTAX: field syntax
               frame(b"X,26"),                        # UNKNOWN type
               b"$" + b"V" * 200 + b"\n",              # OVERFLOW
               frame(b"C,27,hb_ms,5"),                # RANGE
               frame(b"C,28,nope,1")]                 # UNKNOWN key
        n0 = len(host.items)
        for line in bad:
            host.raw(line)
            host.pump(0.02)
        host.pump(0.3)
        items = host.items[n0:]
        errors = [(x.seq, x.code) for x in items if isinstance(x, ErrorReply)]
        assert errors == [(-1, "SYNTAX"), (-1, "CRC"), (21, "RANGE"), (22, "RANGE"),
                          (23, "RANGE"), (24, "RANGE"), (-1, "SYNTAX"), (-1, "UNKNOWN"),
                          (-1, "OVERFLOW"), (27, "RANGE"), (28, "UNKNOWN")], errors
        texts = [x.text for x in items if isinstance(x, ErrorReply)]
        assert texts[2] == "volts 1.5 outside 0..1" and texts[3] == "volts nan outside 0..1"
        host.pump(0.1)
        st = board.status()
        assert st["last_on"] == -1.0, "a refused command drove the gate"
        assert all(s.flags & FLAG_WATCHDOG and s.voltage == 0.0
                   for s in _samples(host.items))

        # valid commands: the gate at duty (V / V_supply)^2, the sample's voltage
        t_end = time.monotonic() + 0.6
        seq = 30
        statuses = []
        while time.monotonic() < t_end:
            host.send(VoltageCmd(seq, -1, 0.5))
            seq += 1
            host.pump(0.005)
            if seq % 20 == 0:
                statuses.append(board.status())
        assert any(abs(st["duty"] - (0.5 / SUPPLY) ** 2) < 0.002
                   and abs(st["voltage"] - 0.5) < 0.005 for st in statuses), statuses
        # (on a loaded machine this process may miss its 5 ms now and then: the board's
        # heartbeat then cuts a tick, as it must; most ticks are full)
        on = [s for s in _samples(host.items)[-40:] if s.cmd_seq >= 30]
        full = [s for s in on if s.voltage == 0.5 and not s.flags & FLAG_WATCHDOG]
        assert len(full) >= 0.75 * len(on) and len(on) >= 30, on
        # V / R_el of a ~0.3 ohm wire (the current follows the duty a step or so late:
        # the first tick after a cut still shows the cut one)
        currents = sorted(s.current for s in full)
        assert currents[len(currents) // 2] > 1.0, currents
        # silence: the gate is off within 50 ms of emulated time after the last line
        time.sleep(0.3)
        st = board.status()
        delay = st["last_on"] - st["last_rx"]
        print(f"firmware: gate off {delay * 1e3:.2f} ms (emulated) after the last command")
        assert 0.0 < delay <= DEADLINE_S
        assert st["duty"] == 0.0
        after = _samples(host.pump(0.1))[-10:]  # the newest (older ones were buffered)
        assert after and all(s.flags & FLAG_WATCHDOG and s.voltage == 0.0 for s in after)

        # sensor fault: nan and SENSOR_FAULT, then back
        board.command("sensor_fault 1")
        faulty = _samples(host.pump(0.3))[-20:]
        assert all(math.isnan(s.strain) and s.flags & FLAG_SENSOR_FAULT for s in faulty)
        assert "nan," in board.tap.read_text().splitlines()[-1]
        board.command("sensor_fault 0")
        back = _samples(host.pump(0.2))[-10:]
        assert all(math.isfinite(s.strain) and not s.flags & FLAG_SENSOR_FAULT
                   for s in back)
        assert SENSOR_V0 + SENSOR_GAIN * back[-1].strain < 5.0
    finally:
        host.close()


def test_driver_resync_after_reset_sensor_fault_and_death(board, ros2run):
    lst = Listener()
    log_dir = board.log_dir
    driver = Proc("driver", [ros2run.resolve("sma_plant", "serial_driver_node"),
                             "--ros-args", "-p", f"port:={board.path}",
                             "-p", "baudrate:=500000"], log_dir)
    ctrl = _fake_controller(log_dir, 0.7, "controller_hil")
    try:
        _steady_at(lst, 0.7, 40, 30.0, "the emulated board applying the controller's 0.7 V")
        # the gate's duty gives the model 0.7 V (a step may be partial when the loaded
        # machine starves the driver for a moment: wait for a full one)
        lst.wait(lambda: abs(board.status()["voltage"] - 0.7) < 0.007, 5.0,
                 "the model driven at 0.7 V by the gate's duty")

        def diag(after: float) -> dict[str, str]:
            lst.wait(lambda: lst.status(DRIVER, after) is not None, 3.0, "diagnostics")
            return lst.status(DRIVER)[3]

        d0 = diag(time.monotonic())
        # sensor fault: rejected by the driver, nothing published meanwhile
        t_fault = time.monotonic()
        board.command("sensor_fault 1")
        time.sleep(0.3)
        board.command("sensor_fault 0")
        t_back = time.monotonic()
        lst.wait(lambda: lst.strain_since(t_back + 0.1), 3.0, "samples after the fault")
        d1 = diag(t_back + 0.2)
        rejected = int(d1.get("rejected_sensor_fault", 0)) - \
            int(d0.get("rejected_sensor_fault", 0))
        assert rejected >= 40, d1
        during = [m for t, m in lst.strain_since(t_fault + 0.05) if t < t_fault + 0.3]
        assert not during, f"{len(during)} samples published during the sensor fault"
        assert all(math.isfinite(m.strain) for _, m in lst.strain_since(t_fault))

        # reset mid-line: the MCU restarts while sending a line
        resets0 = int(d1.get("board_resets", 0))
        last_tick = lst.strain[-1][1].tick
        t_reset = time.monotonic()
        board.command("reset_midline 12")
        lst.wait(lambda: board.status()["resets"] == 1, 3.0, "the MCU reset")
        _steady_at(lst, 0.7, 40, 10.0, "0.7 V again after the reset")
        d2 = diag(time.monotonic())
        assert d2["link"] == "connected"
        if int(d2.get("reconnects", 0)) == int(d1.get("reconnects", 0)):
            # the link stayed up: the driver saw the cut line and the RESET flag
            assert int(d2.get("board_resets", 0)) == resets0 + 1, d2
            assert int(d2.get("rejected_garbled", 0)) >= \
                int(d1.get("rejected_garbled", 0)) + 1
        else:  # a loaded machine starved the pty: the driver reopened it (and then missed
            # the samples flagged RESET, cleared by its first frame); the MCU's side below
            print(f"note: the driver reconnected during the reset test: {d2}")
        after = [m for _, m in lst.strain_since(t_reset)]
        ticks = [m.tick for m in after]
        assert ticks == sorted(ticks) and ticks[0] > last_tick
        # the calibration came back from EEPROM: the strain is still the model's
        time.sleep(0.05)
        st = board.status()
        assert abs(lst.strain[-1][1].strain - st["strain"]) < 1.5e-3
        # the MCU's own output: a cut line, then the tick restarting with RESET flagged
        tap = [ln.split(" ", 1)[1] for ln in board.tap.read_text().splitlines()]
        cut = [ln for ln in tap if ln.count("$") > 1 or "*" not in ln]
        assert cut, "no line cut by the reset"
        d_lines = ["$" + ln.rsplit("$", 1)[1] for ln in tap if "$D," in ln]  # last frame
        ticks_mcu = [int(ln.split(",")[1]) for ln in d_lines]
        back = [i for i in range(1, len(ticks_mcu)) if ticks_mcu[i] < ticks_mcu[i - 1]]
        assert back and ticks_mcu[back[0]] == 1, "the tick did not restart"
        assert int(d_lines[back[0]].split(",")[5], 16) & FLAG_RESET

        # the driver killed: the board's heartbeat, not the host, switches the gate off
        os.kill(driver.proc.pid, signal.SIGKILL)
        driver.proc.wait()
        time.sleep(0.4)
        st = board.status()
        delay = st["last_on"] - st["last_rx"]
        print(f"driver killed: gate off {delay * 1e3:.2f} ms (emulated) after the last "
              "command the board received")
        assert st["duty"] == 0.0
        assert 0.0 < delay <= DEADLINE_S
    except AssertionError:
        for p in (driver, ctrl):
            print(f"--- {p.name}\n{p.tail()}")
        raise
    finally:
        ctrl.stop()
        driver.stop()
        lst.close()
