"""sma_plant.board.emulator: the protocol on a pty, the Actuator behind it, the board-side
heartbeat fallback, fault injection, vanish / return by link path, and the CLI."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time

import pytest

serial = pytest.importorskip("serial")

from sma_plant.model import Actuator  # noqa: E402
from sma_plant.board.protocol import (  # noqa: E402
    FLAG_RESET,
    FLAG_RX_ERROR,
    FLAG_WATCHDOG,
    Ack,
    Config,
    ErrorReply,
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


class Host:
    """A minimal host side: pyserial + the parser."""

    def __init__(self, path: str) -> None:
        self.ser = serial.Serial(path, 921600, timeout=0)
        self.ser.reset_input_buffer()
        self.parser = LineParser()
        self.items: list = []

    def send(self, frame) -> None:
        self.ser.write(encode(frame))

    def pump(self, seconds: float, until=None) -> list:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            data = self.ser.read(4096)
            if data:
                self.items += self.parser.feed(data)
                if until is not None and until(self.items):
                    break
            else:
                time.sleep(0.001)
        return self.items

    def samples(self) -> list[Sample]:
        return [x for x in self.items if isinstance(x, Sample)]

    def close(self) -> None:
        self.ser.close()


BOARD_SEED = 3  # the emulator's noise seed (fixture ``board``, conftest.py)


def test_queries_errors_and_the_model_behind_the_samples(board):
    host = Host(board.path)
    try:
        host.send(Query(1))
        host.send(Ping(2))
        host.send(Config(3, "hb_ms", 80))
        host.send(Config(4, "nope", 1))
        host.send(VoltageCmd(5, -1, 1.5))  # above v_max: refused, not applied
        ping = encode(Ping(6))
        host.ser.write(ping[:-3] + (b"00" if ping[-3:-1] != b"00" else b"11") + b"\n")  # CRC
        host.ser.write(b"hello\n")
        items = host.pump(1.0, until=lambda it: sum(isinstance(x, ErrorReply)
                                                    for x in it) >= 4)
        info = next(x for x in items if isinstance(x, Info))
        assert (info.seq, info.protocol, info.period_us, info.v_max, info.hb_ms) == \
            (1, 1, 5000, 1.0, 50)
        assert any(isinstance(x, Pong) and x.seq == 2 for x in items)
        assert Ack(3, "hb_ms", 80) in items and board.heartbeat_ms == 80
        errors = {(x.seq, x.code) for x in items if isinstance(x, ErrorReply)}
        assert errors == {(4, "UNKNOWN"), (5, "RANGE"), (-1, "CRC"), (-1, "SYNTAX")}
        assert not any(isinstance(x, Rejected) for x in items)
        # commands: the samples follow the Actuator fed with the applied voltages, bitwise
        for k in range(60):
            host.send(VoltageCmd(10 + k, -1, 0.8 if k < 40 else 0.3))
            host.pump(0.005)
        host.pump(0.1)
        s = host.samples()
        assert [x.tick for x in s] == list(range(s[0].tick, s[0].tick + len(s)))
        assert s[0].tick <= 3 and not s[0].flags & FLAG_RESET  # cleared by the Query
        assert any(x.flags & FLAG_RX_ERROR for x in s)
        assert {x.voltage for x in s} >= {0.0, 0.8, 0.3}
        ref = Actuator(sigma=200.0, h=15.0, noise_seed=3)
        for _ in range(s[0].tick - 1):
            ref.step(0.0)
        for x in s:
            st = ref.step(x.voltage)
            assert x.strain == st.strain_measured
            assert x.current == (x.voltage / st.r_el if x.voltage > 0 else 0.0)
        assert board.stats().errors_sent == {"UNKNOWN": 1, "RANGE": 1, "CRC": 1, "SYNTAX": 1}
    finally:
        host.close()


def test_board_falls_back_to_zero_volts_without_heartbeat(board):
    host = Host(board.path)
    try:
        for k in range(30):  # heartbeats every 10 ms: held
            host.send(VoltageCmd(k, -1, 0.6))
            host.pump(0.01)
        held = host.samples()[-10:]
        assert all(x.voltage == 0.6 and not x.flags & FLAG_WATCHDOG for x in held)
        host.pump(0.3)  # silence
        s = host.samples()
        last = [x for x in s if x.cmd_seq == 29]  # the last command, applied from here on
        powered = [x for x in last if x.voltage == 0.6]
        # the board received it just before the first of these ticks: it holds it for
        # 50 ms = 10 ticks, then applies 0 V with the WATCHDOG flag
        assert 7 <= len(powered) <= 13, len(powered)
        after = s[s.index(powered[-1]) + 1:]
        assert len(after) > 30
        assert all(x.voltage == 0.0 and x.flags & FLAG_WATCHDOG for x in after)
        assert board.stats().watchdog_trips >= 1
        # a valid command re-arms it
        host.send(VoltageCmd(99, -1, 0.4))
        host.pump(0.05)
        assert host.samples()[-1].voltage == 0.4
    finally:
        host.close()


def test_fault_injection(board):
    host = Host(board.path)
    try:
        host.pump(0.05)
        board.garble(3)
        board.bad_checksum(2)
        host.pump(0.1)
        board.nonfinite(2)
        host.pump(0.1)
        rej = [x.reason for x in host.items if isinstance(x, Rejected)]
        assert sorted(rej) == ["checksum", "checksum", "garbled", "garbled", "garbled"]
        assert sum(math.isnan(x.strain) for x in host.samples()) == 2
        # pause: no samples, the board tick goes on
        n = len(host.samples())
        board.pause(0.2)
        host.pump(0.1)
        assert len(host.samples()) <= n + 1
        host.pump(0.25)
        s = host.samples()[n - 1:]
        gaps = [b.tick - a.tick for a, b in zip(s, s[1:]) if b.tick - a.tick > 1]
        assert len(gaps) == 1 and 30 <= gaps[0] <= 50
    finally:
        host.close()


def test_vanish_and_return_at_the_same_path(board):
    host = Host(board.path)
    old_pty = board.pty_path
    try:
        host.pump(0.05)
        back = []
        board.vanish(0.2, reset=True, on_return=back.append)
        assert not os.path.exists(board.path)
        with pytest.raises(serial.SerialException):
            host.pump(0.1)
        with pytest.raises(serial.SerialException):
            serial.Serial(board.path)
        end = time.monotonic() + 3.0
        while not back and time.monotonic() < end:
            time.sleep(0.01)
        assert back == [board.path] and os.path.islink(board.path)
        assert board.pty_path != old_pty or os.path.realpath(board.path) == board.pty_path
        host2 = Host(board.path)
        host2.pump(0.1)
        s = host2.samples()
        assert s and s[0].tick < 5 and all(x.flags & FLAG_RESET for x in s)  # restarted
        host2.send(Ping(1))  # the first valid host frame clears the reset flag
        host2.pump(0.05)
        assert not host2.samples()[-1].flags & FLAG_RESET
        assert board.stats().vanishes == 1
        host2.close()
    finally:
        host.ser.close()


def test_cli_prints_the_port_and_takes_control_lines(tmp_path):
    link = tmp_path / "emu"
    proc = subprocess.Popen([sys.executable, "-m", "sma_plant.emulator", "--link", str(link),
                             "--control", "--seed", "2"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == f"port {link}"
        assert proc.stdout.readline().startswith("pty /dev/")
        host = Host(str(link))
        host.pump(0.1)
        assert len(host.samples()) >= 10
        proc.stdin.write("garble 2\n")
        proc.stdin.flush()
        assert proc.stdout.readline().strip() == "ok garble 2"
        host.pump(0.05)
        assert sum(isinstance(x, Rejected) for x in host.items) == 2
        proc.stdin.write("bogus\nquit\n")
        proc.stdin.flush()
        assert proc.stdout.readline().startswith("error unknown command")
        assert proc.stdout.readline().strip() == "ok quit"
        assert proc.wait(5) == 0
        host.close()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
