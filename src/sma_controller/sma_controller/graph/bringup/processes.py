"""Process supervision: executables, child processes, real-time priority, the Bringup run
itself. (Part of the ``sma_controller.graph.bringup`` package.)
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from sma_controller.graph.bringup.scenario import (
    BringupError,
    DEFAULT_NAMESPACE,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_USAGE,
    PLANTS,
    ROLES,
    Scenario,
    expand_covariances,
    node_parameters,
    open_loop_pulses,
    write_params_file,
)
from sma_controller.graph.bringup.monitor import (
    Monitor,
    parse_plant_log,
    plant_status,
    recorder_matches,
)

#: role -> (package, executable); the plant by --plant kind
EXECUTABLES: dict[str, tuple[str, str]] = {
    "estimator": ("sma_ekf", "ekf_node"),
    "zone_selector": ("sma_controller", "zone_selector_node"),
    "controller": ("sma_controller", "controller_node"),
    "reference": ("sma_controller", "reference_node"),
    "open_loop": ("sma_controller", "open_loop_node"),
    "recorder": ("sma_controller", "recorder_node"),
}
RECORD_QOS_DEPTH = 1000
#: the same with --compose: the composed graph outruns the recorder (measured at load
#: average 20 on 2 cores: 10-20 % of the samples of a 25 s P6 run lost at depth 1000),
#: so the histories hold 50 s of ticks; the recorder stays outside the handshake, so a
#: recorder slower than that on a long run still loses samples (the bag's counts show it)
RECORD_QOS_DEPTH_COMPOSED = 10000

LOG_FORMAT = "[{severity}] [{time}] [{name}]: {message}"
#: rmw_fastrtps publication mode of the nodes of a run without a recorder, unless the
#: environment sets one (SYNCHRONOUS: no sender thread between a publish and the DDS
#: write; measured: fewer wake-ups per tick and a faster lockstep, results unchanged).
#: A recorded run keeps Fast DDS's default (asynchronous): measured on a loaded machine
#: (load average 17 on 2 cores), the recorder lost 3 strain / 20 voltage_cmd samples of
#: 5001 of a composed lockstep run in synchronous mode, none in asynchronous mode.
FASTRTPS_PUBLICATION_MODE = "SYNCHRONOUS"


# -------------------------------------------------------------------------------------
# ros2run-style resolution


def executable_paths(package: str) -> list[str]:
    """The executables of ``package`` as ros2pkg lists them: files under
    ``<prefix>/lib/<package>`` (folders starting with '.' or '_' skipped) that the user
    may execute. Raises ``PackageNotFoundError`` for an unknown package."""
    from ament_index_python.packages import get_package_prefix

    base = os.path.join(get_package_prefix(package), "lib", package)
    found: list[str] = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if d[0] not in "._")
        for name in sorted(filenames):
            path = os.path.join(dirpath, name)
            if os.path.isfile(path) and os.access(path, os.X_OK):
                found.append(path)
    return found


def resolve_executable(package: str, executable: str) -> str:
    """The file ``ros2 run <package> <executable>`` would run (BringupError if none or
    several)."""
    from ament_index_python.packages import PackageNotFoundError

    try:
        paths = executable_paths(package)
    except PackageNotFoundError:
        raise BringupError(f"package {package!r} is not in the ament index "
                           "(build the workspace and source env.sh / install/setup.bash)"
                           ) from None
    matches = [p for p in paths if os.path.basename(p) == executable]
    if not matches:
        raise BringupError(f"no executable {executable!r} in package {package!r} "
                           f"(ros2 run {package} {executable} would fail)")
    if len(matches) > 1:
        raise BringupError(f"several executables {executable!r} in {package!r}: {matches}")
    return matches[0]


# -------------------------------------------------------------------------------------
# Processes

_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def cpu_seconds(pid: int) -> float | None:
    """utime + stime [s] of process ``pid`` from /proc/<pid>/stat (also readable for a
    zombie, i.e. after exit and before it is reaped)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read().decode("ascii", "replace")
    except OSError:
        return None
    rest = data[data.rindex(")") + 2:].split()
    return (int(rest[11]) + int(rest[12])) / _CLK_TCK


