"""bringup: start the SMA node graph for one scenario, as separate processes (or composed
in one process with ``--compose``).

    python -m sma_controller.bringup [SCENARIO] [--clock lockstep|realtime]
        [--controller variable|fixed] [--duration S] [--record DIR] [--compose]
        [--plant sim | --plant serial --port PATH] [--domain-id N|auto]
        [--namespace NS] [--param ROLE.NAME=VALUE ...] [--excursion S] [--dry-run]
    ros2 run sma_controller bringup ...          (the installed executable)

SCENARIO is a scenario name (``config/scenarios/<name>.yaml`` installed in
share/sma_controller, e.g. ``p6_square``) or the path of a scenario YAML (format:
``config/scenarios/README.md``). The bring-up

1. resolves every executable the way ``ros2 run <pkg> <exe>`` does (ament index prefix of
   the package, then ``lib/<pkg>/<exe>``): plant_node (or a hardware driver,
   ``--plant serial``), ekf_node, zone_selector_node, controller_node, reference_node
   and, with ``--record``, recorder_node;
2. writes one ROS params file per node (``/**: ros__parameters:``): the scenario's
   ``common`` section, then the node's own section, then what the command line fixes:
   ``clock``, ``use_sim_time`` (true for every node but the plant in lockstep),
   ``duration`` (plant), ``controller`` (controller), then ``--param`` overrides
   (``--excursion S`` amounts to three of them,
   :func:`~sma_controller.graph.bringup.scenario.excursion_overrides`: the controller's
   calibration excursion over [R, R + S) after the reference's delay R, and the
   reference's delay R + S);
3. starts the recorder (if any) and waits for its subscriptions, starts the downstream
   nodes and waits until they all subscribe ``strain``, then starts the plant, each as
   ``<exe> --ros-args --params-file <file> -r __ns:=<namespace>`` in the chosen
   ROS_DOMAIN_ID, stdout and stderr into ``<logs>/<role>.log``;
4. shows progress (simulated time / duration, ticks per second, the real-time factor)
   from the plant's /diagnostics;
5. stops when the plant exits (it does at ``duration``), on Ctrl-C / SIGTERM, or when a
   node dies: SIGINT to every node (the recorder last, so it closes the bag after the
   last message), SIGTERM after ``--stop-timeout`` s, then SIGKILL;
6. prints the figures: lockstep speed factor; in real time the plant's tick rate, late
   ticks, missed commands, strain-to-voltage latency p50/p99 (measured in the plant);
   CPU per node over the run (``/proc/<pid>/stat`` utime + stime) and the bag's message
   counts. With ``--record DIR`` they are also written to ``DIR/run.json``.

With ``--compose`` the nodes of steps 1-3 run in ONE process with one executor
(:mod:`sma_controller.graph.composed_graph`, the executable ``composed_graph``, given the same
per-node params files): same node names, parameters, topics and QoS; the recorder stays
its own process. Its figures are those of the one process (role ``graph``).

Exit status: 0 done, 1 a node died or did not stop cleanly (the message names it and
shows the end of its log), 2 bad arguments / scenario / missing executable, 130
interrupted.

``--record DIR`` makes DIR a run directory: ``DIR/bag`` (rosbag2, MCAP, metadata v9:
every graph topic, see :mod:`sma_controller.graph.recorder`), ``DIR/logs``, ``DIR/params`` and
``DIR/run.json``. ``python -m sma_controller.report DIR --out OUT`` turns it into the
offline runner's metrics.json and plots.

The package's modules (import from the package; the modules import each other by their full path):

* ``sma_controller.graph.bringup.scenario``: Scenarios and node parameters: YAML
  loading, overrides, the parameter files of a run.
* ``sma_controller.graph.bringup.monitor``: Monitoring a run: the plant's status and
  log, recorder matches, progress.
* ``sma_controller.graph.bringup.processes``: Process supervision: executables, child
  processes, real-time priority, the Bringup run itself.
* ``sma_controller.graph.bringup.cli``: ``python -m sma_controller.bringup``: the
  command line.
"""

from sma_controller.graph.bringup.scenario import (
    ROLES,
    OPTIONAL_ROLES,
    PLANTS,
    DEFAULT_NAMESPACE,
    DEFAULT_SCENARIO,
    EXIT_OK,
    EXIT_FAILED,
    EXIT_USAGE,
    EXIT_INTERRUPTED,
    BringupError,
    load_yaml,
    scenarios_dir,
    scenario_names,
    scenario_path,
    Scenario,
    parse_overrides,
    node_parameters,
    excursion_overrides,
    open_loop_pulses,
    expand_covariances,
    write_params_file,
)
from sma_controller.graph.bringup.monitor import (
    plant_status,
    parse_plant_log,
    recorder_matches,
    Monitor,
)
from sma_controller.graph.bringup.processes import (
    EXECUTABLES,
    RECORD_QOS_DEPTH,
    RECORD_QOS_DEPTH_COMPOSED,
    LOG_FORMAT,
    FASTRTPS_PUBLICATION_MODE,
    executable_paths,
    resolve_executable,
    cpu_seconds,
    AUTO_RT_PRIORITY,
    rt_permitted,
    parse_priority,
    priority_text,
    child_setup,
    Child,
    stop_children,
    RunOptions,
    COMPOSED_ROLE,
    EXECUTORS,
    Bringup,
)
from sma_controller.graph.bringup.cli import (
    build_parser,
    domain_id,
    options_from_args,
    main,
)

__all__ = [
    "ROLES",
    "OPTIONAL_ROLES",
    "PLANTS",
    "DEFAULT_NAMESPACE",
    "DEFAULT_SCENARIO",
    "EXIT_OK",
    "EXIT_FAILED",
    "EXIT_USAGE",
    "EXIT_INTERRUPTED",
    "BringupError",
    "load_yaml",
    "scenarios_dir",
    "scenario_names",
    "scenario_path",
    "Scenario",
    "parse_overrides",
    "node_parameters",
    "excursion_overrides",
    "open_loop_pulses",
    "expand_covariances",
    "write_params_file",
    "plant_status",
    "parse_plant_log",
    "recorder_matches",
    "Monitor",
    "EXECUTABLES",
    "RECORD_QOS_DEPTH",
    "RECORD_QOS_DEPTH_COMPOSED",
    "LOG_FORMAT",
    "FASTRTPS_PUBLICATION_MODE",
    "executable_paths",
    "resolve_executable",
    "cpu_seconds",
    "AUTO_RT_PRIORITY",
    "rt_permitted",
    "parse_priority",
    "priority_text",
    "child_setup",
    "Child",
    "stop_children",
    "RunOptions",
    "COMPOSED_ROLE",
    "EXECUTORS",
    "Bringup",
    "build_parser",
    "domain_id",
    "options_from_args",
    "main",
]
