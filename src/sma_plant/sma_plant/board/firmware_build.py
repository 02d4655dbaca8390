"""Builds the board's reference firmware, its host unit tests and the simavr harness
(``src/sma_plant/firmware/Makefile``) for the tests and the hardware-in-the-loop bridge.
No rclpy.

Output goes to ``build/firmware`` of the workspace (ignored by git). Each ``build_*``
returns the path of what it built, or raises :class:`ToolchainMissing` with the reason
(tests skip with it): the firmware needs Debian's ``gcc-avr`` and ``avr-libc``, the
harness ``libsimavr-dev`` and ``libsimavrparts1`` (``make setup`` installs them where it
runs as root), the host tests a C compiler.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

APT_PACKAGES = ("gcc-avr", "avr-libc", "simavr", "libsimavr-dev", "libsimavrparts1")


class ToolchainMissing(RuntimeError):
    """A tool or library needed for this build is not installed (the message says which
    and how to install it)."""


def firmware_dir() -> Path:
    """``src/sma_plant/firmware`` (found from this module's real path: the symlink install
    points back at the sources)."""
    here = Path(os.path.realpath(__file__)).parent
    fw = here.parent.parent / "firmware"  # sma_plant/board/ -> src/sma_plant/firmware
    if not (fw / "Makefile").is_file():
        raise ToolchainMissing(f"firmware sources not found at {fw} (not a source checkout)")
    return fw


def build_dir() -> Path:
    """Where the firmware Makefile puts its output (the workspace's build/firmware)."""
    return (firmware_dir() / ".." / ".." / ".." / "build" / "firmware").resolve()


def _need(tool: str, what: str) -> None:
    if shutil.which(tool) is None:
        raise ToolchainMissing(f"{tool} not found: {what} (apt-get install "
                               f"{' '.join(APT_PACKAGES)}; `make setup` does it as root)")


def _make(target: str) -> str:
    _need("make", "GNU make")
    proc = subprocess.run(["make", "--no-print-directory", "-C", str(firmware_dir()),
                           f"BUILD={build_dir()}", target], capture_output=True, text=True,
                          timeout=300)
    if proc.returncode != 0:
        raise RuntimeError(f"make {target} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc.stdout


def build_host_tests() -> Path:
    """The host unit test binary of the firmware's portable core."""
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        raise ToolchainMissing("no host C compiler (cc)")
    _make(str(build_dir() / "test_core"))
    return build_dir() / "test_core"


def build_firmware() -> tuple[Path, str]:
    """The firmware ELF and the build's size report (``firmware: flash ... RAM ...``)."""
    _need("avr-gcc", "the AVR cross compiler (gcc-avr, avr-libc)")
    if not Path("/usr/lib/avr/include/avr/io.h").is_file() and not list(
            Path("/usr").glob("**/avr/include/avr/io.h")):
        raise ToolchainMissing("avr-libc headers not found (apt-get install avr-libc)")
    _make("firmware")
    report = _make("size")
    return build_dir() / "sma_board.elf", report.strip()


def build_harness() -> Path:
    """The simavr hardware-in-the-loop harness."""
    for header in ("sim_avr.h", "parts/uart_pty.h"):
        if not Path("/usr/include/simavr", header).is_file():
            raise ToolchainMissing(f"simavr header {header} not found (apt-get install "
                                   "libsimavr-dev libsimavrparts1)")
    for lib in ("libsimavr.so", "libsimavrparts.so"):
        if not list(Path("/usr/lib").glob(f"**/{lib}")):
            raise ToolchainMissing(f"{lib} not found (apt-get install libsimavr-dev "
                                   "libsimavrparts1)")
    _make("harness")
    return build_dir() / "sma_hil_harness"
