"""Graph-level fault tests of the hardware swap (issue 7), with real processes.

The rig: the board emulator (``python -m sma_plant.emulator --control``, its own process,
served on a pty behind a symlink), ``serial_driver_node`` and ``ekf_node`` as installed
executables, and a listener node in this process that records every ``strain``,
``estimate`` and ``/diagnostics`` message with its arrival time. Faults:

* controller process killed (SIGKILL): plant_node (real time) and the driver + emulator
  apply 0 V within 50 ms of the kill (first strain sample with voltage_applied == 0);
* garbled, checksum-failing and non-finite lines: rejected, counted, reported on
  /diagnostics; nothing downstream sees them;
* strain missing for 1 s (the emulator pauses its samples): the estimator coasts, marks
  its estimates stale, and recovers;
* the serial device vanishes for 1 s and comes back at the same path: the driver reports
  ERROR, publishes nothing, applies nothing stale, and reconnects;
* the driver process killed (SIGKILL): the board's own heartbeat fallback applies 0 V
  50 ms after the last valid command.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("sma_msgs.msg")
pytest.importorskip("serial")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from sma_msgs.msg import EstimatedState, StrainMeasurement  # noqa: E402

from sma_plant.ros.node_util import control_qos  # noqa: E402

KILL_DEADLINE_S = 0.050  # issue 7: 0 V within 50 ms of the controller's death

FAKE_CONTROLLER = """
import sys
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sma_msgs.msg import StrainMeasurement, VoltageCommand
from sma_plant.ros.node_util import control_qos
rclpy.init()
node = rclpy.create_node("fake_controller", namespace="/sma")
volts = float(sys.argv[1])
pub = node.create_publisher(VoltageCommand, "voltage_cmd", control_qos())
def answer(m):
    pub.publish(VoltageCommand(header=m.header, tick=m.tick, voltage=volts))
