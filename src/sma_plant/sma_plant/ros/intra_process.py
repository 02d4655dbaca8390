"""Intra-process delivery of a composed graph (issue 16), as rclcpp's intra-process comms.

In a composed graph (:mod:`sma_controller.graph.composed_graph`) every node lives in one
process; a message that one node publishes and another node of the same process
subscribes need not go through DDS, its serialisation, the DDS reader's history, an
executor event and a deserialisation into a new Python message per subscriber.
:class:`IntraProcessBus` hands the published message object itself to the local
subscribers' callbacks, and still publishes it on DDS for everyone else (a recorder,
``ros2 topic echo``, a remote node), so the graph seen from outside is unchanged: the
same nodes, publishers, subscriptions, topics, types and QoS.

How the local subscriptions ignore their own process's DDS copies: a subscription made
through the bus is a DDS subscription of its node like any other, but ``raw`` (it takes
the serialised bytes, without building a message); the bus's publisher serialises the
message once (:func:`sma_plant.ros.fast_cdr.encoder`, or
:func:`rclpy.serialization.serialize_message` for a type it does not cover), publishes
those bytes
(``publish_raw``: what DDS carries is the same), and notes them as expected at each
local subscription of the topic. A DDS sample whose bytes a subscription expects is its
own process's copy and is dropped; any other sample (another process's publisher) is
deserialised and given to the callback, as without the bus. (rclpy Jazzy gives no
publisher GID in the message info, hence the bytes; an outside publisher sending the
very same bytes as a local one at the same moment would be taken for the local copy:
it is a duplicate of a message already delivered.) Expectations that never meet their
copy (a KEEP_LAST reader history that overflowed while the executor was busy) are
dropped oldest first beyond :data:`MAX_EXPECTED`.

Nobody outside: a publication on a VOLATILE topic (the loop's QoS) whose matched DDS
subscriptions are all local ones is not written to DDS at all (nobody else would get it;
a late joiner gets no history of a volatile topic anyway), as rclcpp's intra-process
publisher does; as soon as a subscription of another process matches (a recorder,
``ros2 topic echo``), every publication goes to DDS too. A topic whose QoS is overridden
to TRANSIENT_LOCAL is always written to DDS.

Threads: the local callbacks run from a queue, in publication order, in an executor task
(``create_task``), so always on the executor's thread, whichever thread published (the
plant's real-time ticker publishes from its own thread), and never inside the
publisher's ``publish`` (a publisher may hold a lock there); a task runs at most
:data:`BUDGET_S` of callbacks, then hands the rest to a new task, so that timers,
services and DDS samples are served in between (a lockstep run is one endless chain of
callbacks).

QoS: a local pair is delivered locally only when DDS would match it (a RELIABLE
subscription does not take a BEST_EFFORT publisher); the messages waiting for a local
subscription's callback are kept to its KEEP_LAST depth, the oldest dropped beyond
(counted ``overwritten``), as its DDS reader keeps them: after a stall of the process
in real time the callbacks take the freshest samples, not a backlog of stale ticks
(in lockstep at most one tick's messages wait).

A message delivered locally is the publisher's object, shared by its subscribers: the
subscribers must not modify it, and the publisher must not reuse it for a later message
(:meth:`IntraProcessBus.fresh_messages`: the nodes build a new output message per tick
when the bus is active).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from sma_plant.ros import fast_cdr

#: the longest run of local callbacks in one executor task [s]
BUDGET_S = 0.002
#: expected own copies kept per local subscription (oldest dropped beyond)
MAX_EXPECTED = 1000

_current: IntraProcessBus | None = None


def current() -> IntraProcessBus | None:
    """The bus installed for the nodes built now (:func:`install`), or None."""
    return _current


def install(bus: IntraProcessBus | None) -> None:
    """Make ``bus`` the one the nodes built from now on use (None: none)."""
    global _current
    _current = bus


def _compatible(pub_qos: Any, sub_qos: Any) -> bool:
    """Whether DDS matches a publisher and a subscription on reliability (the policy that
    decides delivery here; durability and history do not matter to a live sample)."""
    return not (sub_qos.reliability == ReliabilityPolicy.RELIABLE
                and pub_qos.reliability == ReliabilityPolicy.BEST_EFFORT)


class LocalSubscription:
    """One local subscription: its DDS (raw) subscription, the user callback, and the
    bytes of its own process's copies still to come."""

    __slots__ = ("topic", "msg_type", "callback", "qos", "expected", "dds", "dropped_own",
                 "from_dds", "decode", "queue", "overwritten")

    def __init__(self, topic: str, msg_type: Any, callback: Callable[[Any], None],
                 qos: Any) -> None:
        self.topic = topic
        self.msg_type = msg_type
        self.callback = callback
        self.qos = qos
        self.expected: dict[bytes, int] = {}
        self.dds: Any = None
        self.decode = fast_cdr.decoder(msg_type) or (
            lambda data: deserialize_message(data, msg_type))
        self.queue: deque[Any] = deque()  # local messages not yet delivered
        self.overwritten = 0  # local messages dropped by the KEEP_LAST depth
        self.dropped_own = 0  # own copies dropped
        self.from_dds = 0  # samples of other processes delivered

    def expect(self, data: bytes) -> None:
        exp = self.expected
        exp[data] = exp.get(data, 0) + 1
        if len(exp) > MAX_EXPECTED:
            del exp[next(iter(exp))]

    def on_dds(self, data: bytes) -> None:
        """A DDS sample (serialised): the own copy is dropped, another's delivered."""
        n = self.expected.get(data)
        if n is not None:
            if n > 1:
                self.expected[data] = n - 1
            else:
                del self.expected[data]
            self.dropped_own += 1
            return
        self.from_dds += 1
        self.callback(self.decode(data))


