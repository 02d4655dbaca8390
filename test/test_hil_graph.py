"""Hardware in the loop, the whole graph: the board's reference firmware, unmodified, on
simavr's emulated ATmega328P (``python -m sma_plant.hil``: the harness paced to real time,
the plant model behind its PWM and ADC), and ``bringup --plant serial`` running the P6
square scenario against it for 60 s in real time (real processes). The same scenario on
the simulated plant (lockstep, same duration, same overrides) is the reference: the
tracking of the measured strain must be of the same order (IAE ratio within 0.5 .. 2).

P6's 120 s of conditioning at 0 V are shortened to 5 s (``-p reference.delay=5.0``) in
both runs, so that the 60 s hold one up-and-down period of the square reference.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("rclpy")
pytest.importorskip("serial")

from sma_plant.board import board_config, firmware_build  # noqa: E402
from sma_plant.board.hil import calibration  # noqa: E402

DURATION = 60.0
OVERRIDES = ["-p", "reference.delay=5.0"]


@pytest.fixture(scope="module")
def toolchain():
    try:
        firmware_build.build_firmware()
        firmware_build.build_harness()
    except firmware_build.ToolchainMissing as exc:
        pytest.skip(f"hardware-in-the-loop test needs the AVR toolchain and simavr: {exc}")


def measured_iae(run_dir: Path) -> tuple[float, int]:
    """IAE [strain s] of the measured strain against the active reference, and the
    number of ticks it covers (ticks with both messages)."""
    from sma_controller.graph.report import read_run

    run = read_run(run_dir)
    dt = 0.005
    ref, strain = run.messages["reference"], run.messages["strain"]
    err = [abs(r.strain - strain[k].strain) for k, r in ref.items()
           if r.active and k in strain and math.isfinite(strain[k].strain)]
    return sum(err) * dt, len(err)


def _bringup(args: list[str], log: Path, timeout: float) -> None:
    with open(log, "w") as fh:
        proc = subprocess.run([sys.executable, "-m", "sma_controller.bringup", "p6_square",
                               "--controller", "variable", "--duration", str(DURATION),
                               "--domain-id", "auto", *OVERRIDES, *args],
                              stdout=fh, stderr=subprocess.STDOUT, timeout=timeout,
                              env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert proc.returncode == 0, log.read_text()[-4000:]


@pytest.mark.timeout(400)
def test_p6_on_the_emulated_board_tracks_like_the_simulated_plant(toolchain, tmp_path):
    link = tmp_path / "board"
    bridge = subprocess.Popen(
        [sys.executable, "-m", "sma_plant.hil", "--link", str(link), "--sigma", "200",
         "--h", "35", "--seed", "1", "--control"], stdin=subprocess.PIPE,
        stdout=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        first = bridge.stdout.readline().strip()
        assert first == f"port {link}", first
        time.sleep(0.2)
        replies = board_config.configure(str(link), calibration())
        assert all(type(r).__name__ == "Ack" for _, r in replies), replies
        _bringup(["--plant", "serial", "--port", str(link), "-p", "plant.baudrate=500000",
                  "--record", str(tmp_path / "hil")], tmp_path / "hil.log", DURATION + 60)
        bridge.stdin.write("status\n")
        bridge.stdin.flush()
        status = next(ln for ln in bridge.stdout if ln.startswith("status "))
    finally:
        bridge.terminate()
        bridge.wait(10)
    _bringup(["--plant", "sim", "--clock", "lockstep", "--record", str(tmp_path / "sim")],
             tmp_path / "sim.log", 120)
    iae_hil, n_hil = measured_iae(tmp_path / "hil")
    iae_sim, n_sim = measured_iae(tmp_path / "sim")
    print(f"P6 square, {DURATION:g} s (reference from 5 s): IAE of the measured strain "
          f"{iae_hil:.5f} strain s on the emulated board ({n_hil} ticks), {iae_sim:.5f} "
          f"on the simulated plant ({n_sim} ticks), ratio {iae_hil / iae_sim:.2f}")
    print(status.strip())
    print((tmp_path / "hil.log").read_text()[-1500:])
    assert n_hil > 0.9 * n_sim, "samples missing on the emulated board"
    assert 0.5 <= iae_hil / iae_sim <= 2.0
