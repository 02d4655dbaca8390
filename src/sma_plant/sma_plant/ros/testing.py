"""Test support for the in-process node tests of every package (sma_plant, sma_ekf,
sma_controller): imports rclpy and pytest, so it is neither a science module nor used by
any node; it lives in an installed package because pytest runs with
``--import-mode=importlib`` (one package's test directory cannot import another's).

* :func:`ctx`: pytest fixture, a fresh rclpy ``Context`` initialised for one test and
  shut down after it. A test module uses it with ``ctx = testing.ctx`` (a module-level
  name, so that pytest finds the fixture there);
* :func:`params`: ``parameter_overrides`` from keyword arguments;
* :func:`spin_until`, :func:`spin_for`: spin an executor until a condition holds or a
  time has passed (wall clock);
* :class:`Harness`: the nodes under test plus a ``peer`` node that publishes their inputs
  and records their outputs, all on one ``SingleThreadedExecutor``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from sma_plant.ros.node_util import control_qos


@pytest.fixture
def ctx() -> Iterator[Context]:
    """A fresh rclpy Context for one test (module docstring)."""
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


def params(**kw: Any) -> list[Parameter]:
    """``[Parameter(name, value=value), ...]`` of the keyword arguments."""
    return [Parameter(k, value=v) for k, v in kw.items()]


def spin_until(executor: Any, cond: Callable[[], Any], timeout: float,
               period: float = 0.01) -> bool:
    """Spin ``executor`` (``spin_once(timeout_sec=period)``) until ``cond()`` is true or
    ``timeout`` [s] has passed; the final ``cond()``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        executor.spin_once(timeout_sec=period)
    return cond()


def spin_for(executor: Any, seconds: float, period: float = 0.005) -> None:
    """Spin ``executor`` for ``seconds`` [s]."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=period)


class Harness:
    """The nodes under test plus a peer node (``/sma/peer``) that publishes their inputs
    and records their outputs, all on one executor ``ex``. ``period`` [s] is the
    ``spin_once`` timeout of :meth:`spin_until`."""

    def __init__(self, context: Context, *nodes: Any, period: float = 0.01) -> None:
        self.nodes = list(nodes)
        self.period = period
        self.peer = rclpy.create_node("peer", namespace="/sma", context=context)
        self.ex = SingleThreadedExecutor(context=context)
        for n in [*nodes, self.peer]:
            self.ex.add_node(n)
        self.pubs: dict[str, Any] = {}

    def publisher(self, typ: Any, topic: str) -> Any:
        """A peer publisher of ``topic`` (control QoS), awaited by :meth:`wait_connected`."""
        self.pubs[topic] = self.peer.create_publisher(typ, topic, control_qos())
        return self.pubs[topic]

    def recorder(self, typ: Any, topic: str) -> list[Any]:
        """The list the messages of ``topic`` are appended to (a peer subscription)."""
        got: list[Any] = []
        self.peer.create_subscription(typ, topic, got.append, control_qos())
        return got

    def spin_until(self, cond: Callable[[], Any], timeout: float = 5.0) -> bool:
        return spin_until(self.ex, cond, timeout, self.period)

    def wait_len(self, items: list[Any], n: int, timeout: float = 5.0) -> bool:
        """Until ``items`` (a recorder list) has at least n elements."""
        return self.spin_until(lambda: len(items) >= n, timeout)

    def wait_connected(self, timeout: float = 5.0) -> None:
        """Until every publisher of the peer is matched by the nodes' subscriptions."""
        assert self.spin_until(lambda: all(p.get_subscription_count() > 0
                                           for p in self.pubs.values()), timeout)

    def spin_for(self, seconds: float) -> None:
        spin_for(self.ex, seconds)

    def close(self) -> None:
        """Shut the executor down; ``close()`` the nodes that have one (plant_node,
        serial_driver_node: stop their loop), destroy them and the peer."""
        self.ex.shutdown()
        for n in self.nodes:
            close = getattr(n, "close", None)
            if close is not None:
                close()
            n.destroy_node()
        self.peer.destroy_node()
