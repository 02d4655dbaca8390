"""bringup: start the SMA node graph for one scenario, as separate processes (or composed
in one process with ``--compose``).

    python -m sma_controller.bringup [SCENARIO] [--clock lockstep|realtime]
        [--controller variable|fixed] [--duration S] [--record DIR] [--compose]
        [--plant sim | --plant serial --port PATH] [--domain-id N|auto]
        [--namespace NS] [--param ROLE.NAME=VALUE ...] [--dry-run]
    ros2 run sma_controller bringup ...          (the installed executable)

SCENARIO is a scenario name (``config/scenarios/<name>.yaml`` installed in
share/sma_controller, e.g. ``p6_square``) or the path of a scenario YAML (format:
``config/scenarios/README.md``). The bring-up

1. resolves every executable the way ``ros2 run <pkg> <exe>`` does (ament index prefix of
   the package, then ``lib/<pkg>/<exe>``): plant_node (or a hardware driver,
   ``--plant serial``), ekf_node, zone_selector_node, controller_node, reference_node
   and, with ``--record``, recorder_node;
2. writes one ROS params file per node (``/**: ros__parameters:``): the scenario's
   ``common`` section, then the node's own section, then what the command line fixes:
   ``clock``, ``use_sim_time`` (true for every node but the plant in lockstep),
   ``duration`` (plant), ``controller`` (controller), then ``--param`` overrides;
3. starts the recorder (if any) and waits for its subscriptions, starts the downstream
   nodes and waits until they all subscribe ``strain``, then starts the plant, each as
   ``<exe> --ros-args --params-file <file> -r __ns:=<namespace>`` in the chosen
   ROS_DOMAIN_ID, stdout and stderr into ``<logs>/<role>.log``;
4. shows progress (simulated time / duration, ticks per second, the real-time factor)
   from the plant's /diagnostics;
5. stops when the plant exits (it does at ``duration``), on Ctrl-C / SIGTERM, or when a
   node dies: SIGINT to every node (the recorder last, so it closes the bag after the
   last message), SIGTERM after ``--stop-timeout`` s, then SIGKILL;
6. prints the figures: lockstep speed factor; in real time the plant's tick rate, late
   ticks, missed commands, strain-to-voltage latency p50/p99 (measured in the plant);
   CPU per node over the run (``/proc/<pid>/stat`` utime + stime) and the bag's message
   counts. With ``--record DIR`` they are also written to ``DIR/run.json``.

With ``--compose`` the nodes of steps 1-3 run in ONE process with one executor
(:mod:`sma_controller.composed_graph`, the executable ``composed_graph``, given the same
per-node params files): same node names, parameters, topics and QoS; the recorder stays
its own process. Its figures are those of the one process (role ``graph``).

Exit status: 0 done, 1 a node died or did not stop cleanly (the message names it and
shows the end of its log), 2 bad arguments / scenario / missing executable, 130
interrupted.

``--record DIR`` makes DIR a run directory: ``DIR/bag`` (rosbag2, MCAP, metadata v9:
every graph topic, see :mod:`sma_controller.recorder`), ``DIR/logs``, ``DIR/params`` and
``DIR/run.json``. ``python -m sma_controller.report DIR --out OUT`` turns it into the
offline runner's metrics.json and plots.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROLES = ("plant", "estimator", "zone_selector", "controller", "reference")
OPTIONAL_ROLES = ("open_loop",)
#: role -> (package, executable); the plant by --plant kind
EXECUTABLES: dict[str, tuple[str, str]] = {
    "estimator": ("sma_ekf", "ekf_node"),
    "zone_selector": ("sma_controller", "zone_selector_node"),
    "controller": ("sma_controller", "controller_node"),
    "reference": ("sma_controller", "reference_node"),
    "open_loop": ("sma_controller", "open_loop_node"),
    "recorder": ("sma_controller", "recorder_node"),
}
PLANTS: dict[str, tuple[str, str]] = {
    "sim": ("sma_plant", "plant_node"),
    "serial": ("sma_plant", "serial_driver_node"),
}
DEFAULT_NAMESPACE = "/sma"
DEFAULT_SCENARIO = "p6_square"
RECORD_QOS_DEPTH = 1000
#: the same with --compose: the composed graph outruns the recorder (measured at load
#: average 20 on 2 cores: 10-20 % of the samples of a 25 s P6 run lost at depth 1000),
#: so the histories hold 50 s of ticks; the recorder stays outside the handshake, so a
#: recorder slower than that on a long run still loses samples (the bag's counts show it)
RECORD_QOS_DEPTH_COMPOSED = 10000

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

LOG_FORMAT = "[{severity}] [{time}] [{name}]: {message}"
#: rmw_fastrtps publication mode of the nodes of a run without a recorder, unless the
#: environment sets one (SYNCHRONOUS: no sender thread between a publish and the DDS
#: write; measured: fewer wake-ups per tick and a faster lockstep, results unchanged).
#: A recorded run keeps Fast DDS's default (asynchronous): measured on a loaded machine
#: (load average 17 on 2 cores), the recorder lost 3 strain / 20 voltage_cmd samples of
#: 5001 of a composed lockstep run in synchronous mode, none in asynchronous mode.
FASTRTPS_PUBLICATION_MODE = "SYNCHRONOUS"


class BringupError(RuntimeError):
    """A usage / scenario / installation problem (exit status 2)."""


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
# Scenarios


class _Loader(yaml.SafeLoader):
    """YAML loader that reads 5e-8 as a float (YAML 1.1 wants 5.0e-8), as ROS does."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                  |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                  |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
                  |[-+]?\.(?:inf|Inf|INF)
                  |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(text: str) -> Any:
    return yaml.load(text, Loader=_Loader)  # noqa: S506 - a SafeLoader subclass


