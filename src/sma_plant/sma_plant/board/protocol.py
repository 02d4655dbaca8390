"""The serial line protocol between the host (serial_driver_node) and an SMA actuator board.

No rclpy here: pure encode / decode functions, the checksum, and a byte-stream parser that
survives garbage and partial lines. The full specification, written for the firmware side,
is ``src/sma_plant/PROTOCOL.md`` (protocol version 1); in short:

* ASCII lines ``$<payload>*<CC>\\n``; ``<payload>`` = comma-separated fields, the first a
  one-letter type; ``<CC>`` = CRC-8 (polynomial 0x07, init 0x00, no reflection, no final
  XOR; "CRC-8/SMBUS") of the payload bytes (between ``$`` and ``*``, exclusive) as two
  upper-case hex digits. A ``\\r`` before the ``\\n`` is accepted. At most
  :data:`MAX_LINE` bytes per line.
* host -> board: ``$V,<seq>,<tick>,<volts>`` voltage command (every valid V is the
  heartbeat: the board MUST apply 0 V by itself when no valid V arrived for T_hb, 50 ms
  by default); ``$H,<seq>`` ping (answered ``$K,<seq>,<tick>``, does NOT keep the wire
  powered); ``$Q,<seq>`` hello / version query (answered ``$I,...``); ``$C,<seq>,<key>,
  <value>`` configuration (``hb_ms``, ``stream``; answered ``$A,<seq>,<key>,<value>``).
* board -> host: ``$D,<tick>,<strain>,<current>,<voltage>,<flags>,<cmd_seq>`` one sample
  per board tick (200 Hz): strain [fraction], wire current [A], voltage held over the
  last tick [V], status flags (2 hex digits, :data:`FLAG_NAMES`), the seq of the command
  being applied (-1: none); ``$E,<seq>,<code>,<text>`` error reply (codes
  :data:`ERROR_CODES`).

Units: MODEL.md section 1 (strain as a fraction, A, V, s).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import ClassVar

PROTOCOL_VERSION = 1
MAX_LINE = 160  # bytes, '$' to '\n' inclusive
DEFAULT_HEARTBEAT_MS = 50  # board-side fallback to 0 V after this long without a valid V
DEFAULT_SAMPLE_PERIOD_US = 5000  # 200 Hz
UINT32_MAX = 2 ** 32 - 1

# status flags of a sample (D) line
FLAG_WATCHDOG = 0x01  # heartbeat fallback active: 0 V applied, no valid V for T_hb
FLAG_RX_ERROR = 0x02  # a bad host frame was received since the previous sample
FLAG_SENSOR_FAULT = 0x04  # the strain reading of this sample is invalid
FLAG_OVERCURRENT = 0x08  # the board's current limit cut the voltage
FLAG_OVERRUN = 0x10  # the board started this sample late (missed its deadline)
FLAG_RESET = 0x20  # tick restarted at 0 (power-up / reset); cleared by the first valid host frame
FLAG_NAMES = {
    FLAG_WATCHDOG: "watchdog", FLAG_RX_ERROR: "rx_error", FLAG_SENSOR_FAULT: "sensor_fault",
    FLAG_OVERCURRENT: "overcurrent", FLAG_OVERRUN: "overrun", FLAG_RESET: "reset",
}

# error reply codes
ERROR_CODES = ("CRC", "SYNTAX", "UNKNOWN", "RANGE", "OVERFLOW")

# $C keys and their ranges (PROTOCOL.md 3); the cal* keys are the strain sensor's two-point
# calibration (capture at a strain in ppm, or the raw reading of a point), optional
CONFIG_KEYS = {"hb_ms": (10, 1000), "stream": (0, 1),
               "cal0": (0, 200_000), "cal1": (0, 200_000),
               "cal0_adc": (0, 16_368), "cal1_adc": (0, 16_368)}
CALIBRATION_KEYS = ("cal0", "cal1", "cal0_adc", "cal1_adc")


# -------------------------------------------------------------------------------------
# CRC-8/SMBUS

def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        c = byte
        for _ in range(8):
            c = ((c << 1) ^ 0x07) & 0xFF if c & 0x80 else (c << 1) & 0xFF
        table.append(c)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc8(data: bytes) -> int:
    """CRC-8/SMBUS of ``data``: polynomial x^8 + x^2 + x + 1 (0x07), initial value 0,
    MSB first, no final XOR (check value: crc8(b"123456789") == 0xF4)."""
    c = 0
    for b in data:
        c = _CRC_TABLE[c ^ b]
    return c


# -------------------------------------------------------------------------------------
# Field formats

_UINT_RE = re.compile(r"^[0-9]{1,10}$")
_INT_RE = re.compile(r"^-?[0-9]{1,10}$")
_FLOAT_RE = re.compile(r"^[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]{1,3})?$"
                       r"|^[+-]?(?:nan|inf)$", re.IGNORECASE)
_HEX8_RE = re.compile(r"^[0-9A-Fa-f]{2}$")
_WORD_RE = re.compile(r"^[A-Za-z0-9_.:/+-]{1,32}$")
_TEXT_RE = re.compile(r"^[ A-Za-z0-9_.:/+=()<>\[\]'-]{0,64}$")


class ProtocolError(ValueError):
    """A frame that cannot be encoded or decoded; ``reason`` is one of ``checksum``,
    ``garbled`` (framing, characters, field syntax), ``unknown`` (valid frame of an unknown
    type), ``overflow`` (line too long)."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason
        self.detail = detail


