# Launch the SMA node graph for one scenario (the same graph and parameters as
# `ros2 run sma_controller bringup`):
#
#   ros2 launch sma_controller closed_loop.launch.py
#   ros2 launch sma_controller closed_loop.launch.py scenario:=p5_case3 clock:=lockstep \
#       controller:=fixed duration:=600.0 record:=/tmp/p5c3
#   ros2 launch sma_controller closed_loop.launch.py plant:=serial port:=/dev/ttyACM0
#   ros2 launch sma_controller closed_loop.launch.py compose:=true   # one process
#
# Arguments: scenario (an installed scenario name or a YAML file), clock (lockstep |
# realtime), controller (variable | fixed), duration [s] (empty: the scenario's; 0: run
# until Ctrl-C), namespace, record (a run directory: the bag is written to <record>/bag by
# recorder_node; empty: no recording), plant (sim: plant_node | serial: serial_driver_node
# on the board at port; serial runs in real time only), rt_priority (SCHED_FIFO priority
# 1..99 of every node but the recorder, through `chrt -f N`, as the bring-up's
# --priority rt:N; empty: normal scheduling; needs CAP_SYS_NICE or an rtprio limit),
# compose (true: the nodes in ONE process with one executor, the executable
# composed_graph given each node's own params file, as `bringup --compose`: the same node
# names, parameters, topics and QoS; rclpy nodes cannot be loaded into Jazzy's C++
# component container, so composed_graph stands for the container; the recorder stays
# its own process).
# The node parameters are computed by sma_controller.graph.bringup.node_parameters from the
# scenario, exactly as the bring-up script does; the plant holds its first tick until
# every subscriber of `strain` is matched (start_after_subscribers), and the launch shuts
# down when the plant exits at the end of `duration`.

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, OpaqueFunction, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _graph(context, *args, **kwargs):
    import os
    from pathlib import Path

    from sma_controller.graph.bringup import (
        EXECUTABLES,
        PLANTS,
        RECORD_QOS_DEPTH,
        RECORD_QOS_DEPTH_COMPOSED,
        Scenario,
        expand_covariances,
        node_parameters,
        open_loop_pulses,
    )

    def arg(name):
        return LaunchConfiguration(name).perform(context)

    sc = Scenario.load(arg("scenario"))
    clock = arg("clock") or sc.clock
    controller = arg("controller") or sc.controller
    duration = float(arg("duration")) if arg("duration") else sc.duration
    namespace = "/" + arg("namespace").strip("/")
    record = arg("record")
    plant = arg("plant") or "sim"
    port = arg("port")
    if plant not in PLANTS:
        raise RuntimeError(f"plant:={plant}: expected one of {', '.join(PLANTS)}")
    if plant == "serial":
        if not port:
            raise RuntimeError("plant:=serial needs port:=PATH (the board's serial device)")
        if arg("clock") == "lockstep":
            raise RuntimeError("plant:=serial runs in real time only (clock:=realtime)")
        clock = "realtime"  # a board has a wall clock only
    rt = arg("rt_priority").strip()
    if rt and not (rt.isdigit() and 1 <= int(rt) <= 99):
        raise RuntimeError(f"rt_priority:={rt}: expected 1..99 (or empty)")

    compose = arg("compose").strip().lower() in ("true", "1", "yes")
    roles = [r for r in sc.graph if r != "plant"]
    if record:
        roles.insert(0, "recorder")
    actions = []
    composed = []  # compose:=true: (role, params) of the nodes of the one process
    for role in roles + ["plant"]:
        package, executable = PLANTS[plant] if role == "plant" else EXECUTABLES[role]
        params = node_parameters(sc, role, clock, controller, duration)
        if role == "open_loop":
            params.update(open_loop_pulses(sc, duration))
        if role == "estimator":
            params = expand_covariances(params)
        if record and (role != "recorder" or compose):  # as Bringup.plan
            params.setdefault("qos_depth",
                              RECORD_QOS_DEPTH_COMPOSED if compose else RECORD_QOS_DEPTH)
        if role == "plant" and plant == "serial":
            params["port"] = port
        if role == "plant":
            params.setdefault("start_after_subscribers", len(roles))
            if record:
                params.setdefault("start_after_state_subscribers", 1)
        if role == "recorder":
            Path(record).mkdir(parents=True, exist_ok=True)
            scenario_file = Path(record) / "scenario.yaml"
            scenario_file.write_text(sc.text, encoding="utf-8")
            params["output"] = str(Path(record) / "bag")
            params["custom_data_file"] = str(scenario_file)
        extra = {"prefix": f"chrt -f {int(rt)}"} if rt and role != "recorder" else {}
        if not record and "RMW_FASTRTPS_PUBLICATION_MODE" not in os.environ:  # bring-up env()
            extra["additional_env"] = {"RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS"}
        if compose and role != "recorder":
            composed.append((role, params))
            if role != "plant":
                continue
            node = _composed_node(composed, namespace, plant, record, extra)
        else:
                node = Node(package=package, executable=executable, namespace=namespace,
                        parameters=[params], output="screen", emulate_tty=True, **extra)
        actions.append(node)
        if role == "plant" and duration > 0.0:
            # the plant exits when the duration is reached: end the whole launch
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=node, on_exit=[EmitEvent(event=Shutdown(
                    reason="plant reached its duration"))])))
    return actions


def _composed_node(composed, namespace, plant, record, extra):
    """One composed_graph process running the nodes of ``composed`` [(role, params)], each
    with its own params file (written to <record>/params, or a temporary directory)."""
    import tempfile
    from pathlib import Path

    from sma_controller.graph.bringup import write_params_file

    folder = Path(record) / "params" if record else Path(tempfile.mkdtemp(prefix="sma_launch_"))
    args = [f"{role}={write_params_file(folder / f'{role}.yaml', params)}"
            for role, params in composed]
    args += ["--namespace", namespace, "--plant", plant]
    if record:
        args += ["--wait-matched", "60"]  # the recorder matches every output first
    return Node(package="sma_controller", executable="composed_graph", arguments=args,
                output="screen", emulate_tty=True, **extra)


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="p6_square",
                              description="scenario name (config/scenarios) or YAML file"),
        DeclareLaunchArgument("clock", default_value="",
                              description="lockstep | realtime (default: the scenario's)"),
        DeclareLaunchArgument("controller", default_value="",
                              description="variable | fixed (default: the scenario's)"),
        DeclareLaunchArgument("duration", default_value="",
                              description="simulated time [s] (default: the scenario's)"),
        DeclareLaunchArgument("namespace", default_value="/sma",
                              description="namespace of the graph"),
        DeclareLaunchArgument("record", default_value="",
                              description="run directory for the bag (empty: no bag)"),
        DeclareLaunchArgument("plant", default_value="sim",
                              description="sim (plant_node) | serial (serial_driver_node)"),
        DeclareLaunchArgument("port", default_value="",
                              description="plant:=serial: the board's serial device"),
        DeclareLaunchArgument("rt_priority", default_value="",
                              description="SCHED_FIFO priority 1..99 of the nodes (chrt -f); "
                                          "empty: normal scheduling"),
        DeclareLaunchArgument("compose", default_value="false",
                              description="true: every node but the recorder in one process "
                                          "with one executor (composed_graph)"),
        OpaqueFunction(function=_graph),
    ])
