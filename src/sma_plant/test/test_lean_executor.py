"""LeanExecutor (sma_plant.ros.lean_executor) in-process: every message in order, raw
subscriptions, timers, parameter services (what ``ros2 param set`` calls), clients and
futures, tasks, entities created while spinning, exceptions, shutdown."""

from __future__ import annotations

import threading
import time

import pytest
import rclpy
from rcl_interfaces.msg import SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Int64

from sma_plant.ros import testing
from sma_plant.ros.lean_executor import LeanExecutor
from sma_plant.ros.node_util import make_executor

ctx = testing.ctx

QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)


def _spin_until(ex, cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.05)
    return cond()


def test_make_executor_lean():
    rclpy.init()
    try:
        ex = make_executor("lean")
        assert isinstance(ex, LeanExecutor)
        ex.shutdown()
    finally:
        rclpy.try_shutdown()


def test_every_message_in_order(ctx):
    a = rclpy.create_node("lean_a", context=ctx)
    b = rclpy.create_node("lean_b", context=ctx)
    got, raw = [], []
    a_pub = a.create_publisher(Int64, "lean_topic", QOS)
    b.create_subscription(Int64, "lean_topic", lambda m: got.append(m.data), QOS)
    b.create_subscription(Int64, "lean_topic",
                          lambda d: raw.append(deserialize_message(d, Int64).data), QOS,
                          raw=True)
    ex = LeanExecutor(context=ctx)
    ex.add_node(a)
    ex.add_node(b)
    try:
        assert _spin_until(ex, lambda: a_pub.get_subscription_count() == 2)
        n = 500
        for k in range(n):
            a_pub.publish(Int64(data=k))
        assert _spin_until(ex, lambda: len(got) >= n and len(raw) >= n)
        assert got == list(range(n))
        assert raw == list(range(n))
        assert ex.wakeups < 2 * n  # several messages per wake-up
    finally:
        ex.shutdown()
        a.destroy_node()
        b.destroy_node()


def test_timers_tasks_and_new_entities(ctx):
    node = rclpy.create_node("lean_timer", context=ctx)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    ticks, late = [], []
    try:
        node.create_timer(0.01, lambda: ticks.append(time.monotonic()))
        ex.spin_until_future_complete(rclpy.task.Future(), timeout_sec=0.3)
        assert 10 <= len(ticks) <= 40
        # a timer created from a callback while spinning is served (the plan is rebuilt)
        made = []

        def make_timer():
            if not made:
                made.append(node.create_timer(0.01, lambda: late.append(1)))
        node.create_timer(0.005, make_timer)
        assert _spin_until(ex, lambda: len(late) >= 3, 3.0)
        # a task and a coroutine
        out = []
        t1 = ex.create_task(lambda: out.append("task") or 7)

        async def coro():
            out.append("coro")
            return 8
        t2 = ex.create_task(coro)
        ex.spin_until_future_complete(t2, timeout_sec=2.0)
        assert t1.result() == 7 and t2.result() == 8 and out == ["task", "coro"]
    finally:
        ex.shutdown()
        node.destroy_node()


def test_parameter_services(ctx):
    """What ``ros2 param set`` / ``get`` call: the node's parameter services, served by
    the lean executor; a refused value keeps the old one."""
    from rclpy.parameter_client import AsyncParameterClient

    node = rclpy.create_node("lean_params", context=ctx)
    node.declare_parameter("gain", 1.0)
    node.add_on_set_parameters_callback(
        lambda ps: SetParametersResult(successful=all(p.value >= 0 for p in ps),
                                       reason="gain must be >= 0"))
    tool = rclpy.create_node("lean_param_tool", context=ctx)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(tool)
    try:
        client = AsyncParameterClient(tool, "lean_params")
        assert _spin_until(ex, lambda: client.services_are_ready())
        fut = client.set_parameters([Parameter("gain", value=2.5)])
        ex.spin_until_future_complete(fut, timeout_sec=5.0)
        assert fut.done() and fut.result().results[0].successful
        assert node.get_parameter("gain").value == 2.5
        fut = client.set_parameters([Parameter("gain", value=-1.0)])
        ex.spin_until_future_complete(fut, timeout_sec=5.0)
        res = fut.result().results[0]
        assert not res.successful and "gain" in res.reason
        fut = client.get_parameters(["gain"])
        ex.spin_until_future_complete(fut, timeout_sec=5.0)
        assert fut.result().values[0].double_value == 2.5
    finally:
        ex.shutdown()
        tool.destroy_node()
        node.destroy_node()


def test_callback_exception_is_raised(ctx):
    node = rclpy.create_node("lean_raise", context=ctx)
    ex = LeanExecutor(context=ctx)
    ex.add_node(node)

    def boom():
        raise RuntimeError("boom")
    node.create_timer(0.01, boom)
    try:
        with pytest.raises(RuntimeError, match="boom"):
            ex.spin_until_future_complete(rclpy.task.Future(), timeout_sec=2.0)
    finally:
        ex.shutdown()
        node.destroy_node()


def test_shutdown_from_another_thread_and_context_shutdown():
    for how in ("executor", "context"):
        context = rclpy.context.Context()
        rclpy.init(context=context)
        node = rclpy.create_node("lean_stop", context=context)
        ex = LeanExecutor(context=context)
        ex.add_node(node)
        ended = []

        def run(ex=ex, ended=ended):
            try:
                ex.spin()
            except ExternalShutdownException:
                pass
            ended.append(True)
        th = threading.Thread(target=run, daemon=True)
        th.start()
        time.sleep(0.2)
        assert not ended
        if how == "executor":
            assert ex.shutdown(timeout_sec=1.0)
        else:
            rclpy.shutdown(context=context)
        th.join(2.0)
        assert ended, how
        ex.shutdown()
        node.destroy_node()  # not held by the executor any more
        rclpy.try_shutdown(context=context)
