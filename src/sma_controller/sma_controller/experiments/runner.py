"""Offline experiment runner: the test protocols of MODEL.md section 10 without ROS.

    python -m sma_controller.experiment <protocol> [options] --out DIR
    python -m sma_controller.experiment --list
    python -m sma_controller.experiment <protocol> --help

It composes the science cores (sma_plant.model, sma_ekf.filter, sma_controller.*) in plain
Python, writes ``DIR/metrics.json`` (pretty JSON: protocol, inputs, model parameter set,
package versions, seeds, the protocol's metrics, the figure files) and the protocol's PNG
plots (matplotlib, Agg backend) into DIR.

Protocol registry
-----------------
:data:`PROTOCOLS` maps a protocol name to the module that implements it; the module is
imported only when that protocol runs, so a missing or broken module does not break the
others. A module implements protocol ``name`` with either

* ``add_arguments_<name>(parser)`` and ``run_<name>(args) -> dict``, or
* ``add_arguments(parser)`` and ``run(args) -> dict`` (one protocol per module).

``add_arguments`` is optional. The runner adds the common options before calling it and
fills ``args`` with: ``protocol`` (str), ``out`` (pathlib.Path, created), ``seed`` (int),
``params`` (the ``--params`` text), ``parameters`` (a ``sma_plant.model.Parameters``),
``plots`` (bool), ``memory`` (the ``--memory`` rule of MODEL.md 6, every protocol passes
it to its plant and estimator). ``run`` returns a JSON-able dict of metrics (numpy
scalars, tuples and non-finite floats are converted: NaN/inf become null). A ``seeds``
entry in it, if any, is moved to the top level of metrics.json; otherwise the seeds are
``{"seed": args.seed}``.
The protocol writes its PNGs into ``args.out`` when ``args.plots`` is true; use
:func:`pyplot` to get matplotlib with the Agg backend.

A protocol with several cases runs them with :func:`sma_controller.experiments.batch.run_cases` and
adds ``--jobs N`` / ``--dask ADDRESS`` with
:func:`sma_controller.experiments.batch.add_batch_arguments`;
it lists the cases that failed in a ``failed_cases`` entry of its metrics (error records:
name, arguments, traceback), and the runner then exits with status 1 after writing
metrics.json.

Units: MODEL.md section 1 (strain as a fraction in metrics; plots may label percent).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

#: protocol name -> implementing module (imported lazily)
PROTOCOLS: dict[str, str] = {
    "p1": "sma_controller.experiments.protocols_plant",
    "p2": "sma_controller.experiments.protocols_plant",
    "p3": "sma_controller.experiments.protocols_ekf",
    "p4": "sma_controller.experiments.protocols_ekf",
    "p5": "sma_controller.experiments.protocols_ekf",
    "p6": "sma_controller.experiments.protocols_control",
    "memory": "sma_controller.experiments.protocols_memory",
    "robustness": "sma_controller.experiments.protocols_robustness",
    "control-bench": "sma_controller.experiments.protocols_control_bench",
    "bound": "sma_controller.experiments.protocols_bound",
}

#: one-line descriptions shown by --list (MODEL.md section 10)
DESCRIPTIONS: dict[str, str] = {
    "p1": "model cycle: 0.8 V step for 100 s, then cooling; full austenite and back",
    "p2": "coating effect: naked vs coated wire heated to A_F(sigma) + 4 degC, h = 20, 5",
    "p3": "open-loop estimator: 1 V pulse train after 60 s, h = 5, 15, 35",
    "p4": "closed-loop estimator: fixed PID on random steps in 1..3 % strain",
    "p5": "estimator with wrong initial values of h and sigma; delay study",
    "p6": "controllers: variable vs fixed PID",
    "memory": "dither table and minor-loop closure of both memory rules (MODEL.md 6)",
    "robustness": "estimator on wires that are not the nominal one: grid, Monte Carlo",
    "control-bench": "controllers against the physical limits (bang-bang time, ideal "
                     "energy) over loads, h, references, seeds, wires",
    "bound": "the estimator's yardstick: Cramer-Rao bound of sigma, h, T1 on the "
             "robustness run given the wire's spreads",
}


class ProtocolUnavailable(RuntimeError):
    """The module of a registered protocol cannot be imported or lacks ``run``."""


def resolve(name: str) -> tuple[Any, Any]:
    """(add_arguments or None, run) of protocol ``name``; imports its module now."""
    if name not in PROTOCOLS:
        raise KeyError(name)
    modname = PROTOCOLS[name]
    try:
        mod = importlib.import_module(modname)
    except ImportError as exc:
        raise ProtocolUnavailable(f"protocol {name}: cannot import {modname}: {exc}") from exc
    run = getattr(mod, f"run_{name}", None) or getattr(mod, "run", None)
    if run is None:
        raise ProtocolUnavailable(f"protocol {name}: {modname} has no run_{name}() or run()")
    add = getattr(mod, f"add_arguments_{name}", None) or getattr(mod, "add_arguments", None)
    return add, run


def available(name: str) -> tuple[bool, str]:
    """Whether protocol ``name`` can run here, and why not."""
    try:
        resolve(name)
    except ProtocolUnavailable as exc:
        return False, str(exc)
    return True, ""


def pyplot():
    """matplotlib.pyplot with the non-interactive Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def load_parameters(spec: str):
    """``thesis`` / ``dsc`` (named sets) or the path of a YAML parameter file."""
    from sma_plant.model import Parameters

    if spec.lower() in ("thesis", "table4", "dsc", "table1"):
        return Parameters.named(spec)
    return Parameters.from_yaml(spec)