class IntraProcessPublisher:
    """A node's publisher through the bus: :meth:`publish` publishes on DDS and queues
    the message for the local subscriptions of its topic; everything else is the rclpy
    publisher's (``topic_name``, ``get_subscription_count``, ``wait_for_all_acked``...)."""

    def __init__(self, bus: IntraProcessBus, publisher: Any) -> None:
        self._bus = bus
        self.publisher = publisher
        self.topic = publisher.topic_name
        self._version = -1
        self._locals: list[LocalSubscription] = []
        # a volatile topic has no history for late joiners: nobody outside, no DDS sample
        self._volatile = publisher.qos_profile.durability == DurabilityPolicy.VOLATILE
        self.dds_skipped = 0  # publications that no subscription outside wanted
        # the bytes for DDS: fast_cdr's encoding (rclpy's serialisation for other types)
        self._serialize = fast_cdr.encoder(publisher.msg_type) or serialize_message

    def __getattr__(self, name: str) -> Any:
        return getattr(self.publisher, name)

    def local_subscriptions(self) -> list[LocalSubscription]:
        bus = self._bus
        if self._version != bus.version:
            qos = self.publisher.qos_profile
            self._locals = [s for s in bus.subscriptions.get(self.topic, ())
                            if _compatible(qos, s.qos)]
            self._version = bus.version
        return self._locals

    def outside_subscriptions(self) -> int:
        """Matched DDS subscriptions that are not this process's local ones."""
        return self.publisher.get_subscription_count() - len(self.local_subscriptions())

    def publish(self, msg: Any) -> None:
        bus = self._bus
        pub = self.publisher
        subs = self.local_subscriptions()
        if self._volatile and pub.get_subscription_count() <= len(subs):
            self.dds_skipped += 1  # nobody outside this process (rclcpp does the same)
        elif subs:
            data = self._serialize(msg)
            for s in subs:
                s.expect(data)
            pub.publish(data)  # rclpy: bytes are published raw
        else:
            pub.publish(self._serialize(msg))
        if subs:
            bus.deliver(subs, msg)


