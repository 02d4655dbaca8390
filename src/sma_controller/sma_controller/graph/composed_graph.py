"""composed_graph: the loop's nodes in ONE process with ONE executor (GRAPH.md "Processes
or one process"), as a ROS 2 component container runs components.

    composed_graph [--namespace NS] [--executor events|single|lean] [--plant sim|serial]
        [--wait-matched S] [--no-intra-process]
        ROLE=PARAMS_FILE [ROLE=PARAMS_FILE ...] [--ros-args ...]
    ros2 run sma_controller composed_graph ...            (the installed executable)
    python -m sma_controller.bringup SCENARIO --compose   (writes the params files)
    ros2 launch sma_controller closed_loop.launch.py compose:=true

ROLE is one of plant, estimator, zone_selector, controller, reference, open_loop (the
bring-up's roles); PARAMS_FILE is that node's own ROS params file, the one the bring-up
gives the node's own process in the separate-process graph. Every node is built from its
own node class (:class:`sma_plant.nodes.plant_node.PlantNode`, ...) with node-local arguments
``--ros-args --params-file PARAMS_FILE -r __ns:=NS``, so each keeps its name, namespace,
parameters (and parameter services), topics, QoS and /diagnostics: ``ros2 node list``,
``ros2 topic info -v``, a recorder or a remote node see the graph of the separate
processes. Only the process is shared: one DDS participant, one executor thread (plus the
plant's real-time ticker thread), no inter-process hops.

Intra-process delivery (default; ``--no-intra-process``: DDS only): a message that one node
publishes is handed to the callbacks of the other nodes' subscriptions in this process
directly, and published on DDS for everyone else
(:class:`sma_plant.ros.intra_process.IntraProcessBus`, as rclcpp's intra-process comms); the
local subscriptions drop their own process's DDS copies and take the samples of other
processes' publishers from DDS as usual. The nodes' /clock subscriptions (rclpy's
TimeSource, ``use_sim_time``) are taken onto the bus as well.

Why not a C++ component container: on Jazzy, ``rclcpp_components`` containers load C++
classes only; rclpy nodes cannot be loaded into them (there is no Python component
container in Jazzy). This executable is the Python equivalent of the container plus the
``ComposableNode`` descriptions, and the launch file's ``compose:=true`` starts it with the
same per-node params files instead of one process per node.

Start order (what the bring-up does with separate processes): the downstream nodes are
built first, then, with ``--wait-matched S``, the process spins until every loop topic
that a downstream node publishes has a matched subscription (a recorder started before
this process; at most S seconds), then the plant is built; the plant holds its first tick
until every ``strain`` subscriber is matched (its ``start_after_subscribers``). When the
plant asks to stop (its ``duration``), the other nodes are spun ``--drain`` s more so that
they answer the last tick, then every node is closed and destroyed. SIGINT / SIGTERM stop
it the same way. Exit status: 0, 2 for invalid parameters (the reason printed), or the
plant's exit code.

The recorder stays its own process (it writes files and is no part of the loop).
"""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from sma_controller.graph.bringup.processes import EXECUTORS

#: role -> (module, class): the node classes of the separate executables
NODE_CLASSES: dict[str, tuple[str, str]] = {
    "plant": ("sma_plant.nodes.plant_node", "PlantNode"),
    "estimator": ("sma_ekf.nodes.ekf_node", "EkfNode"),
    "zone_selector": ("sma_controller.nodes.zone_selector_node", "ZoneSelectorNode"),
    "controller": ("sma_controller.nodes.controller_node", "ControllerNode"),
    "reference": ("sma_controller.nodes.reference_node", "ReferenceNode"),
    "open_loop": ("sma_controller.nodes.open_loop_node", "OpenLoopNode"),
}
SERIAL_PLANT = ("sma_plant.board.driver_node", "SerialDriverNode")
#: the loop topics (relative names) whose publishers --wait-matched waits for
LOOP_OUTPUTS = ("estimate", "zone", "reference", "voltage_cmd", "controller/status")


