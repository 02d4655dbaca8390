"""recorder: every topic of the SMA graph into a rosbag2 bag (MCAP storage, metadata
version 9) written with the ``rosbags`` library, as ``ros2 bag record -s mcap`` would.

Two layers:

* :class:`BagWriter` (no rclpy): a rosbags ``Writer`` (version 9, storage plugin mcap) with
  the graph's connections (topic name, type, message definition and RIHS01 hash from a
  typestore that knows ``sma_msgs``: :func:`typestore`), ``write(topic, t_ns, cdr)`` and
  the per-topic counts. :func:`graph_topics` lists the topics of GRAPH.md resolved in a
  namespace.
* :class:`RecorderNode` (``recorder_node`` executable, node ``recorder`` in /sma):
  subscribes to every graph topic with ``raw=True`` (the serialized CDR bytes go into the
  bag unchanged: no deserialisation, so the recorder costs little and a float is stored
  bitwise), RELIABLE and KEEP_LAST(``qos_depth``, 1000 by default) so that it never
  drops a sample of a reliable publisher as long as it keeps up within the publisher's own
  history depth. /clock (best effort, plant in lockstep only) is optional
  (``record_clock``). On shutdown it closes the bag (metadata.yaml written) and logs the
  count per topic; ``counts_file`` (optional) receives them as JSON.

Log time of each message: the wall-clock (system) time at reception [ns since the epoch],
as ``ros2 bag record`` does without ``--use-sim-time``. The tick time is in every message's
header and ``tick`` field; the report orders by ``tick``.

Run: ``ros2 run sma_controller recorder_node --ros-args -p output:=/tmp/run1/bag``
(``output`` must not exist). ``custom_data_file``: a text file (e.g. the scenario YAML
the bring-up used) stored in the bag's ``custom_data`` under ``sma.scenario``.
"""

from __future__ import annotations

import importlib
import json
import threading
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

#: topics of GRAPH.md: (name relative to the graph's namespace or absolute, type)
GRAPH_TOPICS: tuple[tuple[str, str], ...] = (
    ("strain", "sma_msgs/msg/StrainMeasurement"),
    ("voltage_cmd", "sma_msgs/msg/VoltageCommand"),
    ("plant/state", "sma_msgs/msg/ActuatorState"),
    ("estimate", "sma_msgs/msg/EstimatedState"),
    ("zone", "sma_msgs/msg/ControlZone"),
    ("reference", "sma_msgs/msg/StrainReference"),
    ("controller/status", "sma_msgs/msg/ControllerStatus"),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray"),
)
CLOCK_TOPIC = ("/clock", "rosgraph_msgs/msg/Clock")

SCENARIO_KEY = "sma.scenario"
DEFAULT_NAMESPACE = "/sma"


def resolve_topic(name: str, namespace: str = DEFAULT_NAMESPACE) -> str:
    """Absolute name of ``name`` in ``namespace`` (``strain`` in /sma -> /sma/strain)."""
    if name.startswith("/"):
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


def graph_topics(namespace: str = DEFAULT_NAMESPACE, clock: bool = False
                 ) -> list[tuple[str, str]]:
    """(absolute topic, type) of every graph topic in ``namespace`` (+ /clock)."""
    topics = [(resolve_topic(n, namespace), t) for n, t in GRAPH_TOPICS]
    if clock:
        topics.append(CLOCK_TOPIC)
    return topics


def _msg_dir() -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("sma_msgs")) / "msg"


def typestore(msg_dir: str | Path | None = None):
    """A rosbags typestore of ROS 2 Jazzy plus the sma_msgs messages (read from the
    installed ``share/sma_msgs/msg/*.msg``, or ``msg_dir``)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    folder = Path(msg_dir) if msg_dir is not None else _msg_dir()
    for f in sorted(folder.glob("*.msg")):
        types.update(get_types_from_msg(f.read_text(encoding="utf-8"),
                                        f"sma_msgs/msg/{f.stem}"))
    store.register(types)
    return store


def _qos_profile(topic: str):
    """The QoS the graph's publishers offer on ``topic`` (metadata only: ``ros2 bag play``
    uses it to choose its publishers' QoS)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    never = QosTime(sec=0, nsec=0)
    best_effort = topic == CLOCK_TOPIC[0]
    return Qos(history=QosHistory.KEEP_LAST, depth=1 if best_effort else 10,
               reliability=QosReliability.BEST_EFFORT if best_effort
               else QosReliability.RELIABLE,
               durability=QosDurability.VOLATILE, deadline=never, lifespan=never,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=never,
               avoid_ros_namespace_conventions=False)


