"""The $C calibration keys (PROTOCOL.md 3) on the Python side: serial_protocol's key
ranges, the emulator's answers, and the board_config tool against the emulator."""

from __future__ import annotations

import pytest

pytest.importorskip("serial")

from sma_plant.board import board_config  # noqa: E402
from sma_plant.board.emulator import BoardEmulator  # noqa: E402
from sma_plant.board.protocol import CONFIG_KEYS, Ack, ErrorReply  # noqa: E402


def test_calibration_keys_and_ranges():
    assert CONFIG_KEYS["cal0"] == CONFIG_KEYS["cal1"] == (0, 200_000)
    assert CONFIG_KEYS["cal0_adc"] == CONFIG_KEYS["cal1_adc"] == (0, 16_368)


def test_board_config_against_the_emulator(tmp_path, capsys):
    with BoardEmulator(link=str(tmp_path / "board")) as emu:
        replies = board_config.configure(emu.path, [("cal0", 0), ("cal1", 40_000),
                                                    ("cal1_adc", 99_999), ("nope", 1)])
        assert [type(r).__name__ for _, r in replies] == ["Ack", "Ack", "ErrorReply",
                                                         "ErrorReply"]
        assert replies[1][1] == Ack(replies[1][1].seq, "cal1", 40_000)
        assert isinstance(replies[2][1], ErrorReply) and replies[2][1].code == "RANGE"
        assert replies[3][1].code == "UNKNOWN"
        assert emu.calibration == {"cal0": 0, "cal1": 40_000}
        assert emu.streaming  # a calibration key is not the stream switch
        code = board_config.main(["--port", emu.path, "--info", "hb_ms=60", "stream=2"])
        out = capsys.readouterr().out
        assert code == 1
        assert "protocol 1 period_us 5000 v_max 1.0 hb_ms 50" in out
        assert "ok hb_ms 60" in out and "refused stream RANGE" in out
