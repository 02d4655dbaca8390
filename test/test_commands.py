"""Every command a user types stays true: ``--help`` of every ``python -m`` command that
README.md (and src/README.md) documents, parsed from the README so that this test follows
it, and every console script of the three setup.py.

The node executables take ROS arguments, not ``--help`` (``--help`` would start the
node): their entry points are checked by importing them; the executables with a command
line of their own (argparse) answer ``--help``.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
READMES = [REPO / "README.md", REPO / "src" / "README.md"]
PYTHON_M = re.compile(r"python3? -m ((?:sma_\w+)(?:\.\w+)*)")
CONSOLE = re.compile(r"""["'](\w+)\s*=\s*((?:sma_\w+)(?:\.\w+)*):(\w+)["']""")


def documented_commands() -> list[str]:
    found = set()
    for f in READMES:
        if f.is_file():
            found.update(PYTHON_M.findall(f.read_text()))
    return sorted(found)


def console_scripts() -> list[tuple[str, str, str, str]]:
    out = []
    for setup in sorted(REPO.glob("src/*/setup.py")):
        for name, mod, func in CONSOLE.findall(setup.read_text()):
            out.append((setup.parent.name, name, mod, func))
    return out


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", "13")
    return env


def test_the_readme_documents_commands():
    cmds = documented_commands()
    assert "sma_controller.bringup" in cmds and "sma_controller.experiment" in cmds, cmds


@pytest.mark.timeout(60)
@pytest.mark.parametrize("module", documented_commands())
def test_documented_command_help(module):
    r = subprocess.run([sys.executable, "-m", module, "--help"], capture_output=True,
                       text=True, timeout=50, env=_env(), cwd=REPO)
    assert r.returncode == 0, f"python -m {module} --help: {r.returncode}\n{r.stderr[-2000:]}"
    assert "usage" in (r.stdout + r.stderr).lower(), r.stdout[-2000:]


def test_every_package_has_console_scripts():
    pkgs = {p for p, *_ in console_scripts()}
    assert pkgs == {"sma_plant", "sma_ekf", "sma_controller"}, pkgs


@pytest.mark.timeout(60)
@pytest.mark.parametrize("pkg,name,module,func", console_scripts())
def test_console_script(pkg, name, module, func):
    pytest.importorskip("rclpy")
    mod = importlib.import_module(module)
    assert callable(getattr(mod, func, None)), f"{name} = {module}:{func}"
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix(pkg)) / "lib" / pkg / name
    assert exe.is_file() and os.access(exe, os.X_OK), f"{exe} (run make setup)"
    source = Path(inspect.getsourcefile(getattr(mod, func))).read_text()
    if "argparse" in source and "ArgumentParser" in source:
        r = subprocess.run([str(exe), "--help"], capture_output=True, text=True,
                           timeout=50, env=_env(), cwd=REPO)
        assert r.returncode == 0 and "usage" in r.stdout.lower(), (name, r.stderr[-2000:])


def _resolves(name: str) -> bool:
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        try:
            for a in parts[i:]:
                obj = getattr(obj, a)
        except AttributeError:
            return False
        return True
    return False


def test_every_dotted_path_named_in_docs_and_sources_exists():
    """README.md, the package docs, config and the sources (docstrings, comments, strings)
    name only modules and attributes that exist (``sma_plant.model.Actuator``)."""
    pytest.importorskip("rclpy")
    files = [REPO / "README.md", REPO / "Makefile"]
    for pattern in ("src/*/*.md", "src/*/config/**/*", "src/*/launch/*",
                    "src/*/sma_*/**/*.py", "src/*/setup.py"):
        files += [f for f in REPO.glob(pattern) if f.is_file()]
    rx = re.compile(r"(?<![\w./-])(sma_(?:plant|ekf|controller)(?:\.\w+)+)")
    bad = set()
    for f in files:
        if "__pycache__" in f.parts:
            continue
        for m in rx.finditer(f.read_text(errors="replace")):
            if not _resolves(m.group(1)):
                bad.add(f"{f.relative_to(REPO)}: {m.group(1)}")
    assert not bad, "names that do not exist: " + "; ".join(sorted(bad))
