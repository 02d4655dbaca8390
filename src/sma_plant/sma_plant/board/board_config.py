"""Configure an SMA actuator board over its serial port: ``$C`` settings (PROTOCOL.md 3),
among them the strain sensor's two-point calibration, and the board's ``$I`` reply.
No rclpy; run it while no driver holds the port.

    python -m sma_plant.board_config --port /dev/ttyACM0 [--baudrate 500000] [--info]
        [KEY=VALUE ...]

e.g. ``cal0=0`` with the wire at its reference length (capture: the board's current
reading becomes strain 0), ``cal1=40000`` with a 4 mm gauge block (strain 0.04 on the
10 cm wire), or ``cal0_adc=1638`` to set a point's raw reading. Each setting is answered
``ok KEY VALUE`` (the board's $A) or ``refused KEY CODE TEXT`` (its $E); the exit status
is 1 when one was refused or unanswered.
"""

from __future__ import annotations

import argparse
import sys
import time

from sma_plant.board.protocol import (
    Ack,
    Config,
    ErrorReply,
    Frame,
    Info,
    LineParser,
    Query,
    encode,
)

DEFAULT_BAUDRATE = 500_000  # the reference firmware (firmware/WIRING.md)


class BoardLink:
    """A minimal host: send a frame, wait for the reply with its seq."""

    def __init__(self, port: str, baudrate: int = DEFAULT_BAUDRATE) -> None:
        import serial

        self.ser = serial.Serial(port, baudrate, timeout=0.05, exclusive=True)
        self.ser.reset_input_buffer()
        self.parser = LineParser()
        self.seq = 1

    def close(self) -> None:
        self.ser.close()

    def request(self, frame_of_seq, timeout: float = 1.0) -> Frame | None:
        """Send ``frame_of_seq(seq)``; the A / E / I reply carrying that seq, or None."""
        seq = self.seq
        self.seq += 1
        self.ser.write(encode(frame_of_seq(seq)))
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for item in self.parser.feed(self.ser.read(4096)):
                if isinstance(item, (Ack, ErrorReply, Info)) and item.seq == seq:
                    return item
        return None

    def info(self) -> Info | None:
        item = self.request(Query)
        return item if isinstance(item, Info) else None

    def set(self, key: str, value: int) -> Frame | None:
        return self.request(lambda seq: Config(seq, key, int(value)))


def configure(port: str, settings: list[tuple[str, int]],
              baudrate: int = DEFAULT_BAUDRATE) -> list[tuple[str, Frame | None]]:
    """Send each (key, value); the board's reply to each (Ack, ErrorReply or None)."""
    link = BoardLink(port, baudrate)
    try:
        return [(key, link.set(key, value)) for key, value in settings]
    finally:
        link.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sma_plant.board_config",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--port", required=True)
    ap.add_argument("--baudrate", type=int, default=DEFAULT_BAUDRATE)
    ap.add_argument("--info", action="store_true", help="print the board's $I reply")
    ap.add_argument("settings", nargs="*", metavar="KEY=VALUE")
    ns = ap.parse_args(argv)
    settings = []
    for s in ns.settings:
        key, sep, value = s.partition("=")
        if not sep or not value.lstrip("-").isdigit():
            ap.error(f"{s!r}: give KEY=INTEGER")
        settings.append((key, int(value)))
    link = BoardLink(ns.port, ns.baudrate)
    failed = False
    try:
        if ns.info:
            info = link.info()
            if info is None:
                print("no $I reply", file=sys.stderr)
                failed = True
            else:
                print(f"board {info.board} firmware {info.firmware} protocol {info.protocol}"
                      f" period_us {info.period_us} v_max {info.v_max} hb_ms {info.hb_ms}")
        for key, value in settings:
            reply = link.set(key, value)
            if isinstance(reply, Ack):
                print(f"ok {reply.key} {reply.value}")
            elif isinstance(reply, ErrorReply):
                print(f"refused {key} {reply.code} {reply.text}")
                failed = True
            else:
                print(f"no reply to {key}", file=sys.stderr)
                failed = True
    finally:
        link.close()
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
