"""Input plumbing shared by zone_selector_node and controller_node, and the re-publish of
a duplicate tick shared with reference_node and open_loop_node (imports no rclpy).

* :class:`EstimateView`: an ``sma_msgs/EstimatedState`` seen with the attribute names of
  ``sma_ekf.filter.Estimate`` (T1, T2, xi_s, xi_t, xi, strain, r_el, sigma, h, zone,
  stale), which is what the cores (:class:`~sma_controller.control.zones.ZoneSelector`,
  :class:`~sma_controller.control.pid.VariablePid`) read in the offline loop. The float64 fields
  of the message carry the estimate's values bitwise, so the cores compute the same.
* :class:`TickInputs`: the lockstep bookkeeping of a node fed by several topics: a
  :class:`~sma_plant.ros.node_util.TickSync` (duck typed: ``put``, ``last_fired``, ``reset``),
  duplicates of an already processed tick (the plant re-sends strain(k) until it has
  voltage(k): the node re-publishes its output of that tick), a restart of the tick count
  (strain with a tick below the last processed one: a new run), and the step dt of a tick
  after a gap (ticks lost in real time).
* :class:`LastOutput`: a node's last output message of a tick, re-published for a
  duplicate of that tick (also used by reference_node and open_loop_node).
* :class:`TickInputsNode`: the node side of that plumbing, a mixin of both nodes: the
  subscriptions, the re-publish of a duplicate tick, the reset of a new run, the dt of a
  gap and the warning that clears after a run of good ticks.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from operator import attrgetter, itemgetter
from typing import Any

GOOD_TICKS_TO_CLEAR = 200  # a warning stays on /diagnostics for >= 1 s of good ticks
ESTIMATE_FIELDS = ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h")
_MSG_FIELDS = ("t1", "t2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h")


class EstimateView(tuple):
    """Read-only view of an EstimatedState message (module docstring): the nine
    quantities [degC, fraction, ohm, MPa, W/(m^2 K)], ``zone`` = the message's
    ``estimator_zone``, ``stale``, ``tick``. A tuple of those values read once (one
    C-level pass over the message: issue 16), named by properties."""

    __slots__ = ()

    def __new__(cls, msg: Any) -> EstimateView:
        return tuple.__new__(cls, (*map(float, _read_fields(msg)), int(msg.estimator_zone),
                                   bool(msg.stale), int(msg.tick)))

    def finite(self) -> bool:
        """True when all nine quantities are finite."""
        return all(map(math.isfinite, self[:_N_FIELDS]))

    def bad_fields(self) -> list[str]:
        """Names of the non-finite quantities."""
        return [n for n, v in zip(ESTIMATE_FIELDS, self) if not math.isfinite(v)]


_read_fields = attrgetter(*_MSG_FIELDS)
_N_FIELDS = len(ESTIMATE_FIELDS)
for _i, _name in enumerate((*ESTIMATE_FIELDS, "zone", "stale", "tick")):
    setattr(EstimateView, _name, property(itemgetter(_i)))
del _i, _name


class TickInputs:
    """Routes the messages of a node's input topics (all carrying ``tick``) to ``sync``.

    ``receive(key, msg)``:

    * ``tick == sync.last_fired``: a duplicate of the tick already answered:
      ``on_duplicate(tick)`` (re-publish that tick's output), counted in ``duplicates``;
    * ``tick < sync.last_fired``: on the ``restart_key`` topic (the strain) the tick count
      started again (a new run): ``on_restart(tick)`` and the sync is reset, counted in
      ``restarts``; on the other topics a late message, dropped and counted in ``late``;
    * otherwise ``sync.put``; the sync's callback runs when the tick is complete.

    :meth:`dt_for` gives the step of a fired tick: None (the cores' own t_s, as the
    offline loop) after the previous tick or on the first one, ``gap * sample_time`` after
    a gap of lost ticks (real time only: lockstep never skips a tick).
    """

    def __init__(self, sync: Any, sample_time: float, on_duplicate: Callable[[int], None],
                 on_restart: Callable[[int], None], restart_key: str = "strain") -> None:
        self.sync = sync
        self.sample_time = float(sample_time)
        self._on_duplicate = on_duplicate
        self._on_restart = on_restart
        self.restart_key = restart_key
        self.previous_tick: int | None = None  # last tick handled by dt_for
        self.duplicates = 0
        self.restarts = 0
        self.late = 0

    def receive(self, key: str, msg: Any) -> bool:
        """Route one message; True if it completed (and fired) its tick."""
        tick = int(msg.tick)
        last = self.sync.last_fired
        if tick == last:
            self.duplicates += 1
            self._on_duplicate(tick)
            return False
        if tick < last:
            if key != self.restart_key:
                self.late += 1
                return False
            self.restarts += 1
            self.sync.reset()
            self.previous_tick = None
            self._on_restart(tick)
        return self.sync.put(key, tick, msg)

    def dt_for(self, tick: int) -> float | None:
        """Step [s] from the previous fired tick to ``tick`` (class docstring); call once
        per fired tick."""
        prev = self.previous_tick
        self.previous_tick = tick
        if prev is None or tick - prev == 1 or tick <= prev:
            return None
        return (tick - prev) * self.sample_time


class LastOutput:
    """Mixin of a node that answers each tick with one output message (with a ``tick``)
    and answers a duplicate of that tick (the lockstep re-send) with the same message.
    The node provides ``diag`` (:class:`~sma_plant.ros.node_util.Diagnostics`).

    * :meth:`_publish_output` publishes a tick's output and keeps it (``_last_out``);
    * :meth:`_republish` re-publishes it for a duplicate of its tick (counted
      ``duplicates_republished``);
    The message it fills anew every tick is the node's one object of its type,
    :meth:`sma_plant.ros.node_util.LoopNode.output_message`: every field must be set every
    tick.
    """

    _last_out: Any = None  # the last output message published by _publish_output
    _out_pub: Any = None  # its publisher

    def _publish_output(self, pub: Any, msg: Any) -> None:
        """Publish the output ``msg`` (with a ``tick``) of a tick; kept for duplicates."""
        self._last_out = msg
        self._out_pub = pub
        pub.publish(msg)

    def _republish(self, tick: int) -> bool:
        """Re-publish the last output if it is the one of ``tick``; True if it was."""
        last = self._last_out
        if last is not None and last.tick == tick:
            self.diag.count("duplicates_republished")
            self._out_pub.publish(last)
            return True
        return False


class TickInputsNode(LastOutput):
    """Mixin of a node (rclpy ``Node``, duck typed) whose input topics all go through one
    :class:`TickInputs`: zone_selector_node and controller_node.

    The node provides ``dt`` (the tick period [s]), ``diag``
    (:class:`~sma_plant.ros.node_util.Diagnostics`), ``loop_subscription(msg_type, topic,
    callback)`` (:class:`~sma_plant.ros.node_util.LoopNode`), ``_on_tick(tick, msgs)`` (the
    tick is complete), ``_reset_run()`` (a new run: reset the cores) and ``RESET_TEXT``
    (what that reset is, for the log). In return:

    * :meth:`_subscribe_inputs` makes ``sync`` and ``inputs`` and subscribes the topics;
    * :meth:`_publish_output` publishes a tick's output and keeps it: a duplicate of that
      tick re-publishes it (counted ``duplicates_republished``, :class:`LastOutput`);
    * a strain tick below the last one (a new run): a warning, ``tick_restarts`` counted,
      ``_reset_run()``;
    * :meth:`_tick_dt`: :meth:`TickInputs.dt_for`, a gap counted ``tick_gaps``;
    * :meth:`_report_fault`: a problem of a tick is a warning on /diagnostics, cleared
      after :data:`GOOD_TICKS_TO_CLEAR` good ticks;
    * :meth:`_input_counts`: the dropped ticks and late inputs for ``diag`` values.
    """

    RESET_TEXT = "state reset"
    _last_fault_tick: int | None = None

    def _subscribe_inputs(self, topics: Sequence[tuple[str, Any]], sync_type: Any) -> None:
        """``sync = sync_type(keys, self._on_tick)`` over the topic names (the sync keys)
        and a ``loop_subscription`` per ``(topic, msg type)`` of ``topics``."""
        self.sync = sync_type(tuple(key for key, _ in topics), self._on_tick)
        self.inputs = TickInputs(self.sync, self.dt, self._republish, self._restart)
        for key, typ in topics:
            self.loop_subscription(typ, key, self._receiver(key))

    def _receiver(self, key: str) -> Callable[[Any], None]:
        def receive(msg: Any) -> None:
            self.inputs.receive(key, msg)
        return receive

    def _restart(self, tick: int) -> None:
        self.get_logger().warn(f"strain tick went back to {tick}: new run, {self.RESET_TEXT}")
        self.diag.count("tick_restarts")
        self._reset_run()

    def _tick_dt(self, tick: int) -> float | None:
        """The dt of a fired tick (:meth:`TickInputs.dt_for`); a gap is counted."""
        dt = self.inputs.dt_for(tick)
        if dt is not None:
            self.diag.count("tick_gaps")
        return dt

    def _report_fault(self, tick: int, problem: str | None) -> None:
        """``problem`` (None: a good tick) of ``tick`` as a warning on /diagnostics; back to
        OK after :data:`GOOD_TICKS_TO_CLEAR` ticks without one."""
        if problem is not None:
            self._last_fault_tick = tick
            self.diag.warn(problem)
        elif (self._last_fault_tick is not None
              and tick - self._last_fault_tick >= GOOD_TICKS_TO_CLEAR):
            self._last_fault_tick = None
            self.diag.ok()

    def _input_counts(self) -> dict[str, int]:
        return {"dropped_ticks": self.sync.dropped, "late_inputs": self.inputs.late}
