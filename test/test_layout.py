"""The layout's rules (README "Where things are", src/README.md), checked on the sources.

Parses the imports of every module of sma_plant, sma_ekf and sma_controller (``ast``,
imports inside functions included: a lazy import is still a dependency) and fails on

* an import cycle between our modules;
* a science module (the model, identification, board protocol and emulator, the filter,
  the control laws, the offline experiments) that imports rclpy or another ROS package,
  directly or through any chain of our own modules;
* a science module that imports the ROS side of the workspace: the graph tooling
  (``sma_controller.graph``), a node (``*.nodes``, the driver node) or the shared node
  plumbing (``sma_plant.ros``);
* a module at the top level of a package that is not a thin entry (a documented
  ``python -m`` path that only delegates ``main``), and any import of a thin entry
  (code imports the real module; the entries are for typing).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("sma_plant", "sma_ekf", "sma_controller")

#: science: no rclpy, no ROS side (prefixes of dotted module names)
SCIENCE = ("sma_plant.model", "sma_plant.identify", "sma_plant.board.protocol",
           "sma_plant.board.emulator", "sma_ekf.filter", "sma_controller.control",
           "sma_controller.experiments")
#: the ROS side of the workspace, which no science module may import
ROS_SIDE = ("sma_controller.graph", "sma_controller.nodes", "sma_plant.nodes",
            "sma_ekf.nodes", "sma_plant.ros", "sma_plant.board.driver_node")
#: ROS client library, middleware and message packages (top-level names)
ROS_ROOTS = {"rclpy", "rcl_interfaces", "rosidl_runtime_py", "rosidl_parser",
             "diagnostic_msgs", "rosgraph_msgs", "std_msgs", "builtin_interfaces",
             "sma_msgs", "launch", "launch_ros", "rosbag2_py", "ament_index_python"}
THIN_MAX_LINES = 25


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        base = REPO / "src" / pkg
        for f in sorted((base / pkg).rglob("*.py")):
            name = ".".join(f.relative_to(base).with_suffix("").parts)
            out[name.removesuffix(".__init__")] = f
    return out


MODULES = _modules()


def _imports(path: Path) -> set[str]:
    """Dotted names a module imports (``from a.b import c``: ``a.b.c`` when that is one of
    our modules, else ``a.b``)."""
    out = set()
    for n in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(n, ast.Import):
            out.update(a.name for a in n.names)
        elif isinstance(n, ast.ImportFrom) and n.module and not n.level:
            for a in n.names:
                full = f"{n.module}.{a.name}"
                out.add(full if full in MODULES else n.module)
        elif isinstance(n, ast.ImportFrom) and n.level:
            raise AssertionError(f"{path}: relative import (use the full path)")
    return out


def _ours(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


IMPORTS = {m: _imports(p) for m, p in MODULES.items()}
GRAPH = {m: {o for o in map(_ours, names) if o and o != m} for m, names in IMPORTS.items()}


def _is(mod: str, prefixes: tuple[str, ...]) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in prefixes)


def _chain(start: str, bad) -> list[str] | None:
    """The shortest import chain from ``start`` to a module (ours or external) for which
    ``bad(name)`` holds, else None."""
    seen, todo = {start}, [[start]]
    while todo:
        path = todo.pop(0)
        m = path[-1]
        for name in sorted(IMPORTS[m]):
            if bad(name):
                return path + [name]
            o = _ours(name)
            if o and o not in seen:
                seen.add(o)
                todo.append(path + [o])
    return None


def test_every_package_found():
    for pkg in PACKAGES:
        assert pkg in MODULES, pkg
    assert any(_is(m, SCIENCE) for m in MODULES)


def test_no_import_cycle():
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def strong(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(GRAPH[v]):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            strong(v)
    assert not cycles, "import cycles: " + "; ".join(
        " <-> ".join(c) + " (" + ", ".join(
            f"{a} imports {sorted(GRAPH[a] & set(c))}" for a in c) + ")" for c in cycles)


SCIENCE_MODULES = sorted(m for m in MODULES if _is(m, SCIENCE))


@pytest.mark.parametrize("mod", SCIENCE_MODULES)
def test_science_imports_no_ros(mod):
    chain = _chain(mod, lambda name: name.split(".")[0] in ROS_ROOTS)
    assert chain is None, f"{mod} reaches ROS: {' -> '.join(chain)}"


@pytest.mark.parametrize("mod", SCIENCE_MODULES)
def test_science_imports_no_ros_side(mod):
    chain = _chain(mod, lambda name: _is(name, ROS_SIDE))
    assert chain is None, f"{mod} imports the ROS side: {' -> '.join(chain)}"


def _is_thin(path: Path) -> bool:
    """A docstring, imports from our own packages and ``if __name__ == "__main__":``."""
    text = path.read_text()
    tree = ast.parse(text)
    if len(text.splitlines()) > THIN_MAX_LINES:
        return False
    for i, n in enumerate(tree.body):
        if i == 0 and isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant):
            continue
        if isinstance(n, ast.ImportFrom) and (n.module or "").split(".")[0] in PACKAGES:
            continue
        if isinstance(n, ast.If) and "__name__" in ast.unparse(n.test):
            continue
        return False
    return True


TOP_LEVEL = sorted(m for m, f in MODULES.items() if m.count(".") == 1 and f.name != "__init__.py")


@pytest.mark.parametrize("mod", TOP_LEVEL)
def test_top_level_holds_only_thin_entries(mod):
    assert _is_thin(MODULES[mod]), (
        f"{mod} is a module at the top level of its package: place it in the subpackage "
        f"of its concern (src/README.md); only thin `python -m` entries live here")


def test_nothing_imports_a_thin_entry():
    thin = set(TOP_LEVEL)
    files = [p for p in REPO.glob("src/*/test/*.py")] + list(REPO.glob("test/*.py"))
    files += list(REPO.glob("tools/*.py")) + list(MODULES.values())
    bad = []
    for f in files:
        for name in _imports(f) if f in MODULES.values() else _imports_any(f):
            if _ours(name) in thin:
                bad.append(f"{f.relative_to(REPO)} imports {name}")
    assert not bad, "import the real module, not the entry: " + "; ".join(bad)


def _imports_any(path: Path) -> set[str]:
    out = set()
    for n in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(n, ast.Import):
            out.update(a.name for a in n.names)
        elif isinstance(n, ast.ImportFrom) and n.module and not n.level:
            for a in n.names:
                full = f"{n.module}.{a.name}"
                out.add(full if full in MODULES else n.module)
    return out


def test_subpackages_say_what_they_hold():
    for m, f in MODULES.items():
        if f.name == "__init__.py" and m.count(".") >= 1:
            doc = ast.get_docstring(ast.parse(f.read_text()))
            assert doc and len(doc) > 40, f"{m}/__init__.py: a docstring saying what lives there"


def test_the_map_names_real_files():
    """src/README.md (the newcomer's map) names only files and modules that exist."""
    import re

    text = (REPO / "src" / "README.md").read_text()
    missing = [p for p in re.findall(r"(src/[\w./-]+\.(?:py|md|yaml|msg))", text)
               if not (REPO / p).exists()]
    missing += [p for p in re.findall(r"(src/[\w./-]+/)", text) if not (REPO / p).is_dir()]
    for name in re.findall(r"\b(sma_(?:plant|ekf|controller)(?:\.\w+)+)", text):
        if name not in MODULES and name.rpartition(".")[0] not in MODULES:
            missing.append(name)
    assert not missing, f"src/README.md names what does not exist: {missing}"