node.create_subscription(StrainMeasurement, "strain", answer, control_qos())
ex = SingleThreadedExecutor()
ex.add_node(node)
print("ready", flush=True)
ex.spin()
"""


class Listener:
    """strain / estimate / diagnostics with arrival times, spun in a thread."""

    def __init__(self) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("hw_test_listener", namespace="/sma",
                                      context=self.context)
        self.strain: list[tuple[float, StrainMeasurement]] = []
        self.estimate: list[tuple[float, EstimatedState]] = []
        self.diag: dict[str, tuple[float, int, str, dict[str, str]]] = {}
        self.lock = threading.Lock()
        n = self.node
        n.create_subscription(StrainMeasurement, "strain", self._on_strain, control_qos(100))
        n.create_subscription(EstimatedState, "estimate", self._on_estimate,
                              control_qos(100))
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:
            pass

    def _on_strain(self, m: StrainMeasurement) -> None:
        t = time.monotonic()
        with self.lock:
            self.strain.append((t, m))

    def _on_estimate(self, m: EstimatedState) -> None:
        t = time.monotonic()
        with self.lock:
            self.estimate.append((t, m))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        t = time.monotonic()
        for st in msg.status:
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            with self.lock:
                self.diag[st.name] = (t, level, st.message,
                                      {kv.key: kv.value for kv in st.values})

    def strain_since(self, t0: float) -> list[tuple[float, StrainMeasurement]]:
        with self.lock:
            return [x for x in self.strain if x[0] >= t0]

    def estimate_since(self, t0: float) -> list[tuple[float, EstimatedState]]:
        with self.lock:
            return [x for x in self.estimate if x[0] >= t0]

    def status(self, name: str, after: float = 0.0):
        with self.lock:
            st = self.diag.get(name)
        return st if st is not None and st[0] >= after else None

    def wait(self, cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return
            time.sleep(0.01)
        raise AssertionError(f"timeout after {timeout} s waiting for {what}")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(2.0)


class Proc:
    """A child process with its output in a log file."""

    def __init__(self, name: str, cmd: list[str], log_dir: Path, stdin=None) -> None:
        self.name = name
        self.log = log_dir / f"{name}.log"
        self._fh = open(self.log, "wb")  # noqa: SIM115 - closed in stop()
        self.proc = subprocess.Popen(cmd, stdout=self._fh, stderr=subprocess.STDOUT,
                                     stdin=stdin or subprocess.DEVNULL,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._fh.close()

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]


class Emulator:
    """``python -m sma_plant.emulator --control`` with a line protocol on stdin/stdout
    (``module``: test_hil_board drives the HIL bridge, which speaks the same protocol)."""

    module = "sma_plant.emulator"
    name = "emulator"

    def __init__(self, link: Path, *args: str) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", self.module, "--link", str(link), "--control",
             *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.lines: queue.Queue[str] = queue.Queue()
        first = self.proc.stdout.readline().strip()
        assert first == f"port {link}", first
        self.path = str(link)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.strip())

    def command(self, text: str, timeout: float = 5.0) -> None:
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()
        self.expect(f"ok {text}", timeout)

    def expect(self, prefix: str, timeout: float = 5.0) -> str:
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"{self.name}: no {prefix!r}")
            try:
                line = self.lines.get(timeout=left)
            except queue.Empty:
                continue
            if line.startswith(prefix):
                return line

    def status(self) -> dict[str, float]:
        self.proc.stdin.write("status\n")
        self.proc.stdin.flush()
        line = self.expect("status ")
        return {k: float(v) for k, v in (w.split("=") for w in line.split()[1:])}

    def stop(self) -> None:
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.flush()
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


def _fake_controller(log_dir: Path, volts: float, name: str = "controller") -> Proc:
    return Proc(name, [sys.executable, "-c", FAKE_CONTROLLER, str(volts)], log_dir)


def _steady_at(listener: Listener, volts: float, n: int, timeout: float, what: str) -> None:
    def ok() -> bool:
        with listener.lock:
            last = listener.strain[-n:]
        return len(last) == n and all(m.voltage_applied == volts for _, m in last)

    listener.wait(ok, timeout, what)


def _kill_and_time(listener: Listener, ctrl: Proc) -> float:
    """SIGKILL the controller; seconds from the kill to the first 0 V sample."""
    t_kill = time.monotonic()
    os.kill(ctrl.proc.pid, signal.SIGKILL)
    ctrl.proc.wait()

    def zero() -> bool:
        return any(m.voltage_applied == 0.0 for _, m in listener.strain_since(t_kill))

    listener.wait(zero, 2.0, "a 0 V sample after the kill")
    t_zero = next(t for t, m in listener.strain_since(t_kill) if m.voltage_applied == 0.0)
    time.sleep(0.2)
    after = [m for t, m in listener.strain_since(t_zero)]
    assert after and all(m.voltage_applied == 0.0 for m in after), "0 V must stay"
    return t_zero - t_kill


# -------------------------------------------------------------------------------------
# Fixtures


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("hardware")


@pytest.fixture(scope="module")
def listener():
    lst = Listener()
    yield lst
    lst.close()


@pytest.fixture(scope="module")
def rig(ros2run, log_dir, listener):
    """emulator + serial_driver_node + ekf_node, shared by the tests below (in order)."""
    link = log_dir / "board"
    emu = Emulator(link, "--sigma", "200", "--h", "15", "--seed", "5")
    driver = Proc("driver", [ros2run.resolve("sma_plant", "serial_driver_node"),
                             "--ros-args", "-p", f"port:={emu.path}",
                             "-p", "reconnect_period:=0.1"], log_dir)
    ekf = Proc("ekf", [ros2run.resolve("sma_ekf", "ekf_node"), "--ros-args",
                       "-p", "strain_timeout:=0.05"], log_dir)
    procs = [driver, ekf]
    try:
        listener.wait(lambda: len(listener.estimate_since(0.0)) > 20, 30.0,
                      "estimates from the driver's samples")
        yield {"emu": emu, "driver": driver, "ekf": ekf, "listener": listener,
               "log_dir": log_dir}
    except AssertionError:
        for p in procs:
            print(f"--- {p.name}\n{p.tail()}")
        raise
    finally:
        for p in procs:
            p.stop()
        emu.stop()


DRIVER = "plant: serial driver"
EKF = "ekf: state estimator"


# -------------------------------------------------------------------------------------
# Controller killed


def test_controller_killed_plant_node_applies_zero_volts_within_50_ms(ros2run, log_dir):
    lst = Listener()
    plant = Proc("plant", [ros2run.resolve("sma_plant", "plant_node"), "--ros-args",
                           "-p", "clock:=realtime", "-p", "publish_state:=false"], log_dir)
    ctrl = _fake_controller(log_dir, 0.8, "controller_plant")
    try:
        _steady_at(lst, 0.8, 40, 30.0, "the plant applying the controller's 0.8 V")
        delay = _kill_and_time(lst, ctrl)
        print(f"plant_node: 0 V {delay * 1e3:.1f} ms after the controller was killed")
        assert delay <= KILL_DEADLINE_S
    except AssertionError:
        print(plant.tail())
        raise
    finally:
        ctrl.stop()
        plant.stop()
        lst.close()


def test_controller_killed_driver_and_board_apply_zero_volts_within_50_ms(rig):
    lst = rig["listener"]
    ctrl = _fake_controller(rig["log_dir"], 0.8, "controller_driver")
    try:
        _steady_at(lst, 0.8, 40, 30.0, "the board applying the controller's 0.8 V")
        delay = _kill_and_time(lst, ctrl)
        print(f"serial driver + board: 0 V {delay * 1e3:.1f} ms after the controller "
              "was killed")
        assert delay <= KILL_DEADLINE_S
        t = time.monotonic()
        lst.wait(lambda: lst.status(DRIVER, t) is not None, 3.0, "driver diagnostics")
        assert int(lst.status(DRIVER)[3]["watchdog_trips"]) >= 1
    finally:
        ctrl.stop()


# -------------------------------------------------------------------------------------
# Rejected lines


def test_garbled_checksum_and_nonfinite_lines_are_rejected_and_reported(rig):
    lst, emu = rig["listener"], rig["emu"]
    t0 = time.monotonic()
    lst.wait(lambda: lst.status(DRIVER, t0) is not None, 3.0, "driver diagnostics")
    before = lst.status(DRIVER)[3]

    def count(values: dict[str, str], key: str) -> int:
        return int(values.get(key, "0"))

    t_inject = time.monotonic()
    emu.command("garble 4")
    emu.command("badcrc 3")
    time.sleep(0.1)
    emu.command("nan 2")
    time.sleep(0.1)
    want = {"rejected_garbled": 4, "rejected_checksum": 3, "rejected_nonfinite_strain": 2}

    def reported() -> bool:
        st = lst.status(DRIVER, t_inject + 0.2)
        return st is not None and all(count(st[3], k) - count(before, k) == n
                                      for k, n in want.items())

    lst.wait(reported, 4.0, f"the driver reporting {want} on /diagnostics")
    # nothing downstream saw them: every published strain and estimate is finite, and
    # the published ticks skip exactly the 5 rejected samples (3 CRC + 2 nan)
    samples = [m for _, m in lst.strain_since(t_inject - 0.05)]
    assert all(math.isfinite(m.strain) for m in samples)
    ticks = [m.tick for m in samples]
    assert ticks == sorted(ticks)
    assert sum(b - a - 1 for a, b in zip(ticks, ticks[1:])) == 5
    assert all(math.isfinite(e.strain) and math.isfinite(e.sigma)
               for _, e in lst.estimate_since(t_inject))


# -------------------------------------------------------------------------------------
# Strain missing for 1 s


def test_strain_missing_for_one_second_estimator_coasts_and_recovers(rig):
    lst, emu = rig["listener"], rig["emu"]
    t0 = time.monotonic()
    lst.wait(lambda: lst.status(EKF, t0) is not None, 3.0, "ekf diagnostics")
    timeouts0 = int(lst.status(EKF)[3].get("strain_timeouts", "0"))
    last_tick = lst.strain[-1][1].tick
    t_pause = time.monotonic()
    emu.command("pause 1.0")
    time.sleep(1.0)
    # during the pause: no strain, stale estimates (one per missed tick)
    lst.wait(lambda: any(m.tick > last_tick + 150 for _, m in lst.strain_since(t_pause)),
             3.0, "samples after the pause")
    t_back = next(t for t, m in lst.strain_since(t_pause) if m.tick > last_tick + 150)
    during = [e for t, e in lst.estimate_since(t_pause + 0.1) if t < t_back]
    assert len(during) > 150, f"coasting: {len(during)} estimates in the gap"
    assert all(e.stale for e in during)
    ticks = [e.tick for e in during]
    assert ticks == list(range(ticks[0], ticks[0] + len(ticks)))
    gap_ticks = [last_tick] + [m.tick for t, m in lst.strain_since(t_pause)]
    assert max(b - a for a, b in zip(gap_ticks, gap_ticks[1:])) >= 180  # the board paused
    # the estimator reported it on /diagnostics
    lst.wait(lambda: int((lst.status(EKF, t_pause + 0.1) or (0, 0, "", {}))[3].get(
        "strain_timeouts", "0")) == timeouts0 + 1, 3.0, "ekf strain_timeouts + 1")
    # recovery: fresh (not stale) estimates again, finite, continuing the plant's ticks
    time.sleep(0.3)
    fresh = [e for t, e in lst.estimate_since(t_back + 0.1)]
    assert fresh and not any(e.stale for e in fresh)
    assert all(math.isfinite(e.t1) and math.isfinite(e.sigma) for e in fresh)
    assert fresh[0].tick > during[-1].tick
    st = lst.status(EKF, time.monotonic() - 1.5)
    assert st is not None and int(st[3].get("divergences", "0")) == 0


# -------------------------------------------------------------------------------------
# Device vanishes and comes back


def test_device_vanishes_and_comes_back(rig):
    lst, emu = rig["listener"], rig["emu"]
    ctrl = _fake_controller(rig["log_dir"], 0.6, "controller_vanish")
    try:
        _steady_at(lst, 0.6, 20, 30.0, "the board applying 0.6 V")
        st0 = lst.status(DRIVER)
        reconnects0 = int(st0[3]["reconnects"])
        last_tick = lst.strain[-1][1].tick
        t_gone = time.monotonic()
        emu.command("vanish 1.0")
        # reported: ERROR with the link down, within a diagnostics period or two
        lst.wait(lambda: (lst.status(DRIVER, t_gone + 0.05) or (0, 0, "", {}))[1] == 2,
                 3.0, "driver ERROR on /diagnostics")
        st = lst.status(DRIVER)
        assert st[3]["link"] == "disconnected" and "link" in st[2]
        emu.expect("back ", 5.0)
        # nothing published while the device was away (samples in flight at the vanish
        # arrive within a few ms)
        away = [m for t, m in lst.strain_since(t_gone + 0.05) if t < t_gone + 0.95]
        assert not away, f"{len(away)} samples published while the device was away"
        # reconnect by path; the first sample after it is at 0 V (no stale command
        # applied), then the controller's 0.6 V again
        lst.wait(lambda: len(lst.strain_since(t_gone + 0.95)) > 40, 5.0,
                 "samples after the return")
        after = [m for _, m in lst.strain_since(t_gone + 0.05)]
        assert after[0].tick > last_tick and after[0].voltage_applied == 0.0
        assert [m.tick for m in after] == sorted(m.tick for m in after)
        _steady_at(lst, 0.6, 20, 5.0, "the controller's voltage after the reconnect")
        t = time.monotonic()
        lst.wait(lambda: (lst.status(DRIVER, t) or (0, 9, "", {}))[1] == 0, 3.0,
                 "driver OK again")
        assert int(lst.status(DRIVER)[3]["reconnects"]) == reconnects0 + 1
        assert lst.status(DRIVER)[3]["link"] == "connected"
    finally:
        ctrl.stop()


# -------------------------------------------------------------------------------------
# The host dies (last: it ends the rig's driver)


def test_driver_killed_board_falls_back_to_zero_volts_by_itself(rig):
    lst, emu, driver = rig["listener"], rig["emu"], rig["driver"]
    ctrl = _fake_controller(rig["log_dir"], 0.7, "controller_host_death")
    try:
        _steady_at(lst, 0.7, 20, 30.0, "the board applying 0.7 V")
        assert emu.status()["voltage"] == 0.7
        t_kill = time.monotonic()
        os.kill(driver.proc.pid, signal.SIGKILL)
        driver.proc.wait()
        time.sleep(0.3)
        st = emu.status()
        assert st["fallback"] == 1 and st["voltage"] == 0.0
        after_kill = st["fallback_since"] - t_kill
        after_last = st["fallback_since"] - st["last_valid"]
        print(f"board: 0 V {after_kill * 1e3:.1f} ms after the driver was killed, "
              f"{after_last * 1e3:.1f} ms after its last valid command")
        assert 0.050 <= after_last <= 0.050 + 0.010  # T_hb, then the next board tick
        assert 0.0 < after_kill <= 0.060
    finally:
        ctrl.stop()