def _set_pdeathsig() -> None:  # pragma: no cover - runs in the child
    """Children get SIGTERM if the bring-up dies (Linux prctl PR_SET_PDEATHSIG)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
    except Exception:
        pass


#: the real-time priority that ``--priority auto`` gives the nodes of a real-time run
#: (SCHED_FIFO; the priority ros2_control gives its real-time loop)
AUTO_RT_PRIORITY = 50


def rt_permitted(priority: int = AUTO_RT_PRIORITY) -> bool:
    """Whether a process started here may take SCHED_FIFO ``priority`` (root with
    CAP_SYS_NICE, or an ``rtprio`` limit): tried in a short-lived child, so that this
    process keeps its own scheduling."""
    code = ("import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
            f"os.sched_param({int(priority)}))")
    try:
        return subprocess.run([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, timeout=10).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def parse_priority(text: str, clock: str = "realtime") -> tuple[str, int] | None:
    """``--priority``: 'auto' (the default: in real time SCHED_FIFO
    :data:`AUTO_RT_PRIORITY` where permitted, else normal; normal in lockstep, which has
    no deadline), '' or 'normal' (none), 'nice:N' (N = -20..19) or 'rt:N' (SCHED_FIFO,
    1..99)."""
    if text == "auto":
        if clock == "realtime" and rt_permitted():
            return ("rt", AUTO_RT_PRIORITY)
        return None
    if not text or text == "normal":
        return None
    kind, _, num = text.partition(":")
    try:
        n = int(num)
    except ValueError:
        raise BringupError(f"--priority {text!r}: auto, normal, nice:N or rt:N") from None
    if kind == "nice" and -20 <= n <= 19:
        return ("nice", n)
    if kind == "rt" and 1 <= n <= 99:
        return ("rt", n)
    raise BringupError(f"--priority {text!r}: nice:-20..19 or rt:1..99")


def priority_text(priority: tuple[str, int] | None) -> str:
    """'normal', 'nice N' or 'SCHED_FIFO N' (for the logs and the run summary)."""
    if priority is None:
        return "normal"
    kind, n = priority
    return f"nice {n}" if kind == "nice" else f"SCHED_FIFO {n}"


def child_setup(priority: tuple[str, int] | None, cpus: tuple[int, ...] | None = None):
    def setup() -> None:  # pragma: no cover - runs in the child
        _set_pdeathsig()
        if cpus:
            os.sched_setaffinity(0, cpus)
        if priority is None:
            return
        kind, n = priority
        try:
            if kind == "nice":
                os.setpriority(os.PRIO_PROCESS, 0, n)
            else:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(n))
        except OSError as exc:  # no permission: run at normal priority, say so
            os.write(2, f"[bringup] priority {kind}:{n} not set: {exc}\n".encode())
    return setup


@dataclass
class Child:
    """One node process."""

    role: str
    package: str
    executable: str
    path: str
    params_file: Path
    log_file: Path
    proc: subprocess.Popen | None = None
    cpu_last: float | None = None
    cpu_start: float | None = None
    cpu_end: float | None = None
    returncode: int | None = None
    signals: list[str] = field(default_factory=list)
    started: float = 0.0
    #: the command line after the executable (None: the params file and namespace)
    args: list[str] | None = None

    def command(self, namespace: str) -> list[str]:
        if self.args is not None:
            return [self.path, *self.args]
        return [self.path, "--ros-args", "--params-file", str(self.params_file),
                "-r", f"__ns:={namespace}"]

    @property
    def label(self) -> str:
        return f"{self.role} ({self.package}/{self.executable}"\
               + (f", pid {self.proc.pid})" if self.proc else ")")

    def start(self, namespace: str, env: dict[str, str],
              priority: tuple[str, int] | None = None,
              cpus: tuple[int, ...] | None = None) -> None:
        self.log_file.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_file, "wb")  # noqa: SIM115 - owned by the child
        cmd = self.command(namespace)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True,
                                     preexec_fn=child_setup(priority, cpus))
        log.close()
        self.started = time.monotonic()

    def sample(self) -> None:
        if self.proc is not None and self.returncode is None:
            c = cpu_seconds(self.proc.pid)
            if c is not None:
                self.cpu_last = c

    def poll(self) -> int | None:
        """Sample the CPU time (before reaping), then poll."""
        if self.proc is None:
            return None
        if self.returncode is None:
            self.sample()
            rc = self.proc.poll()
            if rc is not None:
                self.returncode = rc
                if self.cpu_end is None:
                    self.cpu_end = self.cpu_last
        return self.returncode

    def send(self, sig: int) -> None:
        if self.proc is not None and self.poll() is None:
            self.signals.append(signal.Signals(sig).name)
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                pass

    def log_tail(self, n: int = 15) -> str:
        try:
            lines = self.log_file.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join("    | " + ln for ln in lines[-n:])


def stop_children(children: list[Child], timeout: float) -> None:
    """SIGINT, then SIGTERM after ``timeout`` s, then SIGKILL after 2 s more."""
    alive = [c for c in children if c.proc is not None and c.poll() is None]
    for c in alive:
        c.send(signal.SIGINT)
    # SMA_BRINGUP_ABORT=1: SIGABRT instead of SIGKILL, so that a hung Python node dumps
    # the traceback of every thread into its log (faulthandler) before it dies
    last = signal.SIGABRT if os.environ.get("SMA_BRINGUP_ABORT") == "1" else signal.SIGKILL
    for sig, wait in ((signal.SIGTERM, timeout), (last, 2.0)):
        end = time.monotonic() + wait
        while time.monotonic() < end and any(c.poll() is None for c in alive):
            time.sleep(0.02)
        still = [c for c in alive if c.poll() is None]
        if not still:
            break
        for c in still:
            c.send(sig)
    end = time.monotonic() + 2.0
    while time.monotonic() < end and any(c.poll() is None for c in alive):
        time.sleep(0.02)


# -------------------------------------------------------------------------------------
# The run


@dataclass
class RunOptions:
    scenario: Scenario
    clock: str
    controller: str
    duration: float
    plant: str = "sim"
    port: str = ""
    record: Path | None = None
    log_dir: Path | None = None
    namespace: str = DEFAULT_NAMESPACE
    domain_id: int = 0
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    stop_timeout: float = 5.0
    start_timeout: float = 60.0
    stall_timeout: float = 30.0
    record_clock: bool = False
    progress_every: float = 2.0
    settle: float = 0.0
    priority: tuple[str, int] | None = None
    quiet: bool = False
    compose: bool = False
    executor: str = "events"
    intra_process: bool = True  # --compose: composed_graph's intra-process delivery
    #: every node replaced by its role's node of :mod:`sma_controller.graph.floor` (the
    #: same topics, QoS, executor and lockstep handshake, no science): the middleware's
    #: floor (lockstep, separate processes, no recorder)
    floor: bool = False
    #: the CPUs the node processes may run on (``os.sched_setaffinity``; None: all)
    cpus: tuple[int, ...] | None = None


#: the nodes' executors (``--executor``): sma_plant.ros.node_util.EXECUTORS, named here
#: without importing rclpy (a command's --help stays fast)
EXECUTORS = ("events", "single", "lean")

#: the role of the one process of a composed graph
COMPOSED_ROLE = "graph"
#: the module of the nodes of ``RunOptions.floor`` (run as ``python -m``)
FLOOR_MODULE = "sma_controller.graph.floor"


class Bringup:
    """One run of the graph (module docstring)."""

    def __init__(self, opts: RunOptions) -> None:
        self.o = opts
        self.children: list[Child] = []
        self.result: dict[str, Any] = {}
        self._stop_signal: str | None = None
        self._t_cpu0: float | None = None
        self.node_params: dict[str, dict[str, Any]] = {}
        if opts.record is not None:
            self.run_dir = Path(opts.record)
            if (self.run_dir / "bag").exists():
                raise BringupError(f"{self.run_dir / 'bag'} exists already: choose another "
                                   "--record directory")
        else:
            self.run_dir = Path(opts.log_dir) if opts.log_dir else Path(
                tempfile.mkdtemp(prefix="sma_bringup_"))
        self.log_dir = self.run_dir / "logs"
        self.params_dir = self.run_dir / "params"
        self.bag_dir = self.run_dir / "bag" if opts.record is not None else None

    def say(self, text: str) -> None:
        if not self.o.quiet:
            print(f"[bringup] {text}", flush=True)

    # ---- preparation --------------------------------------------------------------
    def roles(self) -> list[str]:
        return list(self.o.scenario.graph)

    def plan(self) -> list[Child]:
        """Resolve the executables and write the params files (no process started)."""
        sc = self.o.scenario
        if self.o.plant == "serial":
            if self.o.clock == "lockstep":
                raise BringupError("--plant serial runs in real time only (--clock realtime)")
            if not self.o.port:
                raise BringupError("--plant serial needs --port PATH")
        if self.o.floor and (self.o.clock != "lockstep" or self.o.compose or self.bag_dir
                             or self.o.plant != "sim" or set(self.roles()) != set(ROLES)):
            raise BringupError("the floor graph runs the five roles in lockstep as separate "
                               "processes, without a recorder")
        children = []
        order = [r for r in self.roles() if r != "plant"] + ["plant"]
        if self.bag_dir is not None:
            order.insert(0, "recorder")
        for role in order:
            pkg, exe = PLANTS[self.o.plant] if role == "plant" else EXECUTABLES[role]
            path = resolve_executable(pkg, exe)
            params = node_parameters(sc, role, self.o.clock, self.o.controller,
                                     self.o.duration, self.o.overrides)
            if self.bag_dir is not None:
                # the recorder is outside the lockstep handshake: a publisher history of
                # 1000 samples (5 s at 200 Hz) keeps every sample for it if it lags
                depth = RECORD_QOS_DEPTH_COMPOSED if self.o.compose else RECORD_QOS_DEPTH
                if role != "recorder" or self.o.compose:
                    params.setdefault("qos_depth", depth)
            if role != "recorder" and not self.o.compose and self.o.executor != "events":
                # every node's executor (the nodes' own default is events; a
                # -p ROLE.executor=... override wins)
                params.setdefault("executor", self.o.executor)
            if role == "open_loop":
                params.update(open_loop_pulses(sc, self.o.duration, self.o.overrides))
            if role == "estimator":
                params = expand_covariances(params)
            if role == "plant":
                # hold the first tick until every strain subscriber is matched
                n_strain = len(order) - 1
                params.setdefault("start_after_subscribers", n_strain)
                if self.bag_dir is not None:
                    params.setdefault("start_after_state_subscribers", 1)
            if role == "plant" and self.o.plant == "serial":
                params["port"] = self.o.port
            if role == "recorder":
                params["output"] = str(self.bag_dir)
                params["custom_data_file"] = str(self.params_dir / "scenario.yaml")
                params["counts_file"] = str(self.run_dir / "bag_counts.json")
                params.setdefault("record_clock", self.o.record_clock)
            self.node_params[role] = params
            pfile = write_params_file(self.params_dir / f"{role}.yaml", params)
            child = Child(role, pkg, exe, path, pfile, self.log_dir / f"{role}.log")
            if self.o.floor:
                child.executable, child.path = f"{FLOOR_MODULE} {role}", sys.executable
                child.args = ["-m", FLOOR_MODULE, role, *child.command(self.o.namespace)[1:]]
            children.append(child)
        self.params_dir.mkdir(parents=True, exist_ok=True)
        (self.params_dir / "scenario.yaml").write_text(self.resolved_scenario_text(),
                                                       encoding="utf-8")
        if self.o.compose:
            children = self._composed(children)
        self.children = children
        return children

    def _composed(self, children: list[Child]) -> list[Child]:
        """The node children replaced by one ``composed_graph`` process given their
        params files (the recorder stays a process of its own)."""
        rec = [c for c in children if c.role == "recorder"]
        nodes = [c for c in children if c.role != "recorder"]
        args = [f"{c.role}={c.params_file}" for c in nodes]
        args += ["--namespace", self.o.namespace, "--plant", self.o.plant,
                 "--executor", self.o.executor]
        if not self.o.intra_process:
            args.append("--no-intra-process")
        if rec:
            # the recorder must have matched every loop output before the first tick
            args += ["--wait-matched", f"{self.o.start_timeout:g}"]
        path = resolve_executable("sma_controller", "composed_graph")
        graph = Child(COMPOSED_ROLE, "sma_controller", "composed_graph", path,
                      self.params_dir, self.log_dir / f"{COMPOSED_ROLE}.log", args=args)
        return rec + [graph]

    @property
    def plant_role(self) -> str:
        """The role of the process that holds the plant."""
        return COMPOSED_ROLE if self.o.compose else "plant"

    def resolved_scenario_text(self) -> str:
        """The scenario as run (stored in the bag): the file, plus the run's choices."""
        sc = self.o.scenario
        run = {"run": {"scenario": sc.name, "clock": self.o.clock,
                       "controller": self.o.controller, "duration": self.o.duration,
                       "plant": self.o.plant, "namespace": self.o.namespace,
                       "overrides": self.o.overrides,
                       "nodes": {r: p for r, p in self.node_params.items()
                                 if r != "recorder"}}}
        return sc.text.rstrip("\n") + "\n\n# --- added by bringup: the run ---\n" + \
            yaml.safe_dump(run, sort_keys=False)

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(self.o.domain_id)
        env["PYTHONUNBUFFERED"] = "1"
        env["RCUTILS_CONSOLE_OUTPUT_FORMAT"] = LOG_FORMAT
        env["RCUTILS_COLORIZED_OUTPUT"] = "0"
        # Fast DDS sends in the publishing thread (its default hands every sample to an
        # asynchronous sender thread: one more thread wake-up per message, per hop); not
        # while recording (FASTRTPS_PUBLICATION_MODE)
        if self.bag_dir is None:
            env.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", FASTRTPS_PUBLICATION_MODE)
        return env

    # ---- the run --------------------------------------------------------------------
    def _on_signal(self, signum: int, _frame: Any) -> None:
        self._stop_signal = signal.Signals(signum).name

    def _died(self, exclude: tuple[str, ...] = ()) -> Child | None:
        for c in self.children:
            if c.role in exclude:
                continue
            if c.proc is not None and c.poll() is not None:
                return c
        return None

    def _wait(self, monitor: Monitor, cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if self._stop_signal:
                raise KeyboardInterrupt
            dead = self._died()
            if dead is not None:
                raise _NodeDied(dead)
            if time.monotonic() > end:
                raise _NodeDied(None, f"timeout after {timeout:g} s waiting for {what}")
            monitor.spin(0.05)

    def run(self) -> int:
        if not self.children:
            self.plan()
        o = self.o
        env = self.env()
        os.environ["ROS_DOMAIN_ID"] = str(o.domain_id)
        try:
            monitor = Monitor(o.namespace)
        except Exception as exc:  # rclpy cannot start (environment not sourced?)
            print(f"[bringup] error: cannot start the monitor node: {exc}", file=sys.stderr)
            return EXIT_USAGE
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        code = EXIT_OK
        failure: str | None = None
        t_plant = None
        try:
            try:
                by_role = {c.role: c for c in self.children}
                downstream = [c for c in self.children
                              if c.role not in (self.plant_role, "recorder")]
                rec = by_role.get("recorder")
                self.say(f"scenario {o.scenario.name}: clock {o.clock}, controller "
                         f"{o.controller}, duration {o.duration:g} s, domain {o.domain_id}, "
                         f"namespace {o.namespace}, scheduling {priority_text(o.priority)}; "
                         f"logs in {self.log_dir}")
                if rec is not None:
                    # the recorder is no part of the loop: normal priority, so that
                    # its bag writes never preempt a node of the chain
                    rec.start(o.namespace, env,
                              None if o.priority and o.priority[0] == "rt" else o.priority)
                    self._wait(monitor, lambda: "recorder" in monitor.subscribers("strain"),
                               o.start_timeout, "the recorder's subscriptions")
                for c in downstream:
                    c.start(o.namespace, env, o.priority, o.cpus)
                need = len(downstream) + (1 if rec is not None else 0)
                if o.compose:
                    need = 0  # composed_graph orders its own start (its docstring)
                stable = {"n": -1, "since": 0.0}

                def ready() -> bool:
                    n = len(monitor.subscribers("strain"))
                    if n != stable["n"]:
                        stable.update(n=n, since=time.monotonic())
                    return n >= need and time.monotonic() - stable["since"] > 0.3

                self._wait(monitor, ready, o.start_timeout,
                           f"{need} subscriptions of strain ("
                           + ", ".join(c.role for c in downstream) + ")")
                if rec is not None and not o.compose:
                    topics = self._recorded_outputs(o.namespace)
                    self._wait(monitor, lambda: all(
                        recorder_matches(rec.log_file).get(t, 0) >= 1 for t in topics),
                        o.start_timeout, "the recorder's match with the publishers of "
                        + ", ".join(topics))
                if o.settle > 0:
                    monitor.spin(o.settle)
                plant = by_role[self.plant_role]
                plant.start(o.namespace, env, o.priority, o.cpus)
                t_plant = time.monotonic()
                self.say(f"graph up: {', '.join(c.role for c in self.children)}")
                failure, code = self._supervise(monitor, plant, t_plant)
            except _NodeDied as exc:
                failure, code = exc.describe(), EXIT_FAILED
            except KeyboardInterrupt:
                failure, code = f"interrupted ({self._stop_signal or 'SIGINT'})", \
                    EXIT_INTERRUPTED
            t_end = time.monotonic()
            for c in self.children:
                c.poll()
                if c.cpu_end is None:
                    c.cpu_end = c.cpu_last
            # everything but the recorder, then the recorder (it closes the bag)
            nodes = [c for c in self.children if c.role != "recorder"]
            if code == EXIT_OK:
                monitor.spin(0.5)  # the last tick's messages reach the recorder
            stop_children(nodes, o.stop_timeout)
            if "recorder" in {c.role for c in self.children}:
                monitor.spin(0.2)
                stop_children([c for c in self.children if c.role == "recorder"],
                              max(o.stop_timeout, 10.0))
        finally:
            monitor.close()
            for s, h in old.items():
                signal.signal(s, h)
        unclean = [c for c in self.children
                   if c.returncode not in (0, None) and (c.signals or code == EXIT_OK)]
        if code == EXIT_OK and unclean:
            failure = "; ".join(f"{c.label} did not stop cleanly: exit code {c.returncode}"
                                + (f" after {', '.join(c.signals)}" if c.signals else "")
                                for c in unclean)
            code = EXIT_FAILED
        self.result = self._summary(t_plant, t_end, code, failure)
        self._print_summary()
        if failure:
            print(f"[bringup] FAILED: {failure}" if code == EXIT_FAILED
                  else f"[bringup] {failure}", file=sys.stderr, flush=True)
        for c in self.children:
            if c.returncode not in (0, None) or (code == EXIT_FAILED and failure
                                                 and f"node {c.role} " in failure):
                if code != EXIT_FAILED:
                    print(f"[bringup] {c.label} exited with code {c.returncode} after "
                          f"{', '.join(c.signals) or 'no signal'}", file=sys.stderr,
                          flush=True)
                print(f"[bringup] end of {c.log_file}:\n{c.log_tail()}", file=sys.stderr,
                      flush=True)
        if self.o.record is not None:
            (self.run_dir / "run.json").write_text(json.dumps(self.result, indent=2) + "\n")
        return code

    def _recorded_outputs(self, namespace: str) -> list[str]:
        """Topics whose publishers (other than the plant) the recorder must have matched
        before the plant starts."""
        from sma_controller.graph.recorder import resolve_topic

        outputs = {"estimator": ["estimate"], "zone_selector": ["zone"],
                   "reference": ["reference"], "controller": ["voltage_cmd",
                                                              "controller/status"],
                   "open_loop": ["voltage_cmd"]}
        topics: list[str] = []
        for role in self.roles():
            for t in outputs.get(role, []):
                name = resolve_topic(t, namespace)
                if name not in topics:
                    topics.append(name)
        return topics

    def _supervise(self, monitor: Monitor, plant: Child, t0: float) -> tuple[str | None, int]:
        o = self.o
        last_print = time.monotonic()
        last_tick = (-1, time.monotonic())
        while True:
            monitor.spin(0.1)
            if self._t_cpu0 is None and monitor.plant_ticks and monitor.plant_ticks[-1][1] > 0:
                # CPU baseline: the plant is ticking (start-up costs excluded)
                self._t_cpu0 = time.monotonic()
                for c in self.children:
                    c.sample()
                    c.cpu_start = c.cpu_last
            if self._stop_signal:
                raise KeyboardInterrupt
            rc = plant.poll()
            for c in self.children:
                c.poll()
            if rc is not None:
                if rc == 0 and o.duration > 0:
                    return None, EXIT_OK
                raise _NodeDied(plant)
            dead = self._died(exclude=(self.plant_role,))
            if dead is not None:
                raise _NodeDied(dead)
            now = time.monotonic()
            ticks = monitor.plant_ticks
            if ticks:
                if ticks[-1][1] != last_tick[0]:
                    last_tick = (ticks[-1][1], now)
                elif now - last_tick[1] > o.stall_timeout:
                    raise _NodeDied(None, self._stall_report(monitor, ticks[-1][1]))
            elif now - t0 > o.start_timeout:
                raise _NodeDied(None, "no /diagnostics from the plant "
                                f"{o.start_timeout:g} s after its start")
            if now - last_print >= o.progress_every:
                last_print = now
                self.say(self._progress(monitor, now - t0))

    def _progress(self, monitor: Monitor, wall: float) -> str:
        ticks = monitor.plant_ticks
        if not ticks:
            return f"waiting for the plant ({wall:.1f} s)"
        w1, k1, t1 = ticks[-1]
        recent = [x for x in ticks if w1 - x[0] <= 5.0]
        w0, k0, _ = recent[0]
        rate = (k1 - k0) / (w1 - w0) if w1 > w0 else float("nan")
        dt = t1 / k1 if k1 > 0 else 0.005
        dur = f" / {self.o.duration:g}" if self.o.duration > 0 else ""
        text = f"sim {t1:8.2f}{dur} s   {rate:7.1f} ticks/s   {rate * dt:5.2f}x real time"
        st = plant_status(monitor.status)
        if self.o.clock == "realtime" and st:
            late = st.get("late_ticks", st.get("lost_samples", "?"))
            text += f"   missed {st.get('missed_commands', '?')} late {late}"
        return text

    def _stall_report(self, monitor: Monitor, tick: int) -> str:
        why = ("the plant is still waiting for its subscribers to match (see its log)"
               if tick == 0 else "lockstep deadlock?")
        lines = [f"the plant made no progress for {self.o.stall_timeout:g} s at tick {tick} "
                 f"({why}); last diagnostics:"]
        for name, values in sorted(monitor.status.items()):
            shown = {k: v for k, v in values.items() if k in ("tick", "_message")
                     or "tick" in k or "dropped" in k or "duplicate" in k}
            lines.append(f"  {name}: {shown}")
        return "\n".join(lines)

    # ---- figures --------------------------------------------------------------------
    def _summary(self, t_plant: float | None, t_end: float, code: int,
                 failure: str | None) -> dict[str, Any]:
        o = self.o
        res: dict[str, Any] = {
            "scenario": o.scenario.name, "scenario_file": str(o.scenario.path or ""),
            "clock": o.clock, "controller": o.controller, "duration_s": o.duration,
            "plant": o.plant, "namespace": o.namespace, "domain_id": o.domain_id,
            "scheduling": priority_text(o.priority), "exit_code": code,
            "mode": "composed" if o.compose else "processes",
            "failure": failure, "run_dir": str(self.run_dir),
            "bag": str(self.bag_dir) if self.bag_dir else None,
            "nodes": {},
        }
        res["wall_s"] = (t_end - t_plant) if t_plant is not None else math.nan
        wall = (t_end - self._t_cpu0) if self._t_cpu0 is not None else math.nan
        res["cpu_window_s"] = wall
        total = 0.0
        for c in self.children:
            entry: dict[str, Any] = {"package": c.package, "executable": c.executable,
                                     "path": c.path, "pid": c.proc.pid if c.proc else None,
                                     "exit_code": c.returncode, "signals": c.signals,
                                     "log": str(c.log_file), "cpu_total_s": c.cpu_end}
            if c.cpu_start is not None and c.cpu_end is not None and wall > 0:
                run_cpu = c.cpu_end - c.cpu_start
                entry["cpu_run_s"] = run_cpu
                entry["cpu_percent"] = 100.0 * run_cpu / wall
                if c.role != "recorder":
                    total += run_cpu
            res["nodes"][c.role] = entry
        res["graph_cpu_percent"] = 100.0 * total / wall if wall > 0 else math.nan
        plant = next((c for c in self.children if c.role == self.plant_role), None)
        if plant is not None:
            try:
                info = parse_plant_log(plant.log_file.read_text(errors="replace"))
            except OSError:
                info = {}
            res["plant_log"] = info
            if "final_tick" in info:
                dt = float(node_parameters(o.scenario, "plant", o.clock, o.controller,
                                           o.duration).get("sample_time", 0.005))
                sim = info["final_tick"] * dt
                res["sim_s"] = sim
                if "start_wall" in info and "end_wall" in info:
                    span = info["end_wall"] - info["start_wall"]
                    res["tick_wall_s"] = span
                    res["speed_factor"] = sim / span if span > 0 else math.nan
        if self.bag_dir is not None and (self.bag_dir / "metadata.yaml").is_file():
            meta = yaml.safe_load((self.bag_dir / "metadata.yaml").read_text())
            info = meta["rosbag2_bagfile_information"]
            res["bag_counts"] = {t["topic_metadata"]["name"]: t["message_count"]
                                 for t in info["topics_with_message_count"]}
            res["bag_messages"] = info["message_count"]
        return res

    def _print_summary(self) -> None:
        r = self.result
        if self.o.quiet:
            return
        lines = [f"scenario {r['scenario']} ({r['clock']}, {r['controller']}): "
                 + ("done" if r["exit_code"] == 0 else f"exit {r['exit_code']}")]
        if "speed_factor" in r:
            lines.append(f"  simulated {r['sim_s']:.2f} s in {r['tick_wall_s']:.2f} s of wall "
                         f"time: {r['speed_factor']:.2f}x real time")
        pl = r.get("plant_log", {})
        if "rate_hz" in pl:
            lines.append(f"  plant: rate {pl['rate_hz']:.3f} Hz, late ticks {pl['late_ticks']},"
                         f" missed commands {pl['missed_commands']}, strain-to-voltage latency"
                         f" p50 {pl['latency_p50_ms']:.3f} ms p99 {pl['latency_p99_ms']:.3f} ms")
        cpu = [f"{role} {e['cpu_percent']:.1f} %" for role, e in r["nodes"].items()
               if "cpu_percent" in e]
        if cpu:
            lines.append(f"  CPU over {r['cpu_window_s']:.1f} s (% of one core): "
                         + ", ".join(cpu)
                         + f"; graph without recorder {r['graph_cpu_percent']:.1f} %")
        if "bag_counts" in r:
            lines.append(f"  bag {r['bag']}: {r['bag_messages']} messages: " + ", ".join(
                f"{t} {n}" for t, n in r["bag_counts"].items()))
        for ln in lines:
            print(f"[bringup] {ln}", flush=True)


class _NodeDied(Exception):
    def __init__(self, child: Child | None, text: str = "") -> None:
        super().__init__(text)
        self.child = child
        self.text = text

    def describe(self) -> str:
        if self.child is None:
            return self.text
        c = self.child
        rc = c.returncode
        how = f"exited with code {rc}" if rc is not None and rc >= 0 \
            else f"was killed by {signal.Signals(-rc).name}" if rc is not None else "failed"
        return f"node {c.label} {how}; log {c.log_file}"
