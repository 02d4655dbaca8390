"""IntraProcessBus (sma_plant.ros.intra_process): local delivery of the message object,
DDS for the subscriptions of other participants (another rclpy context stands for another
process), each message delivered once, other processes' samples still taken from DDS,
publications from another thread through DDS, the time budget of a delivery task, and the
reliability rule."""

from __future__ import annotations

import threading
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Int64

from sma_plant.ros import intra_process, testing
from sma_plant.ros.intra_process import IntraProcessBus
from sma_plant.ros.node_util import control_qos

ctx = testing.ctx


class Process:
    """One 'process': a context, an executor, a bus, a publishing and a subscribing
    node (the subscriber's callback records what it gets)."""

    def __init__(self, context: Context, sub_qos: QoSProfile | None = None,
                 pub_qos: QoSProfile | None = None) -> None:
        self.ex = SingleThreadedExecutor(context=context)
        self.bus = IntraProcessBus(self.ex)
        self.a = rclpy.create_node("a", namespace="/t", context=context)
        self.b = rclpy.create_node("b", namespace="/t", context=context)
        for n in (self.a, self.b):
            self.ex.add_node(n)
        self.got: list[Int64] = []
        self.sub = self.bus.subscription(self.b, Int64, "x", self.got.append,
                                         sub_qos or control_qos(100))
        self.pub = self.bus.publisher(self.a.create_publisher(Int64, "x",
                                                              pub_qos or control_qos(100)))

    def destroy(self) -> None:
        for n in (self.a, self.b):
            self.bus.remove_node(n)
            n.destroy_node()


def outside(fn):
    """Run ``fn(context, node, executor)`` with a second initialised context."""
    other = Context()
    rclpy.init(context=other)
    node = rclpy.create_node("outside", namespace="/t", context=other)
    ex = SingleThreadedExecutor(context=other)
    ex.add_node(node)
    try:
        return fn(other, node, ex)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=other)


