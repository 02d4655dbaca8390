"""sma_plant.board.protocol: checksum, encode/decode, and the stream parser (fuzzed)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sma_plant.board.protocol import (
    FLAG_RESET,
    FLAG_WATCHDOG,
    MAX_LINE,
    UINT32_MAX,
    Ack,
    Config,
    ErrorReply,
    Frame,
    Info,
    LineParser,
    Ping,
    Pong,
    ProtocolError,
    Query,
    Rejected,
    Sample,
    VoltageCmd,
    crc8,
    decode,
    encode,
    flag_names,
)


def _crc_bitwise(data: bytes) -> int:
    """Reference CRC-8/SMBUS, bit by bit (independent of the table)."""
    c = 0
    for b in data:
        c ^= b
        for _ in range(8):
            c = ((c << 1) ^ 0x107) if c & 0x80 else (c << 1)
    return c & 0xFF


def _line(payload: str) -> bytes:
    """A correctly framed line around any payload (to test field-level errors)."""
    p = payload.encode()
    return b"$" + p + b"*" + f"{_crc_bitwise(p):02X}".encode() + b"\n"


# ---- checksum and fixed encodings ---------------------------------------------------

def test_crc8_check_value_and_table():
    assert crc8(b"123456789") == 0xF4  # the catalogue check value of CRC-8/SMBUS
    assert crc8(b"") == 0


@given(st.binary(max_size=200))
def test_crc8_table_equals_bitwise(data):
    assert crc8(data) == _crc_bitwise(data)


def test_known_lines():
    assert encode(VoltageCmd(3, 17, 0.5)) == _line("V,3,17,0.500000")
    assert encode(VoltageCmd(0, -1, 0.0)) == _line("V,0,-1,0.000000")
    assert encode(Sample(12, 0.0412, 2.5, 0.8, FLAG_WATCHDOG, 7)) == \
        _line("D,12,0.0412,2.5,0.8,01,7")
    assert encode(Sample(1, math.nan, 0.0, 0.0, 0, -1)) == _line("D,1,nan,0.0,0.0,00,-1")
    assert encode(ErrorReply(-1, "CRC", "checksum")) == _line("E,-1,CRC,checksum")
    assert decode(_line("Q,5")) == Query(5)
    # firmware-style numbers: fixed, exponent, CRLF
    s = decode(_line("D,9,4.1e-2,1.25,0.500,21,-1").replace(b"\n", b"\r\n"))
    assert s == Sample(9, 0.041, 1.25, 0.5, 0x21, -1)
    # a lower-case checksum is refused: a flipped case bit must be a detected error
    low = _line("H,2840")
    assert low[-3:-1] == b"C3"
    with pytest.raises(ProtocolError):
        decode(low[:-3] + low[-3:-1].lower() + b"\n")


@pytest.mark.parametrize("line, reason", [
    (b"D,1,0.1,0,0,00,-1*00\n", "garbled"),  # no '$'
    (b"$D,1,0.1,0,0,00,-1\n", "garbled"),  # no checksum
    (b"$Q,5*ZZ\n", "garbled"),  # checksum not hex
    (_line("Q,5")[:-3] + b"00\n", "checksum"),
    (_line("X,5"), "unknown"),
    (_line("Q,5,6"), "garbled"),  # field count
    (_line("D,1,abc,0,0,00,-1"), "garbled"),
    (_line("D,1,0.1,0,0,0G,-1"), "garbled"),  # flags not hex
    (_line("D,-3,0.1,0,0,00,-1"), "garbled"),  # tick unsigned
    (_line(f"D,{UINT32_MAX + 1},0.1,0,0,00,-1"), "garbled"),
    (_line("V,1,2,infinity"), "garbled"),  # only nan / inf literals
    (_line("E,1,CRC,bad*text"), "garbled"),
    (b"$" + b"Q" * MAX_LINE + b"*00\n", "overflow"),
])
def test_decode_rejects_with_reason(line, reason):
    with pytest.raises(ProtocolError) as err:
        decode(line)
    assert err.value.reason == reason


def test_encode_refuses_what_the_protocol_cannot_carry():
    with pytest.raises(ProtocolError):
        encode(VoltageCmd(-1, 0, 0.5))
    with pytest.raises(ProtocolError):
        encode(VoltageCmd(1, 0, math.nan))
    with pytest.raises(ProtocolError):
        encode(ErrorReply(1, "CRC", "no, commas"))
    with pytest.raises(ProtocolError):
        encode(Sample(1, 0.0, 0.0, 0.0, 256, -1))


def test_flag_names():
    assert flag_names(0) == []
    assert flag_names(FLAG_WATCHDOG | FLAG_RESET) == ["watchdog", "reset"]
    assert flag_names(0x80) == ["bit7"]


# ---- round trips (hypothesis) -------------------------------------------------------

u32 = st.integers(0, UINT32_MAX)
i32 = st.integers(-1, UINT32_MAX)
anyfloat = st.floats(allow_nan=True, allow_infinity=True, width=64)
volts = st.integers(0, 10_000_000).map(lambda n: n / 1e6)  # 6 decimals, as sent
word = st.text(alphabet="abcXYZ019_.:/+-", min_size=1, max_size=32)
text = st.text(alphabet="abc XYZ019_.:/+=()<>[]'-", max_size=64)

frames = st.one_of(
    st.builds(VoltageCmd, u32, i32, volts),
    st.builds(Ping, u32), st.builds(Query, u32),
    st.builds(Config, u32, word, i32),
    st.builds(Sample, u32, anyfloat, anyfloat, anyfloat, st.integers(0, 255), i32),
    st.builds(Info, u32, u32, word, word, u32, anyfloat, u32),
    st.builds(Ack, u32, word, i32), st.builds(Pong, u32, u32),
    st.builds(ErrorReply, i32, word, text),
)


def _same(a: Frame, b: Frame) -> bool:
    if type(a) is not type(b):
        return False
    for name, _ in a.FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, float) and math.isnan(x):
            if not (isinstance(y, float) and math.isnan(y)):
                return False
        elif x != y:
            return False
    return True


@given(frames)
def test_valid_frames_round_trip(frame):
    line = encode(frame)
    assert len(line) <= MAX_LINE and line.endswith(b"\n") and line.count(b"\n") == 1
    assert _same(decode(line), frame)
    parsed = LineParser().feed(line)
    assert len(parsed) == 1 and _same(parsed[0], frame)


@given(frames, st.integers(0, 10_000), st.integers(0, 7))
def test_any_single_bit_error_is_detected(frame, pos, bit):
    line = bytearray(encode(frame))
    i = pos % (len(line) - 1)  # any byte but the newline
    line[i] ^= 1 << bit
    if line[i] == 0x0A:
        return  # became a line break: two lines, each rejected on its own (parser test)
    with pytest.raises(ProtocolError):
        decode(bytes(line))


# ---- the stream parser --------------------------------------------------------------

@settings(max_examples=300)
@given(st.lists(st.binary(max_size=300), max_size=20))
def test_random_bytes_never_crash_the_parser(chunks):
    p = LineParser()
    for chunk in chunks:
        for item in p.feed(chunk):
            assert isinstance(item, (Frame, Rejected))
            if isinstance(item, Rejected):
                assert item.reason in ("checksum", "garbled", "unknown", "overflow")
                assert len(item.raw) <= MAX_LINE


garbage_line = st.binary(min_size=1, max_size=2 * MAX_LINE).map(
    lambda b: bytes(c for c in b if c not in (0x0A, 0x0D, 0x24)) or b"#")


@settings(max_examples=200)
@given(st.lists(st.one_of(frames.map(lambda f: ("frame", f)),
                          garbage_line.map(lambda g: ("junk", g))), max_size=15),
       st.lists(st.integers(1, 64), min_size=1, max_size=30))
def test_frames_survive_garbage_and_any_chunking(items, cuts):
    """Valid frames between garbage lines, delivered in arbitrary chunks: every frame comes
    out, in order, and every garbage line is one rejection."""
    stream = b"".join(encode(x) if kind == "frame" else x + b"\n" for kind, x in items)
    p = LineParser()
    out = []
    pos, i = 0, 0
    while pos < len(stream):
        n = cuts[i % len(cuts)]
        out += p.feed(stream[pos:pos + n])
        pos += n
        i += 1
    got = [x for x in out if isinstance(x, Frame)]
    want = [x for kind, x in items if kind == "frame"]
    assert len(got) == len(want) and all(_same(a, b) for a, b in zip(got, want))
    assert sum(isinstance(x, Rejected) for x in out) == sum(k == "junk" for k, _ in items)


def test_parser_recovers_after_overflow_partial_lines_and_noise():
    p = LineParser()
    good = encode(Sample(5, 0.04, 1.0, 0.5, 0, 3))
    out = p.feed(b"x" * 1000)  # a line that never ends ...
    out += p.feed(b"y" * 500 + b"\n")  # ... ends here: one overflow
    out += p.feed(good[:10])
    out += p.feed(good[10:])
    out += p.feed(b"\xff\xfe$" + good[1:])  # noise before '$' (board reset mid-line)
    out += p.feed(b"\n\r\n")  # empty lines are ignored
    reasons = [x.reason for x in out if isinstance(x, Rejected)]
    frames_out = [x for x in out if isinstance(x, Frame)]
    assert reasons == ["overflow", "garbled"]
    assert frames_out == [decode(good), decode(good)]
    assert p.counts == {"overflow": 1, "frames": 2, "garbled": 1}
    # a partial line is dropped by reset() (after a reconnect)
    p.feed(good[:12])
    p.reset()
    assert p.feed(good) == [decode(good)]


def test_the_examples_of_protocol_md_decode():
    """The example lines of PROTOCOL.md are valid frames (the document stays true)."""
    from pathlib import Path

    doc = Path(__file__).resolve().parents[1] / "PROTOCOL.md"
    examples = [ln.strip() for ln in doc.read_text().splitlines()
                if ln.startswith("    $") and "<" not in ln]
    assert len(examples) >= 5
    for ex in examples:
        frame = decode(ex + "\n")
        assert encode(frame) == (ex + "\n").encode()
