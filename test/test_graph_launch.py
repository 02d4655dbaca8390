"""share/sma_controller/launch/closed_loop.launch.py, the launch file of the graph.

launch and launch_ros cannot be installed here, so the file is checked without them:
it is installed, compiles, defines generate_launch_description, and, run against minimal
stand-ins of the launch / launch_ros classes it uses (which accept only the keyword
arguments of the real ones), it starts the executables that ros2run resolves with the
same parameters as the bring-up script for the same scenario and options.
"""

from __future__ import annotations

import ast
import importlib.util
import sys
import types
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_share_directory

from sma_controller.graph.bringup import Bringup, RunOptions, Scenario

LAUNCH = Path(get_package_share_directory("sma_controller")) / "launch" / \
    "closed_loop.launch.py"

# keyword arguments of the real classes (launch 3.4 / launch_ros 0.26, Jazzy)
NODE_KW = {"executable", "package", "name", "namespace", "exec_name", "parameters",
           "remappings", "ros_arguments", "arguments", "output", "emulate_tty", "on_exit",
           "respawn", "respawn_delay", "sigterm_timeout", "sigkill_timeout", "cwd", "env",
           "additional_env", "prefix", "log_cmd", "condition"}
ARG_KW = {"default_value", "description", "choices", "condition"}


class _Recorder:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stubs() -> dict[str, types.ModuleType]:
    launch = types.ModuleType("launch")
    actions = types.ModuleType("launch.actions")
    handlers = types.ModuleType("launch.event_handlers")
    events = types.ModuleType("launch.events")
    subs = types.ModuleType("launch.substitutions")
    ros = types.ModuleType("launch_ros")
    ros_actions = types.ModuleType("launch_ros.actions")

    class LaunchDescription(_Recorder):
        pass

    class DeclareLaunchArgument(_Recorder):
        def __init__(self, name, **kwargs):
            assert set(kwargs) <= ARG_KW, kwargs
            super().__init__(name, **kwargs)
            self.name = name

    class OpaqueFunction(_Recorder):
        def __init__(self, *, function, args=None, kwargs=None):
            super().__init__(function=function)
            self.function = function

    class LaunchConfiguration(_Recorder):
        def __init__(self, variable_name, **kwargs):
            super().__init__(variable_name, **kwargs)
            self.name = variable_name

        def perform(self, context):
            return context.launch_configurations[self.name]

    class Node(_Recorder):
        def __init__(self, **kwargs):
            assert set(kwargs) <= NODE_KW, set(kwargs) - NODE_KW
            assert "executable" in kwargs and "package" in kwargs
            super().__init__(**kwargs)

    class RegisterEventHandler(_Recorder):
        pass

    class EmitEvent(_Recorder):
        def __init__(self, *, event, **kwargs):
            super().__init__(event=event, **kwargs)

    class OnProcessExit(_Recorder):
        def __init__(self, *, target_action=None, on_exit=None, **kwargs):
            super().__init__(target_action=target_action, on_exit=on_exit, **kwargs)

    class Shutdown(_Recorder):
        def __init__(self, *, reason="reason not given"):
            super().__init__(reason=reason)

    launch.LaunchDescription = LaunchDescription
    actions.DeclareLaunchArgument = DeclareLaunchArgument
    actions.OpaqueFunction = OpaqueFunction
    actions.RegisterEventHandler = RegisterEventHandler
    actions.EmitEvent = EmitEvent
    handlers.OnProcessExit = OnProcessExit
    events.Shutdown = Shutdown
    subs.LaunchConfiguration = LaunchConfiguration
    ros_actions.Node = Node
    launch.actions, launch.event_handlers, launch.events = actions, handlers, events
    launch.substitutions, ros.actions = subs, ros_actions
    return {"launch": launch, "launch.actions": actions, "launch.event_handlers": handlers,
            "launch.events": events, "launch.substitutions": subs, "launch_ros": ros,
            "launch_ros.actions": ros_actions}