def node_class(role: str, plant: str = "sim") -> type:
    """The node class of ``role`` (``plant`` with ``plant='serial'``: the driver)."""
    import importlib

    if role not in NODE_CLASSES:
        raise ValueError(f"unknown role {role!r} (known: {', '.join(NODE_CLASSES)})")
    module, name = SERIAL_PLANT if (role == "plant" and plant == "serial") \
        else NODE_CLASSES[role]
    return getattr(importlib.import_module(module), name)


def node_arguments(params_file: str | Path, namespace: str) -> list[str]:
    """The node-local ROS arguments of one node: what its own process gets on the
    command line from the bring-up."""
    return ["--ros-args", "--params-file", str(params_file), "-r", f"__ns:={namespace}"]


def parse_args(argv: list[str]) -> tuple[argparse.Namespace, list[str]]:
    """(options, global ROS arguments: everything from ``--ros-args`` on)."""
    ros: list[str] = []
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        argv, ros = argv[:i], argv[i:]
    ap = argparse.ArgumentParser(prog="composed_graph", description=__doc__.split("\n")[0])
    ap.add_argument("nodes", nargs="+", metavar="ROLE=PARAMS_FILE")
    ap.add_argument("--namespace", default="/sma")
    ap.add_argument("--executor", choices=EXECUTORS, default="events",
                    help="the one executor of every node: events (default), single or lean")
    ap.add_argument("--plant", choices=("sim", "serial"), default="sim")
    ap.add_argument("--wait-matched", type=float, default=0.0, metavar="S",
                    help="before the plant: wait up to S s until every loop output has a "
                         "matched subscription (a recorder); 0: do not wait")
    ap.add_argument("--intra-process", action=argparse.BooleanOptionalAction, default=True,
                    help="deliver messages between the nodes of this process directly "
                         "(and on DDS for the others; default: on)")
    ap.add_argument("--drain", type=float, default=0.5, metavar="S",
                    help="spin S s after the plant stopped, so the last tick is answered")
    ns = ap.parse_args(argv)
    pairs = []
    for item in ns.nodes:
        role, sep, path = item.partition("=")
        if not sep or not path:
            ap.error(f"{item!r}: expected ROLE=PARAMS_FILE")
        if role not in NODE_CLASSES:
            ap.error(f"{item!r}: unknown role (known: {', '.join(NODE_CLASSES)})")
        if not Path(path).is_file():
            ap.error(f"{item!r}: no such params file")
        pairs.append((role, path))
    if "plant" not in [r for r, _ in pairs]:
        ap.error("the plant is needed")
    ns.nodes = pairs
    return ns, ros