def _parse_field(kind: str, text: str, name: str):
    if kind == "uint":
        if not _UINT_RE.match(text) or int(text) > UINT32_MAX:
            raise ProtocolError("garbled", f"{name}: not an unsigned 32-bit integer: {text!r}")
        return int(text)
    if kind == "int":
        if not _INT_RE.match(text) or not -1 <= int(text) <= UINT32_MAX:
            raise ProtocolError("garbled", f"{name}: not an integer (-1 .. 2^32-1): {text!r}")
        return int(text)
    if kind == "float":
        if not _FLOAT_RE.match(text):
            raise ProtocolError("garbled", f"{name}: not a number: {text!r}")
        return float(text)
    if kind == "hex8":
        if not _HEX8_RE.match(text):
            raise ProtocolError("garbled", f"{name}: not two hex digits: {text!r}")
        return int(text, 16)
    if kind == "word":
        if not _WORD_RE.match(text):
            raise ProtocolError("garbled", f"{name}: not a word: {text!r}")
        return text
    if kind == "text":
        if not _TEXT_RE.match(text):
            raise ProtocolError("garbled", f"{name}: bad characters: {text!r}")
        return text
    raise AssertionError(kind)


def _format_field(kind: str, value, name: str) -> str:
    if kind in ("uint", "int"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ProtocolError("garbled", f"{name}: expected an integer, got {value!r}")
        low = 0 if kind == "uint" else -1
        if not low <= value <= UINT32_MAX:
            raise ProtocolError("garbled", f"{name}: {value} outside {low} .. 2^32-1")
        return str(value)
    if kind == "float":
        value = float(value)
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if kind == "fixed6":
        value = float(value)
        if not math.isfinite(value):
            raise ProtocolError("garbled", f"{name}: must be finite, got {value}")
        return f"{value:.6f}"
    if kind == "hex8":
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 0xFF:
            raise ProtocolError("garbled", f"{name}: expected 0..255, got {value!r}")
        return f"{value:02X}"
    if kind in ("word", "text"):
        text = str(value)
        if not (_WORD_RE if kind == "word" else _TEXT_RE).match(text):
            raise ProtocolError("garbled", f"{name}: bad characters: {text!r}")
        return text
    raise AssertionError(kind)


# -------------------------------------------------------------------------------------
# Frames


@dataclass(frozen=True)
class Frame:
    """Base of the frame types; ``TYPE`` is the letter, ``FIELDS`` (name, kind) pairs."""

    TYPE: ClassVar[str] = ""
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = ()

    def payload(self) -> str:
        parts = [self.TYPE]
        for name, kind in self.FIELDS:
            parts.append(_format_field(kind, getattr(self, name), name))
        return ",".join(parts)


# host -> board

@dataclass(frozen=True)
class VoltageCmd(Frame):
    """``$V,<seq>,<tick>,<volts>``: hold ``volts`` [V] from the board's next tick on.
    ``seq`` counts the host's frames (uint32, wraps), ``tick`` is the board tick of the
    sample this command answers (-1: the host generated it: watchdog 0 V, start-up).
    ``volts`` is sent with 6 decimals. Every valid V is a heartbeat."""

    TYPE: ClassVar[str] = "V"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("seq", "uint"), ("tick", "int"), ("volts", "fixed6"))
    seq: int
    tick: int
    volts: float


@dataclass(frozen=True)
class Ping(Frame):
    """``$H,<seq>``: link check, answered by ``$K,<seq>,<tick>``. Not a heartbeat: only a
    valid V keeps the wire powered."""

    TYPE: ClassVar[str] = "H"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (("seq", "uint"),)
    seq: int


