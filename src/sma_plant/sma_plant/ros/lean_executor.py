"""A lean single-threaded rclpy executor for the 200 Hz loop's nodes (issue 16).

rclpy's :class:`~rclpy.executors.SingleThreadedExecutor` rebuilds, for every callback it
runs, the lists of entities of every node, a new ``_rclpy.WaitSet``, a context stack of
every handle, a generator and a task (``spin_once`` -> ``wait_for_ready_callbacks``).
:class:`LeanExecutor` does that work once and again only when the set of entities
changes:

* the plan (the entities of every node, their handles held for the plan's life, one
  ``_rclpy.WaitSet`` sized for them, a map from handle pointer to entity) is built when
  the executor starts spinning and rebuilt when something changed: a node added or
  removed, an entity created or destroyed (rclpy's nodes call :meth:`wake`), never for a
  new task;
* each wake-up re-arms the same wait set (``clear_entities`` and the ``add_*`` of every
  handle: rcl_wait clears what was not ready) and waits;
* that wait set holds the loop's entities only: subscriptions, timers and guard
  conditions. The slow ones (services, among them the parameter services, clients and
  waitables such as the QoS event handlers: seven services and a dozen event handlers
  per loop node) are polled with a second wait set every :data:`SLOW_PERIOD_S` (20 ms):
  each entity in a wait set costs every wake-up (measured: a loop node's full wait set
  24 us per wake-up, the loop's entities alone a few), and a ``ros2 param set`` answered
  20 ms later is as good;
* the ready entities are served at once, in the thread that spins, without tasks:
  timers first, then every subscription (each one taken until it is empty, at most
  :data:`MAX_TAKE` messages per wake-up, handed to the callback as rclpy does, a ``raw``
  subscription's bytes included: the decoding stays the subscription's, e.g.
  :mod:`sma_plant.ros.fast_cdr`), then guard conditions; at the slow poll services
  (``ros2 param set`` works as with rclpy's executors), clients and waitables; tasks
  (``create_task``, futures) run before the next wait.

It is a real :class:`rclpy.executors.Executor`: ``add_node``, ``spin``, ``spin_once``,
``spin_until_future_complete``, ``create_task``, ``wake`` and ``shutdown`` behave as
rclpy's single-threaded executor's (an exception in a callback ends the spin call and is
raised from it; the context's shutdown ends it with ``ExternalShutdownException``). One
thread runs every callback, so no two callbacks overlap and every callback group's rule
holds trivially; coroutine callbacks run as tasks.

Selected by the ``executor`` parameter of every loop node (``lean``, see
:func:`sma_plant.ros.node_util.make_executor`), ``bringup --executor lean`` and
``composed_graph --executor lean``. The default stays rclpy's EventsExecutor (C++);
``python -m sma_controller.bench_overhead --executor lean`` compares them.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable
from contextlib import ExitStack
from typing import Any

from rclpy.executors import Executor, ExternalShutdownException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.task import Task

#: messages taken from one subscription per wake-up (then the others get their turn)
MAX_TAKE = 64
#: period [s] of the poll of the slow entities (services, clients, QoS event handlers)
SLOW_PERIOD_S = 0.02

_MESSAGE_ONLY = Subscription.CallbackType.MessageOnly


class _Plan:
    """The entities waited on, their handles held (``stack``), the wait set and the
    pointer -> entity maps."""

    __slots__ = ("stack", "wait_set", "adds", "subs", "timers", "services", "clients",
                 "guards", "waitables", "slow_set", "slow_adds")

    def __init__(self) -> None:
        self.stack = ExitStack()
        self.wait_set: Any = None
        self.adds: list[tuple[Callable[[Any], Any], Any]] = []
        self.subs: dict[int, Any] = {}
        self.timers: dict[int, Any] = {}
        self.services: dict[int, Any] = {}
        self.clients: dict[int, Any] = {}
        self.guards: dict[int, Any] = {}
        self.waitables: list[Any] = []
        self.slow_set: Any = None
        self.slow_adds: list[tuple[Callable[[Any], Any], Any]] = []

    def close(self) -> None:
        self.stack.close()
        self.wait_set = self.slow_set = None


class LeanExecutor(Executor):
    """See the module docstring."""

    def __init__(self, *, context: Any = None) -> None:
        super().__init__(context=context)
        self._plan: _Plan | None = None
        self._dirty = True
        self.slow_period_ns = int(SLOW_PERIOD_S * 1e9)
        self._next_slow = 0  # monotonic time [ns] of the next poll of the slow entities
        self.wakeups = 0  # waits that returned with work (statistics)
        self.rebuilds = 0  # plans built

    # ---- what changes the plan -----------------------------------------------------
    def wake(self) -> None:
        """Something changed (rclpy's nodes call it when an entity is created or
        destroyed): the plan is rebuilt before the next wait."""
        self._dirty = True
        super().wake()

    def add_node(self, node: Any) -> bool:
        self._dirty = True
        return super().add_node(node)

    def remove_node(self, node: Any) -> None:
        self._dirty = True
        super().remove_node(node)

    # ---- the Executor API ------------------------------------------------------------
    def spin(self) -> None:
        while self._context.ok() and not self._is_shutdown:
            self._spin(None, once=False)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        self._spin(timeout_sec, once=True)

    def spin_once_until_future_complete(self, future: Any, timeout_sec: Any = None) -> None:
        future.add_done_callback(lambda _: self.wake())
        self._spin(timeout_sec, once=True, until=future.done)

    def spin_until_future_complete(self, future: Any, timeout_sec: Any = None) -> None:
        future.add_done_callback(lambda _: self.wake())
        self._spin(timeout_sec, once=False, until=future.done)

    # ---- the loop ----------------------------------------------------------------------
    def _spin(self, timeout_sec: Any, once: bool,
              until: Callable[[], bool] | None = None) -> None:
        """Serve callbacks until ``until()``, the timeout [s] (None or < 0: none; 0: what
        is ready now), one wake-up's work (``once``), the executor's or the context's
        shutdown."""
        timeout = getattr(timeout_sec, "timeout", timeout_sec)  # rclpy's TimeoutObject
        deadline = None if timeout is None or timeout < 0 else \
            time.monotonic_ns() + int(timeout * 1e9)
        ctx = self._context
        try:
            # as rclpy's executors: nothing to do on a context already shut down; a
            # shutdown during the wait raises ExternalShutdownException
            while ctx.ok() and not self._is_shutdown and (until is None or not until()):
                if self._tasks and self._run_tasks() and once:
                    return
                if self._dirty or self._plan is None:
                    self._build()
                plan = self._plan
                now = time.monotonic_ns()
                slow = now >= self._next_slow
                if slow:
                    self._next_slow = now + self.slow_period_ns
                    with self._work_tracker:
                        worked = self._poll_slow(plan)
                    if worked:
                        self.wakeups += 1
                        if once:
                            return
                        continue
                # wait at most until the next poll of the slow entities
                wait_ns = self._next_slow - now
                if deadline is not None:
                    wait_ns = max(0, min(wait_ns, deadline - now))
                ws = plan.wait_set
                ws.clear_entities()
                for add, handle in plan.adds:
                    add(handle)
                ws.wait(wait_ns)
                if self._is_shutdown:
                    return
                if not ctx.ok():
                    raise ExternalShutdownException()
                with self._work_tracker:
                    worked = self._dispatch(plan, ws)
                if worked:
                    self.wakeups += 1
                    if once:
                        return
                if deadline is not None and time.monotonic_ns() >= deadline:
                    return
        finally:
            # the handles are held only while spinning: a node destroyed between two
            # spin calls is destroyed at once
            if self._plan is not None:
                self._plan.close()
                self._plan = None

    def _build(self) -> None:
        """The plan of the current nodes and entities (module docstring)."""
        from rclpy.exceptions import InvalidHandle

        if self._plan is not None:
            self._plan.close()
        self._dirty = False
        plan = _Plan()
        stack = plan.stack
        n_subs = n_guards = n_timers = n_clients = n_services = n_events = 0
        subs: list[Any] = []
        timers: list[Any] = []
        services: list[Any] = []
        clients: list[Any] = []
        guards: list[Any] = [g for g in (self._guard, self._sigint_gc) if g is not None]
        for node in self.get_nodes():
            subs.extend(node.subscriptions)
            timers.extend(node.timers)
            services.extend(node.services)
            clients.extend(node.clients)
            guards.extend(node.guards)
            for wt in node.waitables:
                try:
                    stack.enter_context(wt)
                except InvalidHandle:
                    continue
                plan.waitables.append(wt)
                c = wt.get_num_entities()
                n_subs += c.num_subscriptions
                n_guards += c.num_guard_conditions
                n_timers += c.num_timers
                n_clients += c.num_clients
                n_services += c.num_services
                n_events += c.num_events

        def hold(entities: list[Any], table: dict[int, Any]) -> list[Any]:
            held = []
            for e in entities:
                try:
                    stack.enter_context(e.handle)
                except InvalidHandle:
                    continue  # destroyed meanwhile
                table[e.handle.pointer] = e
                held.append(e)
            return held

        subs = hold(subs, plan.subs)
        timers = hold(timers, plan.timers)
        services = hold(services, plan.services)
        clients = hold(clients, plan.clients)
        guards = hold(guards, plan.guards)
        stack.enter_context(self._context.handle)
        # the loop's entities: waited on at every wake-up
        ws = _rclpy.WaitSet(len(subs), len(guards), len(timers), 0, 0, 0,
                            self._context.handle)
        plan.wait_set = ws
        plan.adds = ([(ws.add_subscription, s.handle) for s in subs]
                     + [(ws.add_timer, t.handle) for t in timers]
                     + [(ws.add_guard_condition, g.handle) for g in guards])
        # the slow ones (services, clients, QoS event handlers): polled every
        # SLOW_PERIOD_S (each one costs the wait of every wake-up, and they are rare)
        slow = _rclpy.WaitSet(n_subs, n_guards, n_timers, n_clients + len(clients),
                              n_services + len(services), n_events, self._context.handle)
        plan.slow_set = slow
        plan.slow_adds = ([(slow.add_service, s.handle) for s in services]
                          + [(slow.add_client, c.handle) for c in clients])
        self._plan = plan
        self.rebuilds += 1

    def _dispatch(self, plan: _Plan, ws: Any) -> bool:
        """Run the callbacks of what ``ws`` found ready; True if any ran."""
        worked = False
        ready = ws.get_ready_entities("timer")
        if ready:
            for ptr in ready:
                tmr = plan.timers.get(ptr)
                if tmr is not None and tmr.handle.is_timer_ready():
                    tmr.handle.call_timer()
                    self._call(tmr.callback)
                    worked = True
        ready = ws.get_ready_entities("subscription")
        if ready:
            for ptr in ready:
                sub = plan.subs.get(ptr)
                if sub is None:
                    continue
                handle, msg_type, raw = sub.handle, sub.msg_type, sub.raw
                callback = sub.callback
                message_only = sub._callback_type is _MESSAGE_ONLY
                for _ in range(MAX_TAKE):
                    taken = handle.take_message(msg_type, raw)
                    if taken is None:
                        break
                    worked = True
                    if message_only:
                        self._call(callback, taken[0])
                    else:
                        self._call(callback, taken[0], taken[1])
        ready = ws.get_ready_entities("guard_condition")
        if ready:
            for ptr in ready:
                gc = plan.guards.get(ptr)
                if gc is None or gc is self._guard or gc is self._sigint_gc:
                    continue  # the executor's own: a change, a task or the shutdown
                if gc.callback is not None:
                    self._call(gc.callback)
                    worked = True
        return worked

    def _poll_slow(self, plan: _Plan) -> bool:
        """Serve the services, clients and waitables that are ready now; True if any."""
        ws = plan.slow_set
        if not plan.slow_adds and not plan.waitables:
            return False
        ws.clear_entities()
        for add, handle in plan.slow_adds:
            add(handle)
        for wt in plan.waitables:
            wt.add_to_wait_set(ws)
        ws.wait(0)
        worked = False
        for kind, entities, handle in (("service", plan.services, self._serve),
                                       ("client", plan.clients, self._response)):
            for ptr in ws.get_ready_entities(kind) or ():
                entity = entities.get(ptr)
                if entity is not None:
                    worked = handle(entity) or worked
        for wt in plan.waitables:
            if wt.is_ready(ws):
                data = wt.take_data()
                for future in getattr(wt, "_futures", ()):
                    future._set_executor(self)
                self._run_task(Task(wt.execute, (data,), executor=self))
                worked = True
        return worked

    def _call(self, callback: Callable[..., Any], *args: Any) -> None:
        result = callback(*args)
        if inspect.iscoroutine(result):
            self._run_task(Task(result, executor=self))

    def _serve(self, srv: Any) -> bool:
        request, header = srv.handle.service_take_request(srv.srv_type.Request)
        if header is None:
            return False
        if inspect.iscoroutinefunction(srv.callback):
            async def respond() -> None:
                response = await srv.callback(request, srv.srv_type.Response())
                srv.send_response(response, header)
            self._run_task(Task(respond, executor=self))
        else:
            srv.send_response(srv.callback(request, srv.srv_type.Response()), header)
        return True

    def _response(self, cli: Any) -> bool:
        header, response = cli.handle.take_response(cli.srv_type.Response)
        if header is None:
            return False
        try:
            future = cli.get_pending_request(header.request_id.sequence_number)
        except KeyError:
            return True  # the request was cancelled
        future._set_executor(self)
        future.set_result(response)
        return True

    # ---- tasks ---------------------------------------------------------------------
    def _run_task(self, task: Task) -> None:
        """Run ``task`` now; if it awaits something, it goes on with the other tasks."""
        task()
        if not task.done():
            with self._tasks_lock:
                self._tasks.append((task, None, None))
        elif task.exception() is not None:
            raise task.exception()

    def _run_tasks(self) -> bool:
        """One turn of every pending task (create_task, coroutines); True if any ran."""
        with self._tasks_lock:
            tasks = [t for t, _, _ in self._tasks]
        ran = False
        for task in tasks:
            if not task.executing() and not task.done():
                task()
                ran = True
        with self._tasks_lock:
            self._tasks = [e for e in self._tasks if not e[0].done()]
        for task in tasks:
            if task.done() and task.exception() is not None:
                raise task.exception()
        return ran