class IntraProcessBus:
    """The local delivery of one process (module docstring). ``executor`` runs the
    delivery tasks (``create_task``, which may be called from any thread)."""

    def __init__(self, executor: Any, budget_s: float = BUDGET_S) -> None:
        self.executor = executor
        self.budget_s = float(budget_s)
        self.subscriptions: dict[str, list[LocalSubscription]] = {}
        self.version = 0
        # the order of the deliveries (one entry per message and subscription); the
        # messages wait in each subscription's own bounded queue (its KEEP_LAST depth)
        self._queue: deque[LocalSubscription] = deque()
        self._scheduled = False  # a task is queued or running (guarded by _lock)
        self._lock = threading.Lock()
        self.delivered = 0  # local deliveries
        self.error: Exception | None = None  # a local callback's exception (see _run)
        self.tasks = 0  # executor tasks that ran deliveries

    # ---- building --------------------------------------------------------------
    def publisher(self, publisher: Any) -> IntraProcessPublisher:
        """Wrap an rclpy publisher of a node of this process."""
        return IntraProcessPublisher(self, publisher)

    def subscription(self, node: Any, msg_type: Any, topic: str,
                     callback: Callable[[Any], None], qos: Any, **kwargs: Any) -> Any:
        """``node.create_subscription(msg_type, topic, ...)`` as seen from outside (same
        topic, type, QoS and options), taking local messages from the bus. Returns the
        rclpy subscription."""
        local = LocalSubscription("", msg_type, callback, qos)
        sub = node.create_subscription(msg_type, topic, local.on_dds, qos, raw=True, **kwargs)
        local.topic = sub.topic_name
        local.qos = sub.qos_profile
        if local.qos.history == HistoryPolicy.KEEP_LAST:
            local.queue = deque(maxlen=max(1, int(local.qos.depth)))
        local.dds = sub
        self.subscriptions.setdefault(local.topic, []).append(local)
        self.version += 1
        return sub

    def adopt_clock(self, node: Any) -> bool:
        """Take ``node``'s /clock subscription (rclpy's TimeSource, with use_sim_time) onto
        the bus: the same subscription (topic, type, QoS) remade raw, its callback the
        TimeSource's. Returns True if there was one."""
        return fast_cdr.adopt_clock(node, self.subscription)

    def remove_node(self, node: Any) -> None:
        """Forget the local subscriptions of ``node`` (before it is destroyed)."""
        subs = {id(s) for s in getattr(node, "subscriptions", [])}
        for topic, lst in list(self.subscriptions.items()):
            self.subscriptions[topic] = [s for s in lst if id(s.dds) not in subs]
        self.version += 1

    @staticmethod
    def fresh_messages() -> bool:
        """True: a publisher must build a new message for every publication."""
        return True

    # ---- delivery --------------------------------------------------------------
    def deliver(self, subs: list[LocalSubscription], msg: Any) -> None:
        if self.error is not None:
            return  # a callback failed: the owner stops the process
        q = self._queue
        for s in subs:
            if len(s.queue) == s.queue.maxlen:
                s.overwritten += 1  # the oldest is dropped, as a KEEP_LAST reader does
            s.queue.append(msg)
            q.append(s)
        with self._lock:
            if self._scheduled:
                return
            self._scheduled = True
        self.executor.create_task(self._run)

    def _run(self) -> None:
        """One task: the queued callbacks, for at most ``budget_s``. A callback's
        exception stops the delivery and is kept in ``error`` (the owner re-raises it
        after spinning, as an exception in a DDS callback ends ``spin``): raised in a
        task, it crashes rclpy 7.1's EventsExecutor (a segmentation fault, tried)."""
        self.tasks += 1
        q = self._queue
        end = time.monotonic() + self.budget_s
        try:
            while q:
                sub = q.popleft()
                if not sub.queue:
                    continue  # its message was overwritten by a newer one
                self.delivered += 1
                sub.callback(sub.queue.popleft())
                if time.monotonic() > end:
                    break
        except Exception as exc:  # noqa: BLE001 - kept and re-raised by the owner
            self.error = exc
            q.clear()
            return
        with self._lock:
            if not q:
                self._scheduled = False
                return
        self.executor.create_task(self._run)

    def pending(self) -> int:
        """Messages waiting for their local callbacks."""
        return sum(len(s.queue) for lst in self.subscriptions.values() for s in lst)
