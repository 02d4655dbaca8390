"""calibrate: the in-situ calibration of a wire from a recorded bag of the graph, written
as the ROS 2 parameter file that ``ekf_node`` (and ``plant_node``) take.

    python -m sma_controller.calibrate --bag DIR --window 140 --out wire.yaml

DIR is a rosbag2 bag written by the recorder (``sma_controller.graph.recorder``: MCAP,
a directory with metadata.yaml) or a bring-up run directory holding ``bag/``, of the
simulated plant or of the hardware driver (the same topics). The data are the
``strain`` topic's samples (``StrainMeasurement``: tick, measured ``strain`` and
``voltage_applied``, the voltage the plant or the board held over the tick that ended
at that sample: GRAPH.md), from the first recorded tick over ``--window`` seconds; the
fit is :func:`sma_plant.identify.insitu.calibrate` (a MAP fit of sigma, h and the
spreads of :data:`sma_plant.identify.spreads.SPREADS` by replaying the plant on the
recorded voltages), the checks of the data :func:`sma_plant.identify.insitu.window_data`.
``voltage_cmd`` is read only to fill gaps (``--fill-gaps``).

Refused, with the reason on stderr and exit code 2: a bag without the strain topic
(or without samples on it), a window shorter than ``--min-window`` or longer than the
recording, a recording that does not start at rest (``--rest`` seconds at 0 V: the
replay starts the wire at rest at the ambient), a window without heating, non-finite
samples, missing ticks (a sample the recorder lost, a late real-time tick) unless every
gap is at most ``--fill-gaps`` ticks (then the missing voltage is the recorded command
of the tick before, else the previous voltage held, and the strain is interpolated).

Defaults from the bag when the bring-up recorded the run (custom data
``sma.scenario``: every node's parameters): the base wire is the estimator's
``model.*`` (else thesis Table 4; ``--base`` a named set or a YAML), the priors of
sigma and h are centred on the estimator's ``sigma0`` and ``h0`` (else 200 MPa and 15
W/(m^2 K)) with the robustness benchmark's standard deviations 20 and 15 (the P5
initial variances 400, 225), the noise model is the estimator's
``noise_variance`` / ``noise_cutoff_hz``, and the replay's memory rule (MODEL.md 6) the
estimator's ``model.memory`` (``--memory`` to choose; ``return_point_crossing`` gives a
cost without the step-boundary staircase, README "Transformation memory").

Outputs: ``--out`` (the calibrated wire, :meth:`sma_plant.model.Parameters.to_yaml`,
``model.<field>`` under ``/**``: the file ``sma_plant.identify`` writes) and beside it
``<out>.json`` (the fit: fitted sigma and h, z, Laplace standard deviations, cost,
iterations; the data: bag, topic, ticks, gaps filled, priors). The fitted sigma and h
and the wire's ambient are printed as ``-p sigma0:=... -p h0:=... -p t_inf:=...`` for
ekf_node (``ekf_node_parameters`` in the JSON): sigma and h are the run's, not the wire's,
and ekf_node's ambient is its ``t_inf`` parameter, not ``model.T_inf`` (the offline
runner gives the filter ``t_inf = T_inf`` of its wire); they are not in the parameter
file, which every node of the graph may load (the plant has a ``t_inf`` of its own).

Why here and not in ``sma_plant.identify``: the identification is a science package
(no ROS package, no graph tooling: test_layout); reading a bag needs the sma_msgs
definitions (the recorder's typestore, through the ament index) and the recorder's
conventions (namespace, scenario custom data), which live in ``sma_controller.graph``;
sma_controller depends on sma_plant, not the reverse.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

STRAIN_TYPE = "sma_msgs/msg/StrainMeasurement"
COMMAND_TYPE = "sma_msgs/msg/VoltageCommand"
#: the priors' standard deviations by default (the robustness benchmark's, the P5
#: initial variances 400 MPa^2 and 225 (W/(m^2 K))^2)
SIGMA_STD, H_STD = 20.0, 15.0
#: the ekf_node defaults of sigma0 and h0, the priors' means without a recorded scenario
SIGMA0, H0 = 200.0, 15.0


class BagError(ValueError):
    """A bag that cannot be calibrated from; the message says why."""


@dataclass
class BagSamples:
    """The strain samples of a bag (every recorded message, in bag order) and what the
    bag says about the run."""

    path: Path
    topic: str
    ticks: np.ndarray
    strain: np.ndarray
    voltage_applied: np.ndarray
    commands: dict[int, float]
    estimator: dict[str, Any] = field(default_factory=dict)
    topics: list[str] = field(default_factory=list)


def read_samples(path: str | Path, namespace: str | None = None) -> BagSamples:
    """The strain samples (and voltage commands) of the bag at ``path``: the topic
    ``<namespace>/strain`` (namespace: ``namespace``, else the recorder's, else the one
    StrainMeasurement topic of the bag). BagError when there is none."""
    import yaml
    from rosbags.rosbag2 import Reader

    from sma_controller.graph.bringup import load_yaml
    from sma_controller.graph.recorder import SCENARIO_KEY, resolve_topic, typestore
    from sma_controller.graph.report import _connection_store, bag_path

    try:
        bag = bag_path(path)
    except FileNotFoundError as exc:
        raise BagError(str(exc)) from None
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = meta.get("custom_data") or {}
    doc = load_yaml(custom.get(SCENARIO_KEY, "")) or {}
    estimator = dict(((doc.get("run") or {}).get("nodes") or {}).get("estimator") or {})
    if namespace is None and custom.get("sma.recorder"):
        namespace = json.loads(custom["sma.recorder"]).get("namespace")
    store = typestore()
    own: dict[tuple[str, str], Any] = {}
    with Reader(bag) as reader:
        conns = list(reader.connections)
        topics = sorted({c.topic for c in conns})
        strain_conns = [c for c in conns if c.msgtype == STRAIN_TYPE]
        if namespace is not None:
            want = resolve_topic("strain", namespace)
            strain_conns = [c for c in strain_conns if c.topic == want]
        else:
            want = None
        if not strain_conns:
            raise BagError(f"{bag}: no {want or 'strain'} topic of type {STRAIN_TYPE} "
                           f"(topics: {', '.join(topics) or 'none'}); the calibration needs "
                           "the measured strain and the applied voltage")
        names = sorted({c.topic for c in strain_conns})
        if len(names) > 1:
            raise BagError(f"{bag}: several strain topics {names}: give --namespace")
        topic = names[0]
        cmd_topic = topic.rsplit("/", 1)[0] + "/voltage_cmd"
        cmd_conns = [c for c in conns if c.topic == cmd_topic and c.msgtype == COMMAND_TYPE]
        stores = {c.id: _connection_store(c, store, own) for c in strain_conns + cmd_conns}
        ticks, strain, volt, commands = [], [], [], {}
        for conn, _t, raw in reader.messages(connections=strain_conns + cmd_conns):
            msg = stores[conn.id].deserialize_cdr(raw, conn.msgtype)
            if conn.topic == topic:
                ticks.append(int(msg.tick))
                strain.append(float(msg.strain))
                volt.append(float(msg.voltage_applied))
            else:
                commands.setdefault(int(msg.tick), float(msg.voltage))
    if not ticks:
        raise BagError(f"{bag}: no message on {topic}")
    return BagSamples(bag, topic, np.asarray(ticks, dtype=np.int64), np.asarray(strain),
                      np.asarray(volt), commands, estimator, topics)


def _pair(text: str, what: str) -> tuple[float, float]:
    try:
        mean, std = (float(x) for x in str(text).split(","))
    except ValueError:
        raise SystemExit(f"{what}: MEAN,STD expected, got {text!r}") from None
    if not (math.isfinite(mean) and math.isfinite(std) and std > 0.0):
        raise SystemExit(f"{what}: a finite mean and a positive standard deviation")
    return mean, std


def _base(spec: str | None, estimator: dict[str, Any]):
    """(the base wire, where it came from)."""
    from sma_plant.model import Parameters

    if spec:
        if Path(spec).is_file():
            return Parameters.from_yaml(spec), spec
        return Parameters.named(spec), spec
    if any(str(k).startswith("model.") for k in estimator):
        from sma_plant.ros.node_util import model_from_values

        return model_from_values(estimator), "the bag's estimator (model.*)"
    return Parameters.thesis(), "thesis"


def build_parser() -> argparse.ArgumentParser:
    from sma_plant.identify.insitu import STRATEGIES
    from sma_plant.model import MEMORY_RULES

    ap = argparse.ArgumentParser(
        prog="python -m sma_controller.calibrate",
        description="Calibrate a wire (sigma, h and the parameter spreads, MAP fit) from a "
                    "recorded bag of the graph and write it as a ROS 2 parameter file.")
    ap.add_argument("--bag", required=True, help="rosbag2 bag directory or run directory")
    ap.add_argument("--window", type=float, default=140.0,
                    help="seconds from the first recorded tick (default %(default)g)")
    ap.add_argument("--out", required=True, type=Path,
                    help="parameter file to write (and <out>.json beside it)")
    ap.add_argument("--unknowns", default="all",
                    help="comma-separated: sigma, h and names of SPREADS, or all (default)")
    ap.add_argument("--strategy", default="plain", choices=STRATEGIES,
                    help="optimiser strategy (default %(default)s)")
    ap.add_argument("--max-iter", type=int, default=15)
    ap.add_argument("--base", default=None,
                    help="the wire the spreads are about: a named set (thesis, dsc) or a "
                         "YAML (default: the bag's estimator wire, else thesis)")
    ap.add_argument("--sigma-prior", default=None, metavar="MEAN,STD",
                    help=f"prior of the load [MPa] (default: the bag's sigma0 or {SIGMA0:g}, "
                         f"{SIGMA_STD:g})")
    ap.add_argument("--h-prior", default=None, metavar="MEAN,STD",
                    help=f"prior of h [W/(m^2 K)] (default: the bag's h0 or {H0:g}, "
                         f"{H_STD:g})")
    ap.add_argument("--fill-gaps", type=int, default=0, metavar="N",
                    help="fill gaps of at most N missing ticks (default 0: refuse any)")
    ap.add_argument("--min-window", type=float, default=60.0,
                    help="refuse a shorter window [s] (default %(default)g)")
    ap.add_argument("--rest", type=float, default=1.0,
                    help="seconds at 0 V required at the start (default %(default)g; 0: "
                         "no check)")
    ap.add_argument("--memory", default=None, choices=MEMORY_RULES,
                    help="the replay's memory rule, MODEL.md 6 (default: the bag's "
                         "estimator model.memory, else return_point)")
    ap.add_argument("--namespace", default=None,
                    help="graph namespace (default: the recorder's)")
    ap.add_argument("--quiet", action="store_true", help="no per-iteration log")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from sma_plant.identify import insitu
    from sma_plant.model import DEFAULT_MEMORY, NOISE_CUTOFF_HZ, NOISE_VARIANCE, check_memory

    try:
        names = insitu.parse_unknowns(args.unknowns)
    except ValueError as exc:
        raise SystemExit(f"--unknowns: {exc}") from None
    try:
        data = read_samples(args.bag, args.namespace)
        est = data.estimator
        base, base_from = _base(args.base, est)
        dt = float(est.get("sample_time", base.t_s))
        sigma_prior = (_pair(args.sigma_prior, "--sigma-prior") if args.sigma_prior else
                       (float(est.get("sigma0", SIGMA0)), SIGMA_STD))
        h_prior = (_pair(args.h_prior, "--h-prior") if args.h_prior else
                   (float(est.get("h0", H0)), H_STD))
        noise_variance = float(est.get("noise_variance", NOISE_VARIANCE))
        cutoff = float(est.get("noise_cutoff_hz", NOISE_CUTOFF_HZ))
        memory = check_memory(args.memory or est.get("model.memory", DEFAULT_MEMORY))
        win = insitu.window_data(data.ticks, data.voltage_applied, data.strain,
                                 args.window, dt, commands=data.commands,
                                 fill_gaps=args.fill_gaps, min_window=args.min_window,
                                 rest=args.rest)
    except (BagError, insitu.CalibrationDataError) as exc:
        print(f"calibrate: refused: {exc}", file=sys.stderr)
        return 2
    if cutoff <= 0.0:  # the estimator's "white noise" setting
        cutoff = 1e9
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    print(f"calibrate: {data.path} {data.topic}: ticks {win.first_tick}.."
          f"{win.first_tick + win.samples - 1} ({win.samples * dt:g} s), "
          f"{len(names)} unknowns, base {base_from}"
          + (f", {sum(g[1] for g in win.filled)} tick(s) filled" if win.filled else ""),
          flush=True)
    fit = insitu.calibrate(win.voltages, win.strain, base, sigma_prior, h_prior, names,
                           strategy=args.strategy, max_iter=args.max_iter, dt=dt, log=log,
                           noise_variance=noise_variance, cutoff_hz=cutoff, memory=memory)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fit.params.to_yaml(out)
    # the run's load and convection and the ambient: ekf_node takes them as parameters of
    # its own (sigma0, h0, t_inf; its ambient is t_inf, not model.T_inf)
    node = {"sigma0": round(fit.sigma, 4), "h0": round(fit.h, 4),
            "t_inf": round(fit.params.T_inf, 4)}
    record = {"ekf_node_parameters": node, "bag": str(data.path), "topic": data.topic,
              "first_tick": win.first_tick,
              "samples": win.samples, "window_s": win.samples * dt, "dt": dt,
              "gaps_filled": [list(g) for g in win.filled], "base": base_from,
              "sigma_prior": list(sigma_prior), "h_prior": list(h_prior),
              "noise_variance": noise_variance, "noise_cutoff_hz": cutoff,
              "memory": memory,
              "fit": fit.to_dict(), "params_file": str(out)}
    json_path = out.with_name(out.name + ".json")
    json_path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    print(f"calibrate: sigma {fit.sigma:.2f} +- {fit.std.get('sigma', math.nan):.2f} MPa, "
          f"h {fit.h:.3f} +- {fit.std.get('h', math.nan):.3f} W/(m^2 K), cost {fit.cost:.6g} "
          f"(chi^2 {fit.chi2:.6g}, {fit.samples} samples), {fit.iterations} iterations, "
          f"{fit.replays} replays, {fit.seconds:.0f} s")
    for n, z in zip(fit.names, fit.z):
        if n not in ("sigma", "h"):
            print(f"  {n:>9s}: z {z:+.3f} +- {fit.z_std[n]:.3f}")
    print(f"calibrate: wrote {out} and {json_path}; the estimator on this wire: ros2 run "
          f"sma_ekf ekf_node --ros-args --params-file {out} "
          + " ".join(f"-p {k}:={v:g}" for k, v in node.items()))
    return 0


__all__ = ["BagError", "BagSamples", "build_parser", "main", "read_samples"]
