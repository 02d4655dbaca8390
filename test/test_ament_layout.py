"""The workspace installs like a ROS 2 Jazzy workspace (what `ros2 run`/`ros2 launch` expect).

- every package is in the ament index, with share/<pkg>/package.xml;
- the ament_python packages install config/ and launch/ under share/<pkg>, and every
  console script that setup.py declares as an executable file in lib/<pkg>, found the way
  ros2run finds it (conftest.ros2run);
- the mechanism itself, on a scratch copy of sma_plant with one console script added and
  built by colcon (not symlinked), ends in an executable that ros2run resolves and runs.
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from ament_index_python.packages import (
    PackageNotFoundError,
    get_package_prefix,
    get_package_share_directory,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
PYTHON_PACKAGES = ["sma_plant", "sma_ekf", "sma_controller"]
ALL_PACKAGES = ["sma_msgs", *PYTHON_PACKAGES]


def declared_console_scripts(setup_py: Path) -> list[str]:
    """Executable names of the ``console_scripts`` entry points in a setup.py.

    Evaluates the ``entry_points`` argument of the ``setup(...)`` call with the module's
    simple top-level constants (e.g. ``package_name``) in scope; nothing is imported or run.
    Raises ValueError when setup.py has no ``entry_points={"console_scripts": [...]}``.
    """
    tree = ast.parse(setup_py.read_text(), filename=str(setup_py))
    consts: dict[str, object] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 \
                and isinstance(node.targets[0], ast.Name):
            try:
                consts[node.targets[0].id] = ast.literal_eval(node.value)
            except ValueError:
                pass
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "setup":
            for kw in node.keywords:
                if kw.arg == "entry_points":
                    expr = ast.Expression(kw.value)
                    value = eval(compile(expr, str(setup_py), "eval"),
                                 {"__builtins__": {}}, dict(consts))
                    scripts = value["console_scripts"]
                    if not isinstance(scripts, list):
                        raise ValueError(f"{setup_py}: console_scripts is not a list")
                    return [s.split("=", 1)[0].strip() for s in scripts]
    raise ValueError(f"{setup_py}: no setup(entry_points=...) found")


def _declared() -> list[tuple[str, str]]:
    return [(pkg, exe) for pkg in PYTHON_PACKAGES
            for exe in declared_console_scripts(REPO_ROOT / "src" / pkg / "setup.py")]


@pytest.mark.parametrize("pkg", ALL_PACKAGES)
def test_package_in_ament_index(pkg):
    prefix = Path(get_package_prefix(pkg))
    assert prefix.resolve() == (REPO_ROOT / "install" / pkg).resolve(), (
        f"{pkg} resolves to {prefix}, not this workspace's install/ (source env.sh)")
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg
    assert marker.is_file()
    share = Path(get_package_share_directory(pkg))
    assert share == prefix / "share" / pkg
    manifest = ET.parse(share / "package.xml").getroot()
    assert manifest.get("format") == "3"
    assert manifest.findtext("name") == pkg


def test_unknown_package_not_found():
    with pytest.raises(PackageNotFoundError):
        get_package_prefix("sma_no_such_package")


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_python_package_manifest_and_layout(pkg):
    src = REPO_ROOT / "src" / pkg
    manifest = ET.parse(src / "package.xml").getroot()
    assert manifest.findtext("export/build_type") == "ament_python"
    deps = {e.text for e in manifest if e.tag in ("depend", "exec_depend")}
    assert {"rclpy", "sma_msgs", "std_msgs", "diagnostic_msgs"} <= deps
    cfg = (src / "setup.cfg").read_text()
    assert re.search(rf"^script_dir\s*=\s*\$base/lib/{pkg}\s*$", cfg, re.M)
    assert re.search(rf"^install_scripts\s*=\s*\$base/lib/{pkg}\s*$", cfg, re.M)
    assert (src / "resource" / pkg).is_file()

    share = Path(get_package_share_directory(pkg))
    for sub in ("config", "launch"):
        wanted = {p.name for p in (src / sub).iterdir() if p.is_file()}
        assert wanted, f"src/{pkg}/{sub} is empty: nothing would be installed"
        installed = {p.name for p in (share / sub).iterdir()}
        assert wanted <= installed, f"share/{pkg}/{sub} lacks {sorted(wanted - installed)}"


def test_package_dependencies_in_manifests():
    def deps(pkg):
        root = ET.parse(REPO_ROOT / "src" / pkg / "package.xml").getroot()
        return {e.text for e in root if e.tag in ("depend", "exec_depend")}

    assert "sma_plant" in deps("sma_ekf")
    assert {"sma_plant", "sma_ekf"} <= deps("sma_controller")


@pytest.mark.parametrize("pkg", PYTHON_PACKAGES)
def test_console_scripts_list_is_parseable(pkg):
    scripts = declared_console_scripts(REPO_ROOT / "src" / pkg / "setup.py")
    assert len(scripts) == len(set(scripts)), f"duplicate executable names in {pkg}"
    assert all(re.fullmatch(r"[A-Za-z0-9_.-]+", s) for s in scripts), scripts


@pytest.mark.parametrize(("pkg", "exe"), _declared())
def test_declared_console_script_is_installed(ros2run, pkg, exe):
    path = ros2run.resolve(pkg, exe)
    assert Path(path).parent == Path(get_package_prefix(pkg)) / "lib" / pkg
    assert os.access(path, os.X_OK)


def test_declared_parser_reads_entries(tmp_path):
    """Negative and positive controls for declared_console_scripts."""
    good = tmp_path / "good.py"
    good.write_text('package_name = "p"\nsetup(name=package_name, entry_points={\n'
                    '    "console_scripts": [\n'
                    '        "a_node = " + package_name + ".a:main",\n'
                    '        "b = p.b:main",\n    ]})\n')
    assert declared_console_scripts(good) == ["a_node", "b"]
    bad = tmp_path / "bad.py"
    bad.write_text('setup(name="p")\n')
    with pytest.raises(ValueError):
        declared_console_scripts(bad)


def _fake_prefix(root: Path, pkg: str) -> Path:
    prefix = root / pkg
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / pkg).write_text("")
    lib = prefix / "lib" / pkg
    (lib / ".hidden").mkdir(parents=True)
    (lib / "sub").mkdir()
    for path, mode in [(lib / "run_me", 0o755), (lib / "data.txt", 0o644),
                       (lib / ".hidden" / "ghost", 0o755), (lib / "sub" / "tool", 0o755)]:
        path.write_text("#!/bin/sh\necho hi\n")
        path.chmod(mode)
    return prefix


def test_ros2run_resolution_on_fake_prefix(ros2run, tmp_path, monkeypatch):
    prefix = _fake_prefix(tmp_path, "fake_pkg")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    lib = prefix / "lib" / "fake_pkg"
    assert ros2run.executables("fake_pkg") == [str(lib / "run_me"), str(lib / "sub" / "tool")]
    assert ros2run.resolve("fake_pkg", "run_me") == str(lib / "run_me")
    with pytest.raises(ros2run.ExecutableNotFound):
        ros2run.resolve("fake_pkg", "data.txt")  # not executable
    with pytest.raises(ros2run.ExecutableNotFound):
        ros2run.resolve("fake_pkg", "ghost")  # in a hidden folder
    (lib / "sub" / "run_me").write_text("#!/bin/sh\n")
    (lib / "sub" / "run_me").chmod(0o755)
    with pytest.raises(ros2run.MultipleExecutables):
        ros2run.resolve("fake_pkg", "run_me")
    with pytest.raises(PackageNotFoundError):
        ros2run.resolve("sma_plant", "anything")  # not in this AMENT_PREFIX_PATH


@pytest.mark.timeout(180)
def test_console_script_mechanism_with_colcon(ros2run, tmp_path, monkeypatch):
    """A console script added to sma_plant's real setup.py lands in lib/sma_plant and runs.

    Copies the package's packaging files (setup.py, setup.cfg, package.xml, resource/,
    config/, launch/) into a scratch workspace, adds a probe module and one entry to the
    ``console_scripts`` list, builds it with colcon (a normal, copying install) and starts
    the executable that ros2run resolves.
    """
    if shutil.which("colcon") is None:
        pytest.fail("colcon not on PATH (source env.sh)")
    src = REPO_ROOT / "src" / "sma_plant"
    ws = tmp_path / "ws"
    dst = ws / "src" / "sma_plant"
    dst.mkdir(parents=True)
    for name in ("setup.cfg", "package.xml"):
        shutil.copy2(src / name, dst / name)
    for name in ("resource", "config", "launch"):
        shutil.copytree(src / name, dst / name)
    (dst / "sma_plant").mkdir()
    (dst / "sma_plant" / "__init__.py").write_text("")
    (dst / "sma_plant" / "layout_probe.py").write_text(
        "import sys\n\n\ndef main():\n    print('layout-probe-ok', sys.argv[1:])\n")
    setup_text = (src / "setup.py").read_text()
    pattern = re.compile(r"([\"']console_scripts[\"']\s*:\s*\[)")
    assert pattern.search(setup_text), "setup.py lost its console_scripts list"
    setup_text = pattern.sub(r'\1\n            "layout_probe = sma_plant.layout_probe:main",',
                             setup_text, count=1)
    (dst / "setup.py").write_text(setup_text)
    assert "layout_probe" in declared_console_scripts(dst / "setup.py")

    env = dict(os.environ)
    proc = subprocess.run(
        ["colcon", "--log-base", str(ws / "log"), "build", "--base-paths", str(ws / "src"),
         "--build-base", str(ws / "build"), "--install-base", str(ws / "install"),
         "--event-handlers", "console_cohesion-", "desktop_notification-", "status-"],
        cwd=ws, env=env, capture_output=True, text=True, timeout=170, check=False)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    prefix = ws / "install" / "sma_plant"
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    exe = ros2run.resolve("sma_plant", "layout_probe")
    assert Path(exe) == prefix / "lib" / "sma_plant" / "layout_probe"
    share = Path(get_package_share_directory("sma_plant"))
    assert (share / "package.xml").is_file()
    assert {p.name for p in (src / "config").iterdir()} <= \
        {p.name for p in (share / "config").iterdir()}

    pyver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    site = prefix / "lib" / pyver / "site-packages"
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    run = subprocess.run([exe, "--flag"], env=env, capture_output=True, text=True,
                         timeout=60, check=False)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "layout-probe-ok ['--flag']"