@dataclass(frozen=True)
class Query(Frame):
    """``$Q,<seq>``: hello / version query, answered by ``$I``."""

    TYPE: ClassVar[str] = "Q"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (("seq", "uint"),)
    seq: int


@dataclass(frozen=True)
class Config(Frame):
    """``$C,<seq>,<key>,<value>``: set a board setting (:data:`CONFIG_KEYS`: ``hb_ms``
    heartbeat timeout [ms], ``stream`` 0/1 sample lines off/on); answered by ``$A``."""

    TYPE: ClassVar[str] = "C"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("seq", "uint"), ("key", "word"), ("value", "int"))
    seq: int
    key: str
    value: int


# board -> host

@dataclass(frozen=True)
class Sample(Frame):
    """``$D,<tick>,<strain>,<current>,<voltage>,<flags>,<cmd_seq>``: the sample of board
    tick ``tick``: ``strain`` [fraction], wire ``current`` [A] and ``voltage`` [V] held
    over [tick-1, tick), ``flags`` (FLAG_*), ``cmd_seq`` = seq of the V being applied
    (-1: none since power-up)."""

    TYPE: ClassVar[str] = "D"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("tick", "uint"), ("strain", "float"), ("current", "float"), ("voltage", "float"),
        ("flags", "hex8"), ("cmd_seq", "int"))
    tick: int
    strain: float
    current: float
    voltage: float
    flags: int
    cmd_seq: int


@dataclass(frozen=True)
class Info(Frame):
    """``$I,<seq>,<protocol>,<board>,<firmware>,<period_us>,<v_max>,<hb_ms>``: answer to
    Q: protocol version (1), board id and firmware version (words), sample period [us],
    largest accepted voltage [V], heartbeat timeout [ms]."""

    TYPE: ClassVar[str] = "I"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("seq", "uint"), ("protocol", "uint"), ("board", "word"), ("firmware", "word"),
        ("period_us", "uint"), ("v_max", "float"), ("hb_ms", "uint"))
    seq: int
    protocol: int
    board: str
    firmware: str
    period_us: int
    v_max: float
    hb_ms: int


@dataclass(frozen=True)
class Ack(Frame):
    """``$A,<seq>,<key>,<value>``: answer to C (the value now in force)."""

    TYPE: ClassVar[str] = "A"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("seq", "uint"), ("key", "word"), ("value", "int"))
    seq: int
    key: str
    value: int


@dataclass(frozen=True)
class Pong(Frame):
    """``$K,<seq>,<tick>``: answer to H with the board's current tick."""

    TYPE: ClassVar[str] = "K"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (("seq", "uint"), ("tick", "uint"))
    seq: int
    tick: int


@dataclass(frozen=True)
class ErrorReply(Frame):
    """``$E,<seq>,<code>,<text>``: the board refused a host frame: ``seq`` of it (-1 when
    unreadable), ``code`` one of :data:`ERROR_CODES`, a short ``text``."""

    TYPE: ClassVar[str] = "E"
    FIELDS: ClassVar[tuple[tuple[str, str], ...]] = (
        ("seq", "int"), ("code", "word"), ("text", "text"))
    seq: int
    code: str
    text: str


FRAME_TYPES: dict[str, type[Frame]] = {
    cls.TYPE: cls for cls in (VoltageCmd, Ping, Query, Config, Sample, Info, Ack, Pong,
                              ErrorReply)
}
HOST_TYPES = frozenset("VHQC")
BOARD_TYPES = frozenset("DIAKE")


# -------------------------------------------------------------------------------------
# Encode / decode one line


def encode(frame: Frame) -> bytes:
    """The line of ``frame``: ``$<payload>*<CC>\\n`` (raises ProtocolError for a value the
    protocol cannot carry)."""
    payload = frame.payload().encode("ascii")
    line = b"$" + payload + b"*" + f"{crc8(payload):02X}".encode("ascii") + b"\n"
    if len(line) > MAX_LINE:
        raise ProtocolError("overflow", f"{len(line)} bytes > {MAX_LINE}")
    return line