class ComposedGraph:
    """The nodes of ``nodes`` ([(role, params file)]) in one context and one executor.

    ``build()`` creates the downstream nodes, ``build_plant()`` the plant (after the
    optional :meth:`wait_matched`); :meth:`spin_until_done` spins until the plant stops
    or ``stop`` is set; :meth:`close` closes and destroys every node (plant first)."""

    def __init__(self, nodes: list[tuple[str, str]], namespace: str = "/sma",
                 executor: str = "events", plant: str = "sim",
                 intra_process: bool = True) -> None:
        from sma_plant.ros.intra_process import IntraProcessBus
        from sma_plant.ros.node_util import make_executor

        self.specs = list(nodes)
        self.namespace = namespace
        self.plant_kind = plant
        self.nodes: dict[str, Any] = {}
        self.executor = make_executor(executor)
        self.bus = IntraProcessBus(self.executor) if intra_process else None
        self.stop = threading.Event()

    def _make(self, role: str, params_file: str) -> Any:
        cls = node_class(role, self.plant_kind)
        from sma_plant.ros import intra_process

        kw: dict[str, Any] = {"cli_args": node_arguments(params_file, self.namespace)}
        intra_process.install(self.bus)
        try:
            node = cls(**kw)
        finally:
            intra_process.install(None)
        if self.bus is not None:
            self.bus.adopt_clock(node)
        self.nodes[role] = node
        self.executor.add_node(node)
        return node

    def build(self) -> None:
        """Every node but the plant, in the order given."""
        for role, path in self.specs:
            if role != "plant":
                self._make(role, path)

    def build_plant(self) -> Any:
        return self._make("plant", dict(self.specs)["plant"])

    def loop_publishers(self) -> list[Any]:
        """The publishers of the loop outputs of the downstream nodes."""
        pubs = []
        for node in self.nodes.values():
            for pub in getattr(node, "publishers", []):
                name = pub.topic_name
                if any(name == f"{self.namespace.rstrip('/')}/{t}" for t in LOOP_OUTPUTS):
                    pubs.append(pub)
        return pubs

    def wait_matched(self, timeout: float) -> bool:
        """Spin until every loop output publisher has a matched subscription (True), or
        ``timeout`` s passed (False)."""
        end = time.monotonic() + timeout
        pubs = self.loop_publishers()
        while time.monotonic() < end and not self.stop.is_set():
            if all(p.get_subscription_count() >= 1 for p in pubs):
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return all(p.get_subscription_count() >= 1 for p in pubs)

    def plant_done(self) -> bool:
        plant = self.nodes.get("plant")
        return plant is not None and bool(getattr(plant, "shutdown_requested", False))

    def spin_until_done(self, drain_s: float = 0.5) -> None:
        """Spin until the plant asks to stop (or ``stop``), then ``drain_s`` s more so that
        the downstream nodes answer the plant's last tick.

        The executor spins inside its own loop (:func:`sma_plant.ros.node_util.spin_until`: no
        return to Python between callbacks; a 10 Hz steady timer on the plant node ends
        it)."""
        import rclpy

        from sma_plant.ros.node_util import spin_until

        bus = self.bus
        spin_until(self.executor, self.nodes["plant"],
                   lambda: self.stop.is_set() or self.plant_done()
                   or (bus is not None and bus.error is not None))
        if bus is not None and bus.error is not None:
            raise bus.error  # a node's callback failed (as in its own process)
        if self.plant_done() and not self.stop.is_set():
            end = time.monotonic() + drain_s
            while rclpy.ok() and time.monotonic() < end:
                self.executor.spin_once(timeout_sec=0.02)

    def exit_code(self) -> int:
        return max((int(getattr(n, "exit_code", 0)) for n in self.nodes.values()), default=0)

    def close(self) -> None:
        """``close()`` of every node that has one (the plant first: it stops its ticker and
        waits until its last samples are acknowledged), then ``destroy_node``."""
        order = sorted(self.nodes, key=lambda r: r != "plant")
        for role in order:
            closer = getattr(self.nodes[role], "close", None)
            if closer is not None:
                closer()
        for role in order:
            if self.bus is not None:
                self.bus.remove_node(self.nodes[role])
            self.executor.remove_node(self.nodes[role])
            self.nodes[role].destroy_node()
        self.nodes.clear()


def main(args: list[str] | None = None) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from sma_plant.ros.node_util import SWITCH_INTERVAL_S, ParameterError

    argv = list(sys.argv[1:] if args is None else args)
    ns, ros_args = parse_args(argv)
    rclpy.init(args=["composed_graph", *ros_args],
               signal_handler_options=SignalHandlerOptions.NO)
    graph = ComposedGraph(ns.nodes, ns.namespace, ns.executor, ns.plant, ns.intra_process)
    previous = {s: signal.signal(s, lambda *_: graph.stop.set())
                for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            graph.build()
            if ns.wait_matched > 0 and not graph.wait_matched(ns.wait_matched):
                print("[composed_graph] not every loop output matched a subscription after "
                      f"{ns.wait_matched:g} s: starting the plant anyway", flush=True)
            if graph.stop.is_set():
                return 130
            graph.build_plant()
        except (ParameterError, ValueError) as exc:
            print(f"[FATAL] invalid parameters: {exc}", flush=True)
            return 2
        gc.freeze()  # as node_util.spin: no full collection stalls the 200 Hz loop
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        try:
            graph.spin_until_done(ns.drain)
        except KeyboardInterrupt:
            pass
        return graph.exit_code()
    finally:
        graph.close()
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)


if __name__ == "__main__":
    raise SystemExit(main())
