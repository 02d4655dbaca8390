"""Shared fixtures of sma_plant's tests.

- ``board``: a running :class:`~sma_plant.board.emulator.BoardEmulator` on a pseudo-terminal
  in the test's tmp_path (sigma 200 MPa, h 15 W/(m^2 K)), stopped after the test. Its
  noise seed is the test module's ``BOARD_SEED`` (default 3).
"""

from __future__ import annotations

import pytest


@pytest.fixture
def board(tmp_path, request):
    from sma_plant.board.emulator import BoardEmulator

    seed = getattr(request.module, "BOARD_SEED", 3)
    emu = BoardEmulator(sigma=200.0, h=15.0, seed=seed, link=str(tmp_path / "board"))
    emu.start()
    yield emu
    emu.stop()
