"""Shared fixtures of the graph-level tests (test/).

- Every pytest run gets its own ROS domain (unless ROS_DOMAIN_ID is set), so that test runs
  of several people on one machine do not see each other's topics.
- ``ros2run`` resolves executables exactly as ``ros2 run <pkg> <exe>`` does on a Jazzy
  install (ros2pkg's get_executable_paths / ros2run's get_executable_path): the package
  prefix from the ament index, then the executable files under ``<prefix>/lib/<pkg>``.
  Use it to start nodes in graph tests::

      def test_graph(ros2run):
          exe = ros2run.resolve("sma_plant", "plant_node")
          subprocess.Popen([exe, "--ros-args", "-p", "lockstep:=true"])
"""

from __future__ import annotations

import os
import random
from pathlib import Path
from types import SimpleNamespace

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]

if "ROS_DOMAIN_ID" not in os.environ:
    # Valid Linux domain ids are 0..101; 0 is everybody's default, keep away from it.
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))


class ExecutableNotFound(LookupError):
    """No executable of that name in lib/<pkg> (ros2run: 'No executable found')."""


class MultipleExecutables(LookupError):
    """Several executables of that name in lib/<pkg> (ros2run: 'Multiple executables found')."""


def executable_paths(package: str) -> list[str]:
    """All executables of ``package``, as ros2pkg lists them (``ros2 pkg executables``):
    :func:`sma_controller.graph.bringup.executable_paths`, the one implementation. Raises
    ``ament_index_python.packages.PackageNotFoundError`` for an unknown package."""
    from sma_controller.graph import bringup

    return bringup.executable_paths(package)


def resolve_executable(package: str, executable: str) -> str:
    """The path that ``ros2 run <package> <executable>`` would execute: the launcher's own
    resolution (:func:`sma_controller.graph.bringup.resolve_executable`), its failures mapped to
    ros2run's (unknown package: ``PackageNotFoundError``; none: :class:`ExecutableNotFound`;
    several: :class:`MultipleExecutables`) and its answer checked independently against the
    layout ros2run expects: an executable file named ``executable`` below
    ``<prefix>/lib/<package>``, the prefix from the ament index."""
    from ament_index_python.packages import get_package_prefix

    from sma_controller.graph import bringup

    lib = Path(get_package_prefix(package)) / "lib" / package  # PackageNotFoundError
    try:
        path = bringup.resolve_executable(package, executable)
    except bringup.BringupError as exc:
        n = sum(os.path.basename(p) == executable for p in executable_paths(package))
        raise (MultipleExecutables if n > 1 else ExecutableNotFound)(str(exc)) from None
    found = Path(path)
    assert found.is_relative_to(lib) and found.name == executable, (path, lib)
    assert found.is_file() and os.access(path, os.X_OK), path
    return path


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def ros2run() -> SimpleNamespace:
    """``ros2run.resolve(pkg, exe)`` and ``ros2run.executables(pkg)``, the ros2run way."""
    return SimpleNamespace(
        resolve=resolve_executable,
        executables=executable_paths,
        ExecutableNotFound=ExecutableNotFound,
        MultipleExecutables=MultipleExecutables,
    )
