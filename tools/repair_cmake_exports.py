#!/usr/bin/env python3
"""Repair the CMake export files shipped in the ROS 2 Jazzy PyPI wheels.

The wheels are built in a manylinux container, and the exported CMake targets of every
interface package's ``*__rosidl_generator_py`` library name that container's Python and
numpy include directories (``/opt/python/cp311-cp311/include/python3.11`` and
``.../site-packages/numpy/_core/include``). CMake refuses an imported target whose
INTERFACE_INCLUDE_DIRECTORIES do not exist, so building any interface package that
depends on std_msgs (our ``sma_msgs``) fails until those paths name this environment's
real directories.

Run with the venv's interpreter: ``.venv/bin/python tools/repair_cmake_exports.py``.
It rewrites the files in place, is idempotent (a second run changes nothing) and prints
how many files it changed. Exit status 1 if a builder path remains that it cannot map.
"""

from __future__ import annotations

import re
import sys
import sysconfig
from pathlib import Path

# The builder's interpreter prefix, e.g. /opt/python/cp311-cp311 or /opt/python/cp312-cp312.
_BUILDER = r"/opt/python/cp\d+-cp\d+[a-z]*"
NUMPY_INC = re.compile(
    _BUILDER + r"/lib/python[\d.]+[a-z]*/site-packages/numpy/(?:_core|core)/include")
PYTHON_INC = re.compile(_BUILDER + r"/include/python[\d.]+[a-z]*")
ANY_BUILDER = re.compile(_BUILDER + r"[^;\"\s)]*")


def real_include_dirs() -> tuple[str, str]:
    """Return (python include dir, numpy include dir) of the running interpreter."""
    import numpy

    py_inc = sysconfig.get_paths()["include"]
    np_inc = numpy.get_include()
    for d in (py_inc, np_inc):
        if not Path(d).is_dir():
            raise SystemExit(f"repair_cmake_exports: include dir {d} does not exist")
    return py_inc, np_inc


def repair_text(text: str, py_inc: str, np_inc: str) -> str:
    """Rewrite builder include paths in one CMake file's text (numpy first: it is longer)."""
    text = NUMPY_INC.sub(np_inc, text)
    return PYTHON_INC.sub(py_inc, text)


def main(argv: list[str]) -> int:
    prefix = Path(argv[1]) if len(argv) > 1 else Path(sys.prefix)
    py_inc, np_inc = real_include_dirs()
    changed = 0
    unmapped: list[str] = []
    for root in (prefix / "share", prefix / "lib" / "cmake"):
        if not root.is_dir():
            continue
        for path in root.rglob("*.cmake"):
            try:
                text = path.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError):
                continue
            if "/opt/python/" not in text:
                continue
            new = repair_text(text, py_inc, np_inc)
            if new != text:
                path.write_text(new, encoding="utf-8")
                changed += 1
            unmapped += [f"{path}: {m}" for m in ANY_BUILDER.findall(new)]
    print(f"repair_cmake_exports: {changed} file(s) rewritten under {prefix} "
          f"(python include {py_inc}, numpy include {np_inc})")
    if unmapped:
        print("repair_cmake_exports: unmapped builder paths remain:", *unmapped, sep="\n  ")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