class BagWriter:
    """A rosbag2 bag at ``path`` (created; must not exist): version 9, MCAP storage,
    one connection per (topic, type) of ``topics``. Thread-safe ``write``."""

    def __init__(self, path: str | Path, topics: Iterable[tuple[str, str]],
                 custom_data: dict[str, str] | None = None, store: Any = None) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        self.store = store if store is not None else typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._conns: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self.closed = False
        for topic, msgtype in topics:
            self._conns[topic] = self._writer.add_connection(
                topic, msgtype, typestore=self.store,
                offered_qos_profiles=[_qos_profile(topic)])
            self.counts[topic] = 0

    @property
    def topics(self) -> list[str]:
        return list(self._conns)

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        with self._lock:
            if self.closed:
                return
            self._writer.write(self._conns[topic], int(t_ns), data)
            self.counts[topic] += 1

    def close(self) -> None:
        with self._lock:
            if not self.closed:
                self.closed = True
                self._writer.close()


# -------------------------------------------------------------------------------------
# The node

def _msg_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _make_node_class():
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sma_plant.ros.node_util import EXECUTOR_SPEC, Diagnostics, ParamSpec, ParameterSet

    specs = [
        ParamSpec("output", "", "bag directory to create (must not exist)", read_only=True,
                  validator=lambda v: None if v else "output: a bag directory is needed"),
        ParamSpec("record_clock", False, "also record /clock (lockstep)", read_only=True),
        ParamSpec("qos_depth", 1000, "history depth of the recorder's subscriptions", "",
                  1, 100000, read_only=True),
        ParamSpec("custom_data_file", "", "text file stored as custom_data "
                  f"'{SCENARIO_KEY}' (e.g. the scenario)", read_only=True),
        ParamSpec("counts_file", "", "write the per-topic counts as JSON here at exit",
                  read_only=True),
        EXECUTOR_SPEC,
    ]

    class RecorderNode(Node):
        """See the module docstring."""

        def __init__(self, **kwargs: Any) -> None:
            super().__init__("recorder", namespace=DEFAULT_NAMESPACE, **kwargs)
            self.params = ParameterSet(self, specs)
            v = self.params.values
            self.shutdown_requested = False
            self.exit_code = 0
            ns = self.get_namespace()
            topics = graph_topics(ns, clock=bool(v["record_clock"]))
            custom: dict[str, str] = {}
            if v["custom_data_file"]:
                try:
                    custom[SCENARIO_KEY] = Path(v["custom_data_file"]).read_text(
                        encoding="utf-8")
                except OSError as exc:
                    raise ValueError(f"custom_data_file: {exc}") from exc
            custom["sma.recorder"] = json.dumps({"namespace": ns,
                                                 "started_unix_ns": time.time_ns()})
            try:
                self.bag = BagWriter(v["output"], topics, custom)
            except Exception as exc:  # exists already, not writable, ...
                raise ValueError(f"output: {exc}") from exc
            depth = int(v["qos_depth"])
            self._subs: dict[str, Any] = {}
            for topic, msgtype in topics:
                if topic == CLOCK_TOPIC[0]:
                    qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                                     history=HistoryPolicy.KEEP_LAST, depth=depth)
                else:
                    qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                                     history=HistoryPolicy.KEEP_LAST, depth=depth,
                                     durability=DurabilityPolicy.VOLATILE)
                self._subs[topic] = self.create_subscription(
                    _msg_class(msgtype), topic, self._writer_for(topic), qos, raw=True)
            self.diag = Diagnostics(self, "bag recorder", values=self._diag_values)
            # log every change of the number of matched publishers per topic: the
            # bring-up starts the plant only once the recorder is matched to every node
            from rclpy.clock import Clock, ClockType

            self.matched: dict[str, int] = {t: 0 for t in self._subs}
            self._match_timer = self.create_timer(
                0.01, self._check_matched, clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.get_logger().info(f"recorder: {len(topics)} topics into {self.bag.path} "
                                   "(rosbag2 v9, mcap)")

        def _writer_for(self, topic: str):
            write = self.bag.write

            def on_message(data: bytes) -> None:
                write(topic, time.time_ns(), data)
            return on_message

        def _check_matched(self) -> None:
            for topic, sub in self._subs.items():
                n = sub.get_publisher_count()
                if n != self.matched[topic]:
                    self.matched[topic] = n
                    self.get_logger().info(f"recorder: matched {topic} publishers {n}")

        def _diag_values(self) -> dict[str, Any]:
            return {f"messages {t}": n for t, n in self.bag.counts.items()}

        def close(self) -> None:
            self.bag.close()
            counts = dict(self.bag.counts)
            total = sum(counts.values())
            self.get_logger().info(
                f"recorder: wrote {total} messages to {self.bag.path}: "
                + ", ".join(f"{t} {n}" for t, n in counts.items()))
            out = self.params["counts_file"]
            if out:
                Path(out).write_text(json.dumps({"bag": str(self.bag.path),
                                                 "counts": counts}, indent=2) + "\n")

    return RecorderNode


def main(args: list[str] | None = None) -> int:
    from sma_plant.ros.node_util import spin

    return spin(_make_node_class(), args)


if __name__ == "__main__":
    raise SystemExit(main())
