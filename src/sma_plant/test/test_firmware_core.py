"""The board firmware's portable core (src/sma_plant/firmware/core), compiled with the
host C compiler: its own unit tests (test/test_core.c) and cross-checks against the
Python implementation of the protocol (sma_plant.board.protocol) on the same inputs:
CRC-8, number formatting, number parsing and host frame decoding. Also the AVR build
and its flash / RAM budget (flash < 24 KB, RAM < 1.5 KB)."""

from __future__ import annotations

import math
import random
import re
import struct
import subprocess

import pytest

from sma_plant.board import firmware_build, protocol as serial_protocol
from sma_plant.board.protocol import (
    Config,
    Ping,
    ProtocolError,
    Query,
    VoltageCmd,
    crc8,
    decode,
    encode,
)


@pytest.fixture(scope="module")
def core_bin():
    try:
        return firmware_build.build_host_tests()
    except firmware_build.ToolchainMissing as exc:
        pytest.skip(f"firmware host tests need a C compiler: {exc}")


def _filter(binary, mode: str, lines: list[str], *args: str) -> list[str]:
    proc = subprocess.run([str(binary), mode, *args], input="".join(x + "\n" for x in lines),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout.splitlines()
    assert len(out) == len(lines)
    return out


def f32(x: float) -> float:
    """x rounded to float32 (the AVR's float): beyond its range +-inf."""
    if math.isfinite(x) and abs(x) >= 3.4028235677973366e38 * (1 + 2 ** -25):
        return math.copysign(math.inf, x)
    return struct.unpack("f", struct.pack("f", x))[0]


def test_c_unit_tests_pass(core_bin):
    proc = subprocess.run([str(core_bin)], capture_output=True, text=True, timeout=120)
    print(proc.stdout, proc.stderr)
    assert proc.returncode == 0, proc.stderr
    m = re.search(r"(\d+) checks, 0 failed", proc.stdout)
    assert m and int(m.group(1)) > 100


def test_crc_matches_python(core_bin):
    rng = random.Random(17)
    chars = "".join(chr(c) for c in range(0x20, 0x7F) if c not in (0x24, 0x2A))
    payloads = ["123456789", "H,1", "D,12,0.0412,2.5,0.8,01,7"] + [
        "".join(rng.choice(chars) for _ in range(rng.randrange(1, 150))) for _ in range(500)]
    out = _filter(core_bin, "crc", payloads)
    assert out == [f"{crc8(p.encode()):02X}" for p in payloads]


def test_formatting_reads_back_in_python(core_bin):
    rng = random.Random(3)
    values = [f32(v) for v in [0.0, 0.0412, 0.8, 1.0, -1.5, 2.5e-7, 123.456, 1e6, 3e20]
              + [rng.uniform(-1, 1) for _ in range(300)]
              + [rng.uniform(0, 0.1) for _ in range(300)]
              + [10 ** rng.uniform(-8, 12) for _ in range(200)]]
    lines = [repr(v) for v in values] + ["nan", "inf", "-inf"]
    for dec in ("6", "4"):
        out = _filter(core_bin, "fmt", lines, dec)
        for text, v, s in zip(out, values, lines):
            assert serial_protocol._FLOAT_RE.match(text), text  # a valid protocol float
            got = float(text)
            # 6 (4) decimals of a float32, or fewer; beyond 4e9 d.dddddde<N> (repeated
            # float divisions: ~1e-6 relative, values no sample line carries)
            rel = 1e-5 if "e" in text else 2e-7
            assert abs(got - v) <= 0.5 * 10 ** -int(dec) + rel * abs(v), (s, text)
        assert out[-3:] == ["nan", "inf", "-inf"]
    out = _filter(core_bin, "short", ["1.5", "1", "0.0412", "0.8", "nan"])
    assert out == ["1.5", "1", "0.0412", "0.8", "nan"]


def test_parsing_agrees_with_python(core_bin):
    rng = random.Random(5)
    cands = ["0.800000", "4.12e-2", "-1.5", "+.5", "1.", "1E3", "nan", "-INF", "inf", "1e40",
             "", ".", "-", "1e", "1e1234", "1.2.3", "0x10", " 1", "e5", "infinity", "--1",
             "1e+", "00012.50", "1e-3"]
    alphabet = "0123456789.eE+-"
    cands += ["".join(rng.choice(alphabet) for _ in range(rng.randrange(1, 8)))
              for _ in range(2000)]
    cands += [f"{rng.uniform(0, 1):.6f}" for _ in range(1000)]
    cands += [f"{rng.uniform(-1e3, 1e3):.{rng.randrange(0, 9)}e}" for _ in range(500)]
    out = _filter(core_bin, "parse", cands)
    for s, o in zip(cands, out):
        accepted = bool(serial_protocol._FLOAT_RE.match(s))
        assert (o != "err") == accepted, (s, o)
        if accepted:
            got = float.fromhex(o.split()[1])
            want = f32(float(s))
            if math.isnan(want):
                assert math.isnan(got)
            elif math.isinf(want):
                assert got == want, (s, got)
            else:  # correctly rounded for short decimals, within 2 ulp otherwise (and
                # within a few subnormal steps below float32's normal range)
                assert abs(got - want) <= max(2 * abs(want) * 2 ** -23, 1e-44), (s, got, want)


def _py_decode(line: str) -> str:
    try:
        f = decode(line)
    except ProtocolError as exc:
        return {"checksum": "err CRC", "garbled": "err SYNTAX", "unknown": "err UNKNOWN",
                "overflow": "err OVERFLOW"}[exc.reason]
    if isinstance(f, VoltageCmd):
        return f"ok V {f.seq} {f.tick} {f32(f.volts).hex()}"
    if isinstance(f, Config):
        return f"ok C {f.seq} {f.key} {f.value}"
    if isinstance(f, (Ping, Query)):
        return f"ok {f.TYPE} {f.seq}"
    return "err UNKNOWN"  # a board frame sent to the board


def test_host_frames_decode_as_in_python(core_bin):
    rng = random.Random(9)
    frames = [VoltageCmd(rng.randrange(2 ** 32), rng.choice([-1, rng.randrange(2 ** 32)]),
                         rng.uniform(0, 1)) for _ in range(300)]
    frames += [Ping(rng.randrange(2 ** 32)) for _ in range(20)]
    frames += [Query(rng.randrange(2 ** 32)) for _ in range(20)]
    frames += [Config(rng.randrange(2 ** 32), k, rng.choice([-1, rng.randrange(20000)]))
               for k in ("hb_ms", "stream", "cal0", "cal1_adc", "x") for _ in range(10)]
    lines = [encode(f).decode().rstrip("\n") for f in frames]
    lines += ["$D,12,0.0412,2.5,0.8,01,7*C8", "$X,1*00", "$H,1*13", "$H,1*12x",
              "$H,1*1a", "H,1*12", "$H,1,2*" + f"{crc8(b'H,1,2'):02X}",
              "$V,1,2,abc*" + f"{crc8(b'V,1,2,abc'):02X}"]
    # random corruptions of valid frames: one byte changed
    for _ in range(500):
        s = list(rng.choice(lines[:300]))
        i = rng.randrange(len(s))
        s[i] = chr(rng.randrange(0x20, 0x7F))
        lines.append("".join(s))
    out = _filter(core_bin, "decode", lines)
    for line, o in zip(lines, out):
        want = _py_decode(line)
        if o.startswith("ok V") and want.startswith("ok V"):
            a, b = o.split(), want.split()
            assert a[:4] == b[:4], line
            assert float.fromhex(a[4]) == float.fromhex(b[4]), line
        else:
            assert o == want, (line, o, want)


def test_avr_firmware_builds_within_budget():
    try:
        elf, report = firmware_build.build_firmware()
    except firmware_build.ToolchainMissing as exc:
        pytest.skip(f"AVR toolchain missing: {exc}")
    print(report)
    m = re.search(r"flash (\d+) bytes.*RAM (\d+) bytes", report)
    assert m, report
    flash, ram = int(m.group(1)), int(m.group(2))
    assert flash < 24 * 1024 and ram < 1536
    assert elf.is_file()
