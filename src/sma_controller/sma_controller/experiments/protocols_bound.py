"""The estimator's yardstick (issue 14): a linearised Bayesian Cramer-Rao bound of what any
estimator can know of sigma, h and T1 on the robustness run, given the wire's parameter
spreads (no rclpy).

    python -m sma_controller.experiment bound --out DIR [--duration S] [--step-fraction F]
        [--seed S] [--jobs N]

The controllers have the physical limits (bang-bang time, the ideal policy's energy) as
their yardstick; this is the estimator's. The run is the robustness benchmark's nominal
P5-like run (:data:`~sma_controller.experiments.protocols_robustness.NOMINAL_RUN`: fixed
PID, square 1..3 %, 120 s at 0 V, plant sigma 200 MPa, h 15). Its applied voltages are
recorded and replayed open loop on noise-free copies of the plant whose parameters are
moved one at a time (central differences of +- ``step_fraction`` of each prior standard
deviation), which gives the sensitivity of the strain (and of T1) to each unknown along
the run. The unknowns theta are sigma and h (prior standard deviations the P5 initial
ones, 20 MPa and 15 W/(m^2 K)) and every spread of
:data:`~sma_plant.identify.spreads.SPREADS` (its 1-sigma, its source there). The
measurement noise is MODEL.md 7's: white N(0, 5e-8) through the first-order 10 Hz
low-pass y_k = (1 - a) y_{k-1} + a w_k, which the bound whitens
exactly (:func:`sma_plant.model.whiten`). The replay is the in-situ calibration's
(:func:`sma_plant.identify.insitu.replay`). With S the whitened sensitivities per unit
of prior standard deviation, the Bayesian information is J = S^T S / var(w) + I and the
bound on the error covariance of any estimator of theta is J^-1 (Van Trees, with the
Fisher information taken at the nominal wire: linearised, so a bound for errors small
enough that the sensitivities hold; the hysteresis makes the strain only piecewise
smooth, hence two step fractions in the README). The T1 bound along the run is
g_k^T J^-1 g_k, g_k the sensitivity of T1 at tick k.

Reported (metrics.json ``bounds``, summary.md): the standard deviation bound of sigma
[MPa] and h [W/(m^2 K)], and the maximum and median over the statistics window (after
the 140 s transient) of the T1 bound [K], for: every spread unknown ("all"); the wire
known ("known_wire", sigma and h only); each spread alone with sigma and h ("only_X");
every spread but one ("all_but_X"). Adding an unknown never lowers a bound (tested).
Compare with the estimator's figures of the robustness benchmark (issue 14's targets:
|sigma mean error| <= 2 MPa, h error std <= 0.5 and max <= 3, T1 error max <= 1.5 K):
a bound above a target means no estimator meets it on this run; a bound below it means
the data hold the information and the estimator leaves it unused.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from sma_plant.identify.insitu import replay
from sma_plant.identify.spreads import SPREADS, moved
from sma_plant.model import NOISE_CUTOFF_HZ, NOISE_VARIANCE, Parameters, whiten

from sma_controller.experiments import batch
from sma_controller.experiments.loop import applied_voltages
from sma_controller.experiments.protocols_ekf import P0_WRONG, run_case
from sma_controller.experiments.protocols_robustness import NOMINAL_RUN, case_spec

#: prior standard deviations of the two estimated unknowns: the P5 initial ones
PRIOR_STD = {"sigma": math.sqrt(P0_WRONG[0]), "h": math.sqrt(P0_WRONG[1])}
#: central-difference step, as a fraction of each prior standard deviation
STEP_FRACTION = 0.05


def unknowns() -> list[str]:
    """The unknowns, in order: sigma, h, then every spread of SPREADS."""
    return ["sigma", "h", *SPREADS]


def prior_std(name: str) -> float:
    """The prior standard deviation of unknown ``name`` (its unit; "rel" spreads as a
    fraction)."""
    return PRIOR_STD[name] if name in PRIOR_STD else float(SPREADS[name][2])


def nominal_run(run: dict[str, Any] | None = None, seed: int = 1,
                base: Parameters | None = None) -> dict[str, np.ndarray]:
    """The traces of the closed-loop run ``run`` (default :data:`NOMINAL_RUN`) on the
    wire ``base`` (thesis Table 4) with the strain-only estimator."""
    r = dict(NOMINAL_RUN, **(run or {}))
    return run_case(case_spec("bound", r, seed), base or Parameters.thesis(), {})


def _moved_run(name: str, sign: int, frac: float, base: Parameters,
               run: dict[str, Any]) -> tuple[Parameters, float, float]:
    sigma, h = float(run["sigma"]), float(run["h"])
    d = sign * frac * prior_std(name)
    if name == "sigma":
        return base, sigma + d, h
    if name == "h":
        return base, sigma, h + d
    keys, kind, _sd, _src = SPREADS[name]
    return Parameters.from_dict(moved(base, keys, kind, d), base), sigma, h


def sensitivity(case: dict[str, Any]) -> dict[str, Any]:
    """One unknown's central difference (a case dict: ``name``, ``frac``, ``voltages``,
    ``run``): the strain and T1 sensitivities per unit of its prior standard deviation."""
    base = Parameters.thesis()
    out = []
    for sign in (1, -1):
        p, sigma, h = _moved_run(case["name"], sign, case["frac"], base, case["run"])
        out.append(replay(np.asarray(case["voltages"]), p, sigma, h))
    scale = 2.0 * case["frac"]
    return {"name": case["name"], "strain": (out[0][0] - out[1][0]) / scale,
            "T1": (out[0][1] - out[1][1]) / scale}


def information(s_strain: np.ndarray, dt: float = 0.005,
                noise_variance: float = NOISE_VARIANCE,
                cutoff_hz: float = NOISE_CUTOFF_HZ) -> np.ndarray:
    """The Fisher information S^T S / var(w) of the strain sensitivities ``s_strain``
    (ticks x unknowns, per unit of prior std) under MODEL.md 7's coloured noise, whitened
    exactly (module docstring)."""
    w = whiten(s_strain, cutoff_hz, dt)
    return w.T @ w / noise_variance


def bound(J: np.ndarray, s_t1: np.ndarray, names: list[str], keep: list[str],
          window: np.ndarray) -> dict[str, float]:
    """The bounds with the unknowns ``keep`` (the others known exactly): sigma and h
    standard deviations in their units, T1 maximum and median over ``window`` [K]."""
    idx = [names.index(k) for k in keep]
    C = np.linalg.inv(J[np.ix_(idx, idx)] + np.eye(len(idx)))
    g = s_t1[:, idx][window]
    t1 = np.sqrt(np.maximum(np.einsum("ki,ij,kj->k", g, C, g), 0.0))
    i_s, i_h = keep.index("sigma"), keep.index("h")
    return {"sigma_std": math.sqrt(C[i_s, i_s]) * PRIOR_STD["sigma"],
            "h_std": math.sqrt(C[i_h, i_h]) * PRIOR_STD["h"],
            "T1_max": float(t1.max()) if t1.size else math.nan,
            "T1_median": float(np.median(t1)) if t1.size else math.nan}


def information_bound(duration: float | None = None, frac: float = STEP_FRACTION,
                      seed: int = 1, jobs: int | None = 1,
                      dask: str | None = None) -> dict[str, Any]:
    """The bounds of the module docstring on the nominal run (``duration`` [s], default
    600; statistics after min(140 s, half the run))."""
    if not 0.0 < frac <= 1.0:
        raise ValueError(f"step fraction: in (0, 1], got {frac}")
    run = dict(NOMINAL_RUN)
    if duration is not None:
        run["duration"] = float(duration)
        run["transient"] = min(NOMINAL_RUN["transient"], 0.5 * float(duration))
    t, v = applied_voltages(nominal_run(run, seed))
    names = unknowns()
    cases = [{"name": n, "frac": frac, "voltages": v.tolist(), "run": run} for n in names]
    done = batch.run_cases(sensitivity, cases, jobs=jobs, dask=dask, label="bound")
    failed = batch.failures(done)
    if failed:
        raise RuntimeError(f"bound: {len(failed)} sensitivity run(s) failed: {failed}")
    by = {d["name"]: d for d in done}
    s_y = np.column_stack([np.asarray(by[n]["strain"]) for n in names])
    s_t1 = np.column_stack([np.asarray(by[n]["T1"]) for n in names])
    J = information(s_y)
    window = t >= run["transient"] - 1e-9
    spreads = list(SPREADS)
    bounds = {"all": bound(J, s_t1, names, names, window),
              "known_wire": bound(J, s_t1, names, ["sigma", "h"], window)}
    for n in spreads:
        bounds["only_" + n] = bound(J, s_t1, names, ["sigma", "h", n], window)
        bounds["all_but_" + n] = bound(J, s_t1, names, [k for k in names if k != n], window)
    sens = {n: {"strain_max_abs": float(np.max(np.abs(s_y[:, j]))),
                "T1_max_abs": float(np.max(np.abs(s_t1[:, j])))}
            for j, n in enumerate(names)}
    return {"run": run, "seed": seed, "step_fraction": frac, "unknowns": names,
            "prior_std": {n: prior_std(n) for n in names}, "bounds": bounds,
            "sensitivity_per_prior_std": sens}


def summary_markdown(res: dict[str, Any]) -> str:
    """The bounds as a table (one row per set of unknowns)."""
    lines = [f"Bounds on the robustness run ({res['run']['duration']:g} s, step fraction "
             f"{res['step_fraction']:g}): standard deviations no estimator can beat",
             "", "| unknowns | sigma std [MPa] | h std [W/(m^2 K)] | T1 max [K] | "
             "T1 median [K] |", "|---|---|---|---|---|"]
    for k, b in res["bounds"].items():
        lines.append(f"| {k} | {b['sigma_std']:.4f} | {b['h_std']:.4f} | "
                     f"{b['T1_max']:.4f} | {b['T1_median']:.4f} |")
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("bound options")
    g.add_argument("--duration", type=float, default=None,
                   help="run length [s] (default 600, the robustness run's)")
    g.add_argument("--step-fraction", type=float, default=STEP_FRACTION,
                   help="central-difference step as a fraction of each prior std "
                        f"(default {STEP_FRACTION})")
    batch.add_batch_arguments(parser)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The protocol (module docstring); returns the metrics for metrics.json."""
    res = information_bound(args.duration, args.step_fraction, args.seed,
                            getattr(args, "jobs", 1), getattr(args, "dask", None))
    text = summary_markdown(res)
    Path(args.out, "summary.md").write_text(text, encoding="utf-8")
    print(text, flush=True)
    return res


__all__ = ["PRIOR_STD", "STEP_FRACTION", "applied_voltages", "bound", "information",
           "information_bound", "nominal_run", "prior_std", "replay", "run", "sensitivity",
           "unknowns"]