def package_versions() -> dict[str, str]:
    """Versions of the workspace packages (installed metadata, else package.xml)."""
    import re
    from importlib import metadata

    out = {}
    for pkg in ("sma_controller", "sma_plant", "sma_ekf"):
        version = None
        try:
            version = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            try:
                mod = importlib.import_module(pkg)
                xml = Path(mod.__file__).resolve().parents[1] / "package.xml"
                m = re.search(r"<version>\s*([^<\s]+)\s*</version>", xml.read_text())
                version = m.group(1) if m else None
            except (ImportError, OSError, TypeError, AttributeError):
                version = None
        out[pkg] = version or "unknown"
    out["python"] = platform.python_version()
    return out


def jsonable(value: Any) -> Any:
    """Plain JSON types: numpy scalars/arrays, tuples, Paths, sets; NaN/inf -> None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set, frozenset)):
        seq = sorted(value) if isinstance(value, (set, frozenset)) else value
        return [jsonable(v) for v in seq]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if hasattr(value, "tolist") and not isinstance(value, (int, float)):  # numpy
        return jsonable(value.tolist())
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value) if math.isfinite(value) else None
    try:
        f = float(value)
    except (TypeError, ValueError):
        return str(value)
    return f if math.isfinite(f) else None


def _common_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("common options")
    g.add_argument("--out", required=True, type=Path, help="output directory (created)")
    g.add_argument("--seed", type=int, default=1, help="random seed (noise, references)")
    g.add_argument("--params", default="thesis",
                   help="model parameter set: thesis (Table 4), dsc (Table 1) or a YAML file")
    g.add_argument("--no-plots", action="store_true", help="write metrics.json only")
    from sma_plant.model import DEFAULT_MEMORY, MEMORY_RULES

    g.add_argument("--memory", choices=MEMORY_RULES, default=DEFAULT_MEMORY,
                   help="transformation memory of plant and estimator (MODEL.md 6): "
                        "return_point (default), zone_entry (the thesis rule) or "
                        "return_point_crossing (laws entered across their window's start "
                        "anchored at it)")


def _list_protocols() -> str:
    lines = ["protocols:"]
    for name in PROTOCOLS:
        ok, why = available(name)
        lines.append(f"  {name:4s} {DESCRIPTIONS.get(name, '')}"
                     + ("" if ok else "  [not available here]"))
    return "\n".join(lines)


def run_protocol(name: str, argv: list[str]) -> dict[str, Any]:
    """Parse ``argv`` for protocol ``name``, run it, write DIR/metrics.json; return it."""
    add, run = resolve(name)
    parser = argparse.ArgumentParser(
        prog=f"python -m sma_controller.experiment {name}",
        description=DESCRIPTIONS.get(name) or (run.__doc__ or "").strip().split("\n")[0])
    _common_arguments(parser)
    if add is not None:
        add(parser)
    args = parser.parse_args(argv)
    args.protocol = name
    args.plots = not args.no_plots
    args.parameters = load_parameters(args.params)
    args.out = Path(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    inputs = {k: v for k, v in vars(args).items() if k not in ("parameters", "no_plots")}

    t0 = time.perf_counter()
    metrics = dict(run(args) or {})
    wall = time.perf_counter() - t0
    seeds = metrics.pop("seeds", None) or {"seed": args.seed}
    doc = {
        "protocol": name,
        "description": DESCRIPTIONS.get(name, ""),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": ["python", "-m", "sma_controller.experiment", name, *argv],
        "inputs": inputs,
        "model_parameters": {"set": args.params, "values": args.parameters.to_dict()},
        "memory": args.memory,
        "versions": package_versions(),
        "seeds": seeds,
        "wall_time_s": wall,
        "metrics": metrics,
        "figures": sorted(p.name for p in args.out.glob("*.png")),
    }
    doc = jsonable(doc)
    (args.out / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return doc


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = ("usage: python -m sma_controller.experiment <protocol> [options] --out DIR\n"
             "       python -m sma_controller.experiment --list")
    if not argv or argv[0] in ("-h", "--help"):
        print(usage + "\n\n" + _list_protocols())
        return 0 if argv else 2
    if argv[0] == "--list":
        print(_list_protocols())
        return 0
    name = argv[0]
    if name not in PROTOCOLS:
        print(f"unknown protocol {name!r}\n{usage}\n\n{_list_protocols()}", file=sys.stderr)
        return 2
    try:
        doc = run_protocol(name, argv[1:])
    except ProtocolUnavailable as exc:
        print(str(exc), file=sys.stderr)
        return 2
    out = Path(doc["inputs"]["out"])
    print(f"{name}: wrote {out / 'metrics.json'}"
          + (f" and {len(doc['figures'])} figure(s)" if doc["figures"] else ""))
    failed = (doc.get("metrics") or {}).get("failed_cases") or []
    if failed:
        names = ", ".join(str(f.get("name")) for f in failed)
        print(f"{name}: {len(failed)} case(s) failed: {names} (error records with their "
              f"arguments in metrics.json, failed_cases)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