def scenarios_dir() -> Path:
    """share/sma_controller/config/scenarios of the installed package."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory("sma_controller")) / "config" / "scenarios"


def scenario_names() -> list[str]:
    try:
        return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))
    except Exception:  # not installed
        return []


def scenario_path(spec: str) -> Path:
    """A scenario file from a path or an installed scenario name."""
    p = Path(spec)
    if p.suffix in (".yaml", ".yml") or os.sep in spec:
        if not p.is_file():
            raise BringupError(f"scenario file {spec!r} not found")
        return p
    try:
        cand = scenarios_dir() / f"{spec}.yaml"
    except Exception as exc:
        raise BringupError(f"cannot find installed scenarios: {exc}") from exc
    if not cand.is_file():
        raise BringupError(f"unknown scenario {spec!r}; installed: "
                           + ", ".join(scenario_names()))
    return cand


@dataclass
class Scenario:
    """A scenario file (config/scenarios/README.md): ``scenario`` header and one
    parameter section per node role."""

    name: str
    path: Path | None
    text: str
    description: str = ""
    protocol: str = ""
    case: str = ""
    duration: float = 0.0
    clock: str = "lockstep"
    controller: str = "variable"
    graph: list[str] = field(default_factory=lambda: list(ROLES))
    report: dict[str, Any] = field(default_factory=dict)
    open_loop_schedule: dict[str, Any] = field(default_factory=dict)
    common: dict[str, Any] = field(default_factory=dict)
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)

    @classmethod
    def from_text(cls, text: str, path: Path | None = None) -> Scenario:
        doc = load_yaml(text) or {}
        if not isinstance(doc, dict) or not isinstance(doc.get("scenario"), dict):
            raise BringupError(f"{path or 'scenario'}: needs a 'scenario:' mapping")
        head = doc["scenario"]
        known = set(ROLES) | set(OPTIONAL_ROLES) | {"scenario", "common", "recorder"}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise BringupError(f"{path or 'scenario'}: unknown sections {unknown} "
                               f"(known: {sorted(known)})")
        graph = list(head.get("graph", ROLES))
        for role in graph:
            if role not in ROLES and role not in OPTIONAL_ROLES:
                raise BringupError(f"scenario graph: unknown role {role!r}")
        if "plant" not in graph:
            raise BringupError("scenario graph: the plant is needed")
        sections = {}
        for role in (*ROLES, *OPTIONAL_ROLES, "recorder"):
            sec = doc.get(role) or {}
            if not isinstance(sec, dict):
                raise BringupError(f"scenario section {role!r} must be a mapping")
            sections[role] = sec
        sc = cls(
            name=str(head.get("name") or (path.stem if path else "scenario")),
            path=path, text=text,
            description=str(head.get("description", "")),
            protocol=str(head.get("protocol", "")),
            case=str(head.get("case", "")),
            duration=float(head.get("duration", 0.0)),
            clock=str(head.get("clock", "lockstep")),
            controller=str(head.get("controller", "variable")),
            graph=graph,
            report=dict(head.get("report") or {}),
            open_loop_schedule=dict(head.get("open_loop_schedule") or {}),
            common=dict(doc.get("common") or {}),
            sections=sections,
        )
        if sc.clock not in ("lockstep", "realtime"):
            raise BringupError(f"scenario clock: {sc.clock!r} is not lockstep or realtime")
        if sc.controller not in ("variable", "fixed"):
            raise BringupError(f"scenario controller: {sc.controller!r} is not variable "
                               "or fixed")
        if not sc.duration >= 0.0:
            raise BringupError("scenario duration must be >= 0 s")
        return sc

    @classmethod
    def load(cls, spec: str) -> Scenario:
        path = scenario_path(spec)
        return cls.from_text(path.read_text(encoding="utf-8"), path)


def _nested(params: dict[str, Any]) -> dict[str, Any]:
    """{'model.A_S': 1.0} -> {'model': {'A_S': 1.0}} (merging with nested input)."""
    out: dict[str, Any] = {}
    for key, value in params.items():
        parts = str(key).split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        if isinstance(value, dict):
            d.setdefault(parts[-1], {}).update(_nested(value))
        else:
            d[parts[-1]] = value
    return out


def _flat(params: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flat(value, name + "."))
        else:
            out[name] = value
    return out


def parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """``ROLE.NAME=VALUE`` (VALUE in YAML: 0.5, true, [1.0, 2.0], text) -> {role: {name: v}}."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        role, dot, name = key.partition(".")
        if not sep or not dot or not name:
            raise BringupError(f"--param {item!r}: expected ROLE.NAME=VALUE")
        if role not in (*ROLES, *OPTIONAL_ROLES, "recorder", "common"):
            raise BringupError(f"--param {item!r}: unknown role {role!r}")
        out.setdefault(role, {})[name] = load_yaml(text)
    return out