def decode(line: bytes | str) -> Frame:
    """Decode one line (with or without the trailing ``\\r\\n``); raises ProtocolError
    with ``reason`` checksum / garbled / unknown / overflow."""
    if isinstance(line, str):
        try:
            line = line.encode("ascii")
        except UnicodeEncodeError:
            raise ProtocolError("garbled", "non-ASCII characters") from None
    if line.endswith(b"\n"):
        line = line[:-1]
    if line.endswith(b"\r"):
        line = line[:-1]
    if len(line) + 1 > MAX_LINE:
        raise ProtocolError("overflow", f"line of {len(line) + 1} bytes > {MAX_LINE}")
    if len(line) < 5 or line[0:1] != b"$" or line[-3:-2] != b"*":
        raise ProtocolError("garbled", "no $...*CC framing")
    payload, cc = line[1:-3], line[-2:]
    if any(b < 0x20 or b > 0x7E or b in (0x24, 0x2A) for b in payload):
        raise ProtocolError("garbled", "bad characters in the payload")
    if not all(c in b"0123456789ABCDEF" for c in cc):
        # upper case only: a flipped case bit in the checksum must not pass unnoticed
        raise ProtocolError("garbled", f"checksum {cc!r} is not upper-case hex")
    crc = int(cc.decode("ascii"), 16)
    if crc8(payload) != crc:
        raise ProtocolError("checksum", f"CRC {cc.decode()} != {crc8(payload):02X}")
    text = payload.decode("ascii")
    parts = text.split(",")
    cls = FRAME_TYPES.get(parts[0])
    if cls is None:
        raise ProtocolError("unknown", f"frame type {parts[0]!r}")
    if len(parts) - 1 != len(cls.FIELDS):
        raise ProtocolError("garbled", f"{parts[0]}: {len(parts) - 1} fields, "
                            f"expected {len(cls.FIELDS)}")
    values = {}
    for (name, kind), field_text in zip(cls.FIELDS, parts[1:]):
        values[name] = _parse_field("float" if kind == "fixed6" else kind, field_text, name)
    return cls(**values)


# -------------------------------------------------------------------------------------
# Stream parser


@dataclass(frozen=True)
class Rejected:
    """A line the parser refused: ``reason`` (checksum, garbled, unknown, overflow), the
    ``detail`` and the raw bytes (truncated to MAX_LINE)."""

    reason: str
    detail: str
    raw: bytes


class LineParser:
    """Splits a byte stream into frames, robust to garbage and partial lines.

    ``feed(data)`` returns the list of :class:`Frame` and :class:`Rejected` items completed
    by ``data``, in order. Bytes are buffered until ``\\n``; a line longer than
    :data:`MAX_LINE` is rejected as ``overflow`` and skipped up to the next ``\\n``.
    Garbage before the last ``$`` of a line (line noise, a board reset mid-line) is
    reported as one ``garbled`` item, and the frame after it is still decoded.
    ``counts`` tallies frames and rejections by reason.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._skipping = False  # inside an over-long line
        self.counts: dict[str, int] = {}

    def reset(self) -> None:
        """Forget a partial line (after a reconnect)."""
        self._buf.clear()
        self._skipping = False

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def feed(self, data: bytes) -> list[Frame | Rejected]:
        out: list[Frame | Rejected] = []
        start = 0
        n = len(data)
        while start < n:
            nl = data.find(b"\n", start)
            chunk = data[start:] if nl < 0 else data[start:nl]
            if self._skipping:
                if nl >= 0:
                    self._skipping = False
                start = n if nl < 0 else nl + 1
                continue
            self._buf += chunk
            if len(self._buf) >= MAX_LINE:
                out.append(Rejected("overflow", f"line longer than {MAX_LINE} bytes",
                                    bytes(self._buf[:MAX_LINE])))
                self._count("overflow")
                self._buf.clear()
                self._skipping = nl < 0
                start = n if nl < 0 else nl + 1
                continue
            if nl < 0:
                break
            line = bytes(self._buf)
            self._buf.clear()
            start = nl + 1
            self._line(line, out)
        return out

    def _line(self, line: bytes, out: list[Frame | Rejected]) -> None:
        if line.endswith(b"\r"):
            line = line[:-1]
        if not line:
            return  # empty lines are allowed (keep-alive of some terminals)
        dollar = line.rfind(b"$")
        if dollar > 0:
            out.append(Rejected("garbled", "garbage before '$'", line[:dollar]))
            self._count("garbled")
            line = line[dollar:]
        elif dollar < 0:
            out.append(Rejected("garbled", "no '$' in the line", line))
            self._count("garbled")
            return
        try:
            frame = decode(line)
        except ProtocolError as exc:
            out.append(Rejected(exc.reason, exc.detail, line))
            self._count(exc.reason)
            return
        out.append(frame)
        self._count("frames")


def flag_names(flags: int) -> list[str]:
    """The names of the set FLAG_* bits (unknown bits as 'bit<N>')."""
    names = []
    for bit in range(8):
        if flags & (1 << bit):
            names.append(FLAG_NAMES.get(1 << bit, f"bit{bit}"))
    return names
