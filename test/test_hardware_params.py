"""Invalid parameters at start or at run time, on the installed executables (issue 7):
refused with the reason; a running node keeps its old values.

Start: plant_node (negative h, A_S >= A_F), ekf_node (covariance of the wrong length) and
serial_driver_node (lockstep, negative watchdog) exit with status 2 and print the reason.
Run time: ``SetParameters`` through the parameter services of running plant_node,
ekf_node and serial_driver_node processes (what ``ros2 param set`` does).
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")

from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402

START_CASES = [
    # (package, executable, parameter arguments, words the reason must contain)
    ("sma_plant", "plant_node", ["-p", "h:=-1.0"], ["h", "0.1"]),  # the minimum
    ("sma_plant", "plant_node", ["-p", "model.A_S:=70.0"], ["A_S", "A_F"]),
    ("sma_ekf", "ekf_node", ["-p", "q:=[1.0, 2.0]"], ["q", "got 2"]),
    ("sma_plant", "serial_driver_node", ["-p", "clock:=lockstep"], ["real time"]),
    ("sma_plant", "serial_driver_node", ["-p", "watchdog_timeout:=-1.0"],
     ["watchdog_timeout"]),
]


def test_invalid_start_parameters_refuse_to_start_with_the_reason(ros2run):
    procs = []
    for pkg, exe, args, _ in START_CASES:
        cmd = [ros2run.resolve(pkg, exe), "--ros-args", *args, "-r", "__ns:=/params_start"]
        procs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True))
    try:
        for proc, (_, exe, args, words) in zip(procs, START_CASES):
            out, _ = proc.communicate(timeout=60)
            assert proc.returncode == 2, f"{exe} {args}: exit {proc.returncode}\n{out}"
            reason = next((ln for ln in out.splitlines() if "invalid parameters" in ln), "")
            assert all(w in reason for w in words), f"{exe} {args}: {out}"
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


class _Client:
    def __init__(self) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("hw_param_client", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _wait(self, future, timeout: float = 10.0):
        self.executor.spin_until_future_complete(future, timeout_sec=timeout)
        assert future.done(), "parameter service did not answer"
        return future.result()

    def client(self, fqn: str) -> AsyncParameterClient:
        c = AsyncParameterClient(self.node, fqn)
        end = time.monotonic() + 30.0
        while not c.services_are_ready() and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.05)
        assert c.services_are_ready(), f"no parameter services of {fqn}"
        return c

    def set(self, c: AsyncParameterClient, name: str, value):
        res = self._wait(c.set_parameters([Parameter(name, value=value)])).results[0]
        return res.successful, res.reason

    def get(self, c: AsyncParameterClient, name: str):
        values = self._wait(c.get_parameters([name])).values
        return Parameter.from_parameter_msg(ParameterMsg(name=name, value=values[0])).value

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def test_invalid_runtime_parameters_are_refused_and_old_values_kept(ros2run, tmp_path):
    ns = "/params_rt"
    cmds = {
        "plant": [ros2run.resolve("sma_plant", "plant_node"), "--ros-args",
                  "-p", "clock:=lockstep", "-r", f"__ns:={ns}"],
        "ekf": [ros2run.resolve("sma_ekf", "ekf_node"), "--ros-args", "-r", f"__ns:={ns}"],
        # no board at this path: the driver runs with its link down, parameters still work
        "driver": [ros2run.resolve("sma_plant", "serial_driver_node"), "--ros-args",
                   "-p", f"port:={tmp_path / 'no_board'}", "-r", f"__ns:={ns}/hw"],
    }
    procs = {k: subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
             for k, c in cmds.items()}
    cl = _Client()
    try:
        plant = cl.client(f"{ns}/plant")
        ok, why = cl.set(plant, "h", -1.0)
        assert not ok and "h" in why and "0.1" in why  # the minimum
        ok, why = cl.set(plant, "model.A_S", 60.0)  # A_F is 56.6: A_S >= A_F
        assert not ok and "A_S" in why
        assert cl.get(plant, "h") == 15.0 and cl.get(plant, "model.A_S") == 49.4
        ok, _ = cl.set(plant, "h", 20.0)  # a valid change still goes through
        assert ok and cl.get(plant, "h") == 20.0

        ekf = cl.client(f"{ns}/ekf")
        ok, why = cl.set(ekf, "q", [1.0, 2.0, 3.0])  # fixed at start (the filter's Q)
        assert not ok and "q" in why and "read-only" in why
        ok, why = cl.set(ekf, "strain_timeout", -0.5)
        assert not ok and "strain_timeout" in why
        assert cl.get(ekf, "strain_timeout") == 0.05

        drv = cl.client(f"{ns}/hw/plant")
        ok, why = cl.set(drv, "watchdog_timeout", -1.0)
        assert not ok and "watchdog_timeout" in why
        ok, why = cl.set(drv, "heartbeat_period", 1.0)
        assert not ok and "heartbeat_period" in why
        ok, why = cl.set(drv, "clock", "lockstep")
        assert not ok and "read-only" in why
        assert cl.get(drv, "watchdog_timeout") == 0.03
        assert cl.get(drv, "heartbeat_period") == 0.01
        assert cl.get(drv, "clock") == "realtime"
        for name, p in procs.items():
            assert p.poll() is None, f"{name} died"
    finally:
        cl.close()
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                os.kill(p.pid, signal.SIGKILL)
                p.wait()