def node_parameters(sc: Scenario, role: str, clock: str, controller: str,
                    duration: float, overrides: dict[str, dict[str, Any]] | None = None
                    ) -> dict[str, Any]:
    """The flat parameter dict of one node (module docstring, step 2)."""
    ov = overrides or {}
    params: dict[str, Any] = {}
    if role != "recorder":
        params.update(_flat(sc.common))
        params.update(_flat(ov.get("common", {})))
    section = dict(sc.sections.get(role, {}))
    # the estimator's p0 / q may be a mapping of state names (expand_covariances)
    keep = {k: section.pop(k) for k in ("p0", "q")
            if role == "estimator" and isinstance(section.get(k), dict)}
    params.update(_flat(section))
    params.update(keep)
    lockstep = clock == "lockstep"
    params["use_sim_time"] = bool(lockstep and role != "plant")
    if role in ("plant", "estimator", "open_loop"):
        params["clock"] = clock
    if role == "open_loop":
        params.setdefault("wait_for_estimate", "estimator" in sc.graph)
    if role == "plant":
        params["duration"] = float(duration)
    if role == "controller":
        params["controller"] = controller
    params.update(_flat(ov.get(role, {})))
    return params


def open_loop_pulses(sc: Scenario, duration: float,
                     overrides: dict[str, dict[str, Any]] | None = None
                     ) -> dict[str, Any]:
    """``pulses`` and ``level`` of the open-loop node from ``scenario.open_loop_schedule``:

    * ``kind: p3_pulses`` (``start`` [s], optional ``over``, ``under`` [degC]): the P3
      pulse train of :func:`sma_controller.protocols_ekf.pulse_schedule` for the plant's
      load and h over the run's duration, at V_SAT (what the offline runner uses);
    * ``kind: p2_heat`` (``margin`` [degC], ``level`` [V], ``max_heat`` [s]): one pulse
      from 0 s until the noise-free plant reaches T1 = A_F + sigma / C_A + margin (P2).
    Without a schedule: {} (the open_loop section's own ``pulses`` and ``level``)."""
    spec = sc.open_loop_schedule
    if not spec:
        return {}
    from sma_controller.report import make_plant

    plant_params = node_parameters(sc, "plant", "lockstep", "variable", duration, overrides)
    act, v = make_plant(plant_params | {"noise_variance": 0.0})
    p = act.params
    kind = spec.get("kind")
    if kind == "p3_pulses":
        from sma_controller.protocols_ekf import pulse_schedule

        pulses = pulse_schedule(p, float(v["sigma"]), float(v["h"]),
                                float(spec.get("start", 60.0)), duration,
                                over=float(spec.get("over", 5.0)),
                                under=float(spec.get("under", 5.0)))
        level = p.V_SAT
    elif kind == "p2_heat":
        level = float(spec.get("level", p.V_SAT))
        target = p.A_F + float(v["sigma"]) / p.C_A + float(spec.get("margin", 4.0))
        n_max = int(round(float(spec.get("max_heat", 600.0)) / p.t_s))
        k = 0
        while act.state.T1 < target and k < n_max:
            act.step(level, p.t_s)
            k += 1
        pulses = [(0.0, k * p.t_s)]
    else:
        raise BringupError(f"open_loop_schedule kind {kind!r}: p3_pulses or p2_heat")
    return {"pulses": [float(x) for pair in pulses for x in pair], "level": float(level)}