def test_launch_file_is_installed_and_valid_python():
    src = Path(__file__).resolve().parents[1] / "src" / "sma_controller" / "launch" / \
        "closed_loop.launch.py"
    assert LAUNCH.is_file() and LAUNCH.resolve().read_text() == src.read_text()
    tree = ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))
    compile(tree, str(LAUNCH), "exec")
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in names
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {"launch", "launch.actions", "launch_ros.actions"} <= imported


def _launch(monkeypatch, config: dict[str, str]):
    for name, mod in _stubs().items():
        monkeypatch.setitem(sys.modules, name, mod)
    spec = importlib.util.spec_from_file_location("closed_loop_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ld = mod.generate_launch_description()
    entities = ld.args[0]
    defaults = {e.name: e.kwargs["default_value"] for e in entities
                if type(e).__name__ == "DeclareLaunchArgument"}
    context = types.SimpleNamespace(launch_configurations=defaults | config)
    opaque = [e for e in entities if type(e).__name__ == "OpaqueFunction"]
    assert len(opaque) == 1
    return defaults, opaque[0].function(context)


@pytest.mark.parametrize(("scenario", "clock", "controller", "duration"), [
    ("p5_case3", "lockstep", "fixed", "30.0"),
    ("p6_square", "realtime", "variable", "60.0"),
    ("p3_h15", "lockstep", "", ""),
])
def test_launch_starts_the_bringup_graph(monkeypatch, ros2run, tmp_path, scenario, clock,
                                         controller, duration):
    defaults, actions = _launch(monkeypatch, {"scenario": scenario, "clock": clock,
                                              "controller": controller,
                                              "duration": duration, "record": ""})
    assert set(defaults) == {"scenario", "clock", "controller", "duration", "namespace",
                             "record", "plant", "port", "rt_priority", "compose"}
    nodes = [a for a in actions if type(a).__name__ == "Node"]
    sc = Scenario.load(scenario)
    plan = Bringup(RunOptions(scenario=sc, clock=clock or sc.clock,
                              controller=controller or sc.controller,
                              duration=float(duration) if duration else sc.duration,
                              log_dir=tmp_path))
    children = {c.executable: c for c in plan.plan()}
    assert {n.kwargs["executable"] for n in nodes} == set(children)
    for n in nodes:
        kw = n.kwargs
        exe = ros2run.resolve(kw["package"], kw["executable"])
        assert exe == children[kw["executable"]].path
        assert kw["namespace"] == "/sma"
        (params,) = kw["parameters"]
        assert params == plan.node_params[children[kw["executable"]].role], kw["executable"]
    # the launch ends when the plant exits at its duration
    handlers = [a for a in actions if type(a).__name__ == "RegisterEventHandler"]
    assert len(handlers) == 1
    target = handlers[0].args[0].kwargs["target_action"]
    assert target.kwargs["executable"] == "plant_node"


def test_launch_with_recording(monkeypatch, tmp_path):
    _defaults, actions = _launch(monkeypatch, {"scenario": "p6_square",
                                               "record": str(tmp_path / "run")})
    by = {a.kwargs["executable"]: a.kwargs["parameters"][0] for a in actions
          if type(a).__name__ == "Node"}
    assert by["recorder_node"]["output"] == str(tmp_path / "run" / "bag")
    assert Path(by["recorder_node"]["custom_data_file"]).is_file()
    assert by["plant_node"]["start_after_subscribers"] == 5
    assert by["plant_node"]["start_after_state_subscribers"] == 1
    assert all(p.get("qos_depth") == 1000 for e, p in by.items() if e != "recorder_node")


def test_launch_with_the_serial_driver(monkeypatch, ros2run, tmp_path):
    """plant:=serial port:=PATH starts serial_driver_node with the bring-up's parameters
    for --plant serial --port PATH, in real time; a missing port or lockstep is refused."""
    _defaults, actions = _launch(monkeypatch, {"scenario": "p6_square", "plant": "serial",
                                               "port": "/dev/ttyACM7"})
    nodes = {a.kwargs["executable"]: a for a in actions if type(a).__name__ == "Node"}
    assert "plant_node" not in nodes and "serial_driver_node" in nodes
    drv = nodes["serial_driver_node"].kwargs
    assert ros2run.resolve(drv["package"], drv["executable"])
    sc = Scenario.load("p6_square")
    plan = Bringup(RunOptions(scenario=sc, clock="realtime", controller=sc.controller,
                              duration=sc.duration, plant="serial", port="/dev/ttyACM7",
                              log_dir=tmp_path))
    children = {c.executable: c for c in plan.plan()}
    assert set(nodes) == set(children)
    for exe, n in nodes.items():
        assert n.kwargs["parameters"][0] == plan.node_params[children[exe].role], exe
    assert drv["parameters"][0]["port"] == "/dev/ttyACM7"
    with pytest.raises(RuntimeError, match="port"):
        _launch(monkeypatch, {"scenario": "p6_square", "plant": "serial"})
    with pytest.raises(RuntimeError, match="real time"):
        _launch(monkeypatch, {"scenario": "p6_square", "plant": "serial",
                              "port": "/dev/ttyACM7", "clock": "lockstep"})
    with pytest.raises(RuntimeError, match="plant:=usb"):
        _launch(monkeypatch, {"scenario": "p6_square", "plant": "usb"})


def test_launch_real_time_priority(monkeypatch):
    """rt_priority:=N prefixes every node but the recorder with `chrt -f N`."""
    _d, actions = _launch(monkeypatch, {"scenario": "p6_square", "clock": "realtime",
                                        "rt_priority": "50"})
    nodes = [a.kwargs for a in actions if type(a).__name__ == "Node"]
    assert nodes and all(n.get("prefix") == "chrt -f 50" for n in nodes)
    _d, actions = _launch(monkeypatch, {"scenario": "p6_square"})
    assert all("prefix" not in a.kwargs for a in actions if type(a).__name__ == "Node")
    with pytest.raises(RuntimeError, match="rt_priority"):
        _launch(monkeypatch, {"scenario": "p6_square", "rt_priority": "120"})


@pytest.mark.parametrize("record", [False, True])
def test_launch_composed(monkeypatch, ros2run, tmp_path, record):
    """compose:=true: one composed_graph process (resolved like ros2 run) given each node's
    own params file with the bring-up's parameters (the recorder its own process); the
    launch ends when that process exits."""
    import yaml

    run = tmp_path / "run"
    _d, actions = _launch(monkeypatch, {"scenario": "p5_case3", "clock": "lockstep",
                                        "compose": "true",
                                        "record": str(run) if record else ""})
    nodes = {a.kwargs["executable"]: a.kwargs for a in actions if type(a).__name__ == "Node"}
    assert set(nodes) == ({"composed_graph", "recorder_node"} if record
                          else {"composed_graph"})
    kw = nodes["composed_graph"]
    assert ros2run.resolve(kw["package"], kw["executable"])
    from sma_controller.graph.composed_graph import parse_args

    opts, ros = parse_args(list(kw["arguments"]))
    assert ros == [] and opts.namespace == "/sma" and opts.plant == "sim"
    assert (opts.wait_matched > 0) == record
    sc = Scenario.load("p5_case3")
    plan = Bringup(RunOptions(scenario=sc, clock="lockstep", controller=sc.controller,
                              duration=sc.duration, log_dir=tmp_path / "plan",
                              record=(tmp_path / "plan_run") if record else None,
                              compose=True))
    plan.plan()
    files = dict(opts.nodes)
    assert set(files) == set(plan.node_params) - {"recorder"}
    for role, path in files.items():
        doc = yaml.safe_load(Path(path).read_text())["/**"]["ros__parameters"]
        want = yaml.safe_load(Path(plan.params_dir / f"{role}.yaml").read_text())[
            "/**"]["ros__parameters"]
        assert doc == want, role
    handlers = [a for a in actions if type(a).__name__ == "RegisterEventHandler"]
    assert [h.args[0].kwargs["target_action"].kwargs["executable"] for h in handlers] == [
        "composed_graph"]
