"""The composed graph (``bringup --compose``: every node in one ``composed_graph`` process
with one executor) is the same ROS graph as the separate processes, as another process
sees it: the same node names and namespaces, the same topics with the same types, the
same publishers and subscriptions per node with the same QoS, the same services (so
``ros2 param``, a recorder, ``ros2 topic echo`` or a remote node cannot tell them apart).

Only the graph's own nodes (namespace /sma) are compared: the domain may hold other
processes (the bring-up's monitor, another run that picked the same domain).
Both graphs are brought up in lockstep with the plant holding its first tick (its
``start_after_subscribers`` above the subscriber count), so that they stay up, idle, while
a separate observer process (a plain rclpy node in the same domain) takes its snapshot.
The lockstep results of the composed graph (bitwise equal to the offline runner) are in
test_graph_lockstep.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

#: the observer: prints the graph as JSON once the five loop nodes are seen and the view
#: has not changed for 1.5 s (discovery is asynchronous)
OBSERVER = r"""
import json, sys, time
import rclpy
from rclpy.qos import QoSProfile

rclpy.init()
node = rclpy.create_node("graph_observer", start_parameter_services=False)
want = {"plant", "ekf", "zone_selector", "controller", "reference"}

def qos(p):  # what discovery carries (not history / depth: they are the endpoint's own)
    return {"reliability": p.reliability.name, "durability": p.durability.name,
            "liveliness": p.liveliness.name, "deadline_ns": p.deadline.nanoseconds,
            "lifespan_ns": p.lifespan.nanoseconds}

def ours(name, ns):  # the graph's nodes (namespace /sma), not the tools' nor a stranger's
    return ns == "/sma" and name != "bringup_monitor"

def snapshot():
    nodes = sorted(f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()
                   if ours(n, ns))
    topics = {}
    for name, types in node.get_topic_names_and_types():
        ends = []
        for kind, infos in (("pub", node.get_publishers_info_by_topic(name)),
                            ("sub", node.get_subscriptions_info_by_topic(name))):
            for i in infos:
                if not ours(i.node_name, i.node_namespace):
                    continue
                ends.append([kind, f"{i.node_namespace.rstrip('/')}/{i.node_name}",
                             i.topic_type, qos(i.qos_profile)])
        if ends:
            topics[name] = {"types": sorted(types), "endpoints": sorted(map(json.dumps, ends))}
    services = {}
    for n, ns in node.get_node_names_and_namespaces():
        if not ours(n, ns):
            continue
        services[f"{ns.rstrip('/')}/{n}"] = sorted(
            f"{s}:{','.join(t)}" for s, t in node.get_service_names_and_types_by_node(n, ns))
    return {"nodes": nodes, "topics": topics, "services": services}

end = time.monotonic() + float(sys.argv[1])
last, since = None, time.monotonic()
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.1)
    snap = snapshot()
    if snap != last:
        last, since = snap, time.monotonic()
    elif want <= {n.rsplit("/", 1)[1] for n in snap["nodes"]} and time.monotonic() - since > 1.5:
        break
print(json.dumps(last))
"""


def _graph_view(ros2run, tmp_path, domain: int, compose: bool) -> dict:
    exe = ros2run.resolve("sma_controller", "bringup")
    cmd = [exe, "p6_square", "--clock", "lockstep", "--domain-id", str(domain),
           "--log-dir", str(tmp_path / ("composed" if compose else "processes")),
           "-p", "plant.start_after_subscribers=99", "--stall-timeout", "300",
           "--progress", "100"]
    if compose:
        cmd.append("--compose")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    try:
        out = []
        end = time.monotonic() + 60
        for line in proc.stdout:
            out.append(line)
            if "graph up:" in line or time.monotonic() > end:
                break
        assert any("graph up:" in ln for ln in out), "".join(out)
        view = subprocess.run([sys.executable, "-c", OBSERVER, "30"], capture_output=True,
                              text=True, env=env, timeout=60, check=True)
        return json.loads(view.stdout.strip().splitlines()[-1])
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()


@pytest.mark.timeout(200)
def test_composed_graph_is_the_same_graph_as_separate_processes(ros2run, tmp_path):
    domain = int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)
    processes = _graph_view(ros2run, tmp_path, domain, compose=False)
    composed = _graph_view(ros2run, tmp_path, domain, compose=True)
    names = {n.rsplit("/", 1)[1] for n in processes["nodes"]}
    assert {"plant", "ekf", "zone_selector", "controller", "reference"} <= names
    assert composed["nodes"] == processes["nodes"]
    assert set(composed["topics"]) == set(processes["topics"])
    for topic, entry in processes["topics"].items():
        assert composed["topics"][topic] == entry, topic
    assert composed["services"] == processes["services"]
    # the loop topics are there with their types and the loop QoS (reliable, volatile)
    strain = processes["topics"]["/sma/strain"]
    assert strain["types"] == ["sma_msgs/msg/StrainMeasurement"]
    ends = [json.loads(e) for e in strain["endpoints"]]
    assert {e[1] for e in ends if e[0] == "sub"} == {"/sma/ekf", "/sma/zone_selector",
                                                     "/sma/controller", "/sma/reference"}
    assert all(e[3]["reliability"] == "RELIABLE" and e[3]["durability"] == "VOLATILE"
               for e in ends)