def expand_covariances(params: dict[str, Any]) -> dict[str, Any]:
    """The estimator's ``p0`` / ``q`` given as a mapping of state names to variances
    (``{sigma: 0.01, h: 0.01}``: the other entries the library's defaults, the form of
    ``sma_ekf.filter.StateEstimator(p0=...)`` that the offline protocols use) become the
    full lists ekf_node takes, computed by the filter itself (so that a default changed in
    sma_ekf.filter is followed)."""
    keys = [k for k in ("p0", "q") if isinstance(params.get(k), dict)]
    if not keys:
        return params
    from sma_ekf.ekf_node import EKF_SPECS
    from sma_ekf.filter import StateEstimator
    from sma_plant.node_util import memory_from_values, model_from_values

    v = {s.name: s.default for s in EKF_SPECS} | params
    cutoff = float(v["noise_cutoff_hz"])
    est = StateEstimator(
        model_from_values(v), sigma0=float(v["sigma0"]), h0=float(v["h0"]),
        t_inf=float(v["t_inf"]), dt=float(v["sample_time"]),
        q=dict(v["q"]) if "q" in keys else (list(v["q"]) or None),
        r=float(v["r"]) or None,
        p0=dict(v["p0"]) if "p0" in keys else (list(v["p0"]) or None),
        noise_variance=float(v["noise_variance"]),
        noise_cutoff_hz=cutoff if cutoff > 0.0 else None,
        discretisation=str(v["discretisation"]), memory=memory_from_values(v))
    out = dict(params)
    for key, m in (("p0", est._P0), ("q", est.Q)):
        if key in keys:
            diag = np.diag(np.diag(m))
            out[key] = [float(x) for x in (np.diag(m) if np.array_equal(diag, m) else m.ravel())]
    return out


def write_params_file(path: Path, params: dict[str, Any]) -> Path:
    """A ROS 2 params file (``/**: ros__parameters:``) with ``params`` nested by '.'."""
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"/**": {"ros__parameters": _nested(params)}}
    path.write_text("# generated by sma_controller.bringup\n"
                    + yaml.safe_dump(doc, sort_keys=False, default_flow_style=False),
                    encoding="utf-8")
    return path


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


def child_setup(priority: tuple[str, int] | None):
    def setup() -> None:  # pragma: no cover - runs in the child
        _set_pdeathsig()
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
              priority: tuple[str, int] | None = None) -> None:
        self.log_file.parent.mkdir(parents=True, exist_ok=True)
        log = open(self.log_file, "wb")  # noqa: SIM115 - owned by the child
        cmd = self.command(namespace)
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log,
                                     stderr=subprocess.STDOUT, env=env,
                                     start_new_session=True,
                                     preexec_fn=child_setup(priority))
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


def plant_status(status: dict[str, dict[str, str]]) -> dict[str, str]:
    """The /diagnostics values of the plant role: plant_node ("plant: simulated plant")
    or serial_driver_node ("plant: serial driver"); both run as node "plant"."""
    for name, values in status.items():
        if name.startswith("plant: "):
            return values
    return {}


# -------------------------------------------------------------------------------------
# Log parsing (the plant's own figures)

_TIME_RE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[([^\]]*)\]: (.*)$")
_TIMING_RE = re.compile(
    r"plant timing: rate ([\d.]+) Hz, late ticks (\d+), missed commands (\d+), "
    r"latency p50 ([\d.nan]+) ms p99 ([\d.nan]+) ms")
_DURATION_RE = re.compile(r"plant: duration ([\d.e+-]+) s reached at tick (\d+)")