def spin_both(exs, cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        for ex in exs:
            ex.spin_once(timeout_sec=0.005)
    return cond()


def test_local_delivery_hands_over_the_object_and_skips_dds_when_nobody_is_outside(ctx):
    p = Process(ctx)
    try:
        assert spin_both([p.ex], lambda: p.pub.get_subscription_count() >= 1)
        msgs = [Int64(data=i) for i in range(5)]
        for m in msgs:
            p.pub.publish(m)
        assert spin_both([p.ex], lambda: len(p.got) == 5)
        testing.spin_for(p.ex, 0.2)
        assert [id(m) for m in p.got] == [id(m) for m in msgs]  # the objects, once each
        assert p.pub.dds_skipped == 5  # the only matched subscription is local
        assert p.pub.outside_subscriptions() == 0
    finally:
        p.destroy()


def test_outside_subscriber_gets_dds_and_local_subscriber_gets_each_message_once(ctx):
    p = Process(ctx)

    def run(other, node, ex):
        seen: list[int] = []
        node.create_subscription(Int64, "x", lambda m: seen.append(m.data), control_qos(100))
        assert spin_both([p.ex, ex], lambda: p.pub.get_subscription_count() >= 2)
        assert p.pub.outside_subscriptions() == 1
        for i in range(20):
            p.pub.publish(Int64(data=i))
        assert spin_both([p.ex, ex], lambda: len(seen) == 20 and len(p.got) == 20)
        spin_both([p.ex, ex], lambda: False, timeout=0.3)  # any stray DDS copy arrives
        return seen

    try:
        seen = outside(run)
        assert seen == list(range(20))
        assert [m.data for m in p.got] == list(range(20))  # no DDS duplicate delivered
        local = p.bus.subscriptions["/t/x"][0]
        assert local.dropped_own == 20 and local.from_dds == 0 and not local.expected
        assert p.pub.dds_skipped == 0
    finally:
        p.destroy()


def test_samples_of_another_process_still_reach_a_local_subscription(ctx):
    p = Process(ctx)

    def run(other, node, ex):
        pub = node.create_publisher(Int64, "x", control_qos(100))
        assert spin_both([p.ex, ex], lambda: pub.get_subscription_count() >= 1)
        pub.publish(Int64(data=42))
        p.pub.publish(Int64(data=7))
        assert spin_both([p.ex, ex], lambda: len(p.got) == 2)

    try:
        outside(run)
        assert sorted(m.data for m in p.got) == [7, 42]
        assert p.bus.subscriptions["/t/x"][0].from_dds == 1
    finally:
        p.destroy()


def test_a_publication_from_another_thread_is_delivered_on_the_executor_thread(ctx):
    p = Process(ctx)
    threads: list[int] = []
    p.bus.subscription(p.b, Int64, "x", lambda m: threads.append(threading.get_ident()),
                       control_qos(100))
    try:
        assert spin_both([p.ex], lambda: p.pub.get_subscription_count() >= 2)
        t = threading.Thread(target=lambda: [p.pub.publish(Int64(data=i)) for i in range(50)])
        t.start()
        t.join()
        assert spin_both([p.ex], lambda: len(p.got) == 50)
        assert [m.data for m in p.got] == list(range(50))
        assert set(threads) == {threading.get_ident()}  # the executor's (this) thread
        assert p.bus.subscriptions["/t/x"][0].from_dds == 0
    finally:
        p.destroy()


def test_an_endless_chain_yields_to_the_executor_within_the_budget(ctx):
    p = Process(ctx)
    ticks: list[float] = []
    p.a.create_timer(0.01, lambda: ticks.append(time.monotonic()))

    def echo(msg: Int64) -> None:  # every delivery publishes the next one: never idle
        p.pub.publish(Int64(data=msg.data + 1))

    p.bus.subscription(p.b, Int64, "x", echo, control_qos(100))
    try:
        assert spin_both([p.ex], lambda: p.pub.get_subscription_count() >= 2)
        p.pub.publish(Int64(data=0))
        testing.spin_for(p.ex, 0.5)
        assert len(p.got) > 100  # the chain ran
        assert len(ticks) >= 10  # and the timer was served meanwhile
        assert p.bus.tasks > 10
    finally:
        p.destroy()


def test_a_reliable_subscription_takes_nothing_from_a_best_effort_publisher(ctx):
    best = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    p = Process(ctx, pub_qos=best)
    try:
        assert p.pub.local_subscriptions() == []
        p.pub.publish(Int64(data=1))
        testing.spin_for(p.ex, 0.2)
        assert p.got == []  # as DDS: the pair does not match
    finally:
        p.destroy()


def test_install_and_current():
    assert intra_process.current() is None
    bus = IntraProcessBus(executor=None)
    intra_process.install(bus)
    try:
        assert intra_process.current() is bus
    finally:
        intra_process.install(None)
    assert intra_process.current() is None


def test_has_readers_skips_only_a_volatile_topic_nobody_reads(ctx):
    from rclpy.qos import DurabilityPolicy

    from sma_plant.ros.node_util import has_readers

    node = rclpy.create_node("w", namespace="/t", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        vol = node.create_publisher(Int64, "v", control_qos())
        latched = node.create_publisher(Int64, "l", QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert not has_readers(vol)
        assert has_readers(latched)  # a late joiner would get its history
        node.create_subscription(Int64, "v", lambda m: None, control_qos())
        assert spin_both([ex], lambda: has_readers(vol))
    finally:
        node.destroy_node()


def test_a_failing_callback_stops_the_delivery_and_is_kept_for_the_owner(ctx):
    p = Process(ctx)

    def fail(msg: Int64) -> None:
        raise ValueError(f"bad {msg.data}")

    p.bus.subscription(p.b, Int64, "x", fail, control_qos(100))
    try:
        p.pub.publish(Int64(data=1))
        assert spin_both([p.ex], lambda: p.bus.error is not None)
        assert str(p.bus.error) == "bad 1"
        p.pub.publish(Int64(data=2))  # nothing more is delivered locally
        testing.spin_for(p.ex, 0.1)
        assert p.bus.pending() == 0 and [m.data for m in p.got] in ([], [1])
    finally:
        p.destroy()


def test_waiting_local_messages_are_kept_to_the_subscription_depth(ctx):
    p = Process(ctx, sub_qos=control_qos(3))
    try:
        for i in range(10):  # published while the executor does not run: a stall
            p.pub.publish(Int64(data=i))
        assert p.bus.pending() == 3
        assert spin_both([p.ex], lambda: len(p.got) == 3)
        testing.spin_for(p.ex, 0.1)
        assert [m.data for m in p.got] == [7, 8, 9]  # the freshest, as a KEEP_LAST reader
        assert p.bus.subscriptions["/t/x"][0].overwritten == 7
    finally:
        p.destroy()