def parse_plant_log(text: str) -> dict[str, Any]:
    """Wall times of the plant's start and end lines and its timing line."""
    out: dict[str, Any] = {}
    for line in text.splitlines():
        m = _TIME_RE.match(line.strip())
        if not m:
            continue
        stamp, msg = float(m.group(2)), m.group(4)
        if msg.startswith("plant: first tick"):
            out["start_wall"] = stamp
        d = _DURATION_RE.search(msg)
        if d:
            out["end_wall"] = stamp
            out["final_tick"] = int(d.group(2))
        t = _TIMING_RE.search(msg)
        if t:
            out["rate_hz"] = float(t.group(1))
            out["late_ticks"] = int(t.group(2))
            out["missed_commands"] = int(t.group(3))
            out["latency_p50_ms"] = float(t.group(4))
            out["latency_p99_ms"] = float(t.group(5))
    return out


_MATCH_RE = re.compile(r"recorder: matched (\S+) publishers (\d+)")


def recorder_matches(log_file: Path) -> dict[str, int]:
    """The recorder's latest matched-publisher count per topic (from its log)."""
    out: dict[str, int] = {}
    try:
        text = log_file.read_text(errors="replace")
    except OSError:
        return out
    for m in _MATCH_RE.finditer(text):
        out[m.group(1)] = int(m.group(2))
    return out


# -------------------------------------------------------------------------------------
# The monitor (an rclpy node of the bring-up process: /diagnostics and the graph)


class Monitor:
    def __init__(self, namespace: str) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(args=[], context=self.context)
        self.node = rclpy.create_node("bringup_monitor", namespace=namespace,
                                      context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.namespace = namespace
        self.status: dict[str, dict[str, str]] = {}
        self.plant_ticks: list[tuple[float, int, float]] = []  # (wall, tick, t)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)

    def _on_diag(self, msg: Any) -> None:
        now = time.monotonic()
        for st in msg.status:
            values = {kv.key: kv.value for kv in st.values}
            values["_message"] = st.message
            values["_level"] = str(int.from_bytes(st.level, "little")
                                   if isinstance(st.level, bytes) else int(st.level))
            self.status[st.name] = values
            if st.name.startswith("plant:") and "tick" in values:
                try:
                    self.plant_ticks.append((now, int(values["tick"]),
                                             float(values.get("t [s]", "nan"))))
                except ValueError:
                    pass

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(left, 0.05))

    def subscribers(self, topic: str) -> list[str]:
        name = topic if topic.startswith("/") else f"{self.namespace.rstrip('/')}/{topic}"
        return [i.node_name for i in self.node.get_subscriptions_info_by_topic(name)]

    def close(self) -> None:
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            self._rclpy.try_shutdown(context=self.context)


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


#: the role of the one process of a composed graph
COMPOSED_ROLE = "graph"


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
            children.append(Child(role, pkg, exe, path, pfile, self.log_dir / f"{role}.log"))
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
                    c.start(o.namespace, env, o.priority)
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
                plant.start(o.namespace, env, o.priority)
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
        from sma_controller.recorder import resolve_topic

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


# -------------------------------------------------------------------------------------
# Command line


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m sma_controller.bringup",
        description="Start the SMA node graph (plant, estimator, zone selector, controller, "
                    "reference) for one scenario as separate processes.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="installed scenarios: " + (", ".join(scenario_names()) or "(none found)"))
    ap.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO,
                    help=f"scenario name or YAML file (default {DEFAULT_SCENARIO})")
    ap.add_argument("--clock", choices=("lockstep", "realtime"), default=None,
                    help="lockstep (deterministic, as fast as the graph) or realtime "
                         "(200 Hz wall clock); default: the scenario's")
    ap.add_argument("--controller", choices=("variable", "fixed"), default=None,
                    help="variable (zone-scheduled) or fixed PID; default: the scenario's")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated time [s] after which the plant stops (default: the "
                         "scenario's; 0 = until Ctrl-C)")
    ap.add_argument("--record", type=Path, default=None, metavar="DIR",
                    help="run directory: DIR/bag (rosbag2, MCAP), DIR/logs, DIR/params, "
                         "DIR/run.json")
    ap.add_argument("--plant", choices=tuple(PLANTS), default="sim",
                    help="sim: plant_node; serial: the hardware driver (with --port)")
    ap.add_argument("--port", default="", help="serial device of --plant serial")
    ap.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="namespace of the graph")
    ap.add_argument("--domain-id", default=None,
                    help="ROS_DOMAIN_ID of the run: a number 0..101 or 'auto' (random "
                         "1..100); default: $ROS_DOMAIN_ID or 0")
    ap.add_argument("--param", "-p", action="append", default=[], metavar="ROLE.NAME=VALUE",
                    help="override a node parameter, e.g. -p estimator.h0=20.0 "
                         "(roles: " + ", ".join((*ROLES, *OPTIONAL_ROLES, "common")) + ")")
    ap.add_argument("--log-dir", type=Path, default=None,
                    help="logs and params files without --record (default: a temp dir)")
    ap.add_argument("--record-clock", action="store_true", help="also record /clock")
    ap.add_argument("--stop-timeout", type=float, default=5.0,
                    help="seconds between SIGINT and SIGTERM when stopping (default 5)")
    ap.add_argument("--stall-timeout", type=float, default=30.0,
                    help="fail when the plant's tick does not move for this long [s]")
    ap.add_argument("--progress", type=float, default=2.0, metavar="S",
                    help="progress line every S seconds (default 2)")
    ap.add_argument("--settle", type=float, default=None, metavar="S",
                    help="wait S seconds after the graph is up before the plant starts "
                         "(default 1 in real time, 0 in lockstep)")
    ap.add_argument("--priority", default="auto", metavar="auto|normal|nice:N|rt:N",
                    help="scheduling of the nodes: auto (default: in real time SCHED_FIFO "
                         f"{AUTO_RT_PRIORITY} where permitted, else normal), normal, nice:N "
                         "(-20..19) or rt:N (SCHED_FIFO priority 1..99, needs CAP_SYS_NICE "
                         "or an rtprio limit)")
    ap.add_argument("--compose", action="store_true",
                    help="run the nodes in one process with one executor (composed_graph), "
                         "as a component container does: same names, parameters, topics "
                         "and QoS")
    ap.add_argument("--executor", choices=("events", "single"), default="events",
                    help="--compose: the executor of the one process (default events)")
    ap.add_argument("--dry-run", action="store_true",
                    help="resolve executables, write the params files, print the commands")
    ap.add_argument("--quiet", action="store_true", help="no progress and summary")
    return ap


def domain_id(value: str | None) -> int:
    if value is None:
        value = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
    if value == "auto":
        current = os.environ.get("ROS_DOMAIN_ID")
        choices = [d for d in range(1, 101) if str(d) != current]
        return random.SystemRandom().choice(choices)
    try:
        d = int(value)
    except ValueError:
        raise BringupError(f"--domain-id {value!r}: a number or 'auto'") from None
    if not 0 <= d <= 232:
        raise BringupError(f"--domain-id {d}: out of range")
    return d


def options_from_args(ns: argparse.Namespace) -> RunOptions:
    sc = Scenario.load(ns.scenario)
    duration = sc.duration if ns.duration is None else float(ns.duration)
    if not duration >= 0.0:
        raise BringupError("--duration must be >= 0 s")
    # a board has a wall clock only: --plant serial runs in real time unless told otherwise
    # (and an explicit --clock lockstep is refused by Bringup.plan with the reason)
    clock = ns.clock or ("realtime" if ns.plant == "serial" else sc.clock)
    return RunOptions(
        scenario=sc, clock=clock, controller=ns.controller or sc.controller,
        duration=duration, plant=ns.plant, port=ns.port, record=ns.record,
        log_dir=ns.log_dir, namespace="/" + ns.namespace.strip("/"),
        domain_id=domain_id(ns.domain_id), overrides=parse_overrides(ns.param),
        stop_timeout=ns.stop_timeout, stall_timeout=ns.stall_timeout,
        record_clock=ns.record_clock, progress_every=ns.progress, quiet=ns.quiet,
        settle=(ns.settle if ns.settle is not None
                else 1.0 if clock == "realtime" else 0.0),
        priority=parse_priority(ns.priority, clock), compose=ns.compose,
        executor=ns.executor)


def main(argv: list[str] | None = None) -> int:
    ns = build_parser().parse_args(argv)
    try:
        opts = options_from_args(ns)
        b = Bringup(opts)
        children = b.plan()
    except BringupError as exc:
        print(f"[bringup] error: {exc}", file=sys.stderr, flush=True)
        return EXIT_USAGE
    if ns.dry_run:
        for c in children:
            print(f"{c.role}: ROS_DOMAIN_ID={opts.domain_id} "
                  + " ".join(c.command(opts.namespace)))
        return EXIT_OK
    return b.run()


if __name__ == "__main__":
    raise SystemExit(main())
