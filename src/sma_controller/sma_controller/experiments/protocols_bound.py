"""The estimator's yardstick (issue 14): a linearised Bayesian Cramer-Rao bound of what any
estimator can know of sigma, h and T1 on the robustness run, given the wire's parameter
spreads (no rclpy).

    python -m sma_controller.experiment bound --out DIR [--duration S] [--step-fraction F]
        [--seed S] [--draws N] [--jobs N]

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

**The ideal filter** (:func:`ideal_filter`, metrics.json ``ideal_filter``, the second
table of summary.md): the benchmark's statistics of the best filter the run allows. The
bound is a covariance; the targets are statistics of a filter's error over the run
after the transient (the mean of the sigma error, the mean, std and maximum of the h
error, the maximum of the T1 error), and a filter's estimate at time t can use the data
up to t only: at 140 s the bound on sigma is 4.5 MPa, at 600 s 1 MPa. In the
linearised problem (the strain y = S theta + coloured noise, S the sensitivities above,
whitened; the prior of the unknowns N(start, diag(prior std^2)) in their normalised
coordinates), the Bayesian filter's estimate after the data up to t is the posterior
mean m_t = (I + J_t)^-1 (m_0 + S_t^T y_t / var(w)), J_t the information of the data
up to t, so its error is

    e_t = m_t - theta = (I + J_t)^-1 (n_t - d),     n_t ~ N(0, J_t) cumulative,

d = theta - m_0 the truth's offset from the prior mean. The noise n_t is the sum of
independent block increments N(0, dJ_b) (blocks of :data:`IDEAL_BLOCK` ticks; the
posterior is taken at each block's end, for every tick of that block: at most 0.5 s of
data ahead of a real filter, optimistic). Drawn ``draws`` times (seed ``seed``) the
statistics of e_t give, per case, the share of noise draws on which this filter meets
each target (and, the draws being common to the nominal and grid cases as the
benchmark's one noise seed is, the share on which every one of them meets every target).
``mc_with_known``: the Monte Carlo with one spread known to the filter (what measuring
or identifying it is worth). Cases: the nominal wire (d: the P5 start 190 MPa / h 10
against the true 200 / 15, spreads 0), each row of the robustness grid (d of that spread
at the grid's step, its 2 sigma), and the Monte Carlo (every spread drawn per draw as
the benchmark's wires are, normal truncated at 2 sigma); and, for the nominal wire and
the Monte Carlo, the in-situ calibration's schedules (:data:`CALIBRATION_SCHEDULES`) as
this filter's estimate at each window's end held until the next (``nominal_cal140``: one
fit on [0, 140 s] kept to 600 s; a fit that uses the data as well as the bound allows
and then keeps its wire, as ``--estimator strain_calibrated`` does). T1's error is the
sensitivity of T1 times e_t (the plant's T1 is a function of theta given the voltages;
no process noise). It is the linearisation at the nominal wire (the grid's 2-sigma rows
are far from it for the hysteresis) and a Gaussian prior where the Monte Carlo draws
truncated ones, so a yardstick, not a theorem; the noise cases of the grid are not in it
(the filter there would know the noise model). If this filter misses a target on a share
of the draws, so does, to that approximation, every filter that does not know the wire
better than its spreads.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from sma_plant.identify.insitu import replay
from sma_plant.identify.spreads import SPREADS, moved
from sma_plant.model import DEFAULT_MEMORY, NOISE_CUTOFF_HZ, NOISE_VARIANCE, Parameters, whiten

from sma_controller.experiments import batch
from sma_controller.experiments.loop import applied_voltages
from sma_controller.experiments.protocols_ekf import P0_WRONG, run_case
from sma_controller.experiments.protocols_robustness import (
    GRID,
    NOMINAL_RUN,
    TARGETS,
    case_spec,
    with_excursion,
)

#: prior standard deviations of the two estimated unknowns: the P5 initial ones
PRIOR_STD = {"sigma": math.sqrt(P0_WRONG[0]), "h": math.sqrt(P0_WRONG[1])}
#: central-difference step, as a fraction of each prior standard deviation
STEP_FRACTION = 0.05
#: the ideal filter's time resolution [ticks]: its posterior at each block's end
IDEAL_BLOCK = 100
#: the ideal filter's noise draws per case (the Monte Carlo: wires and noise together)
IDEAL_DRAWS = 1000
#: the in-situ calibration's schedules (``robustness --calibration-window``) as the ideal
#: filter frozen at each window's end [s]: name -> windows
CALIBRATION_SCHEDULES = {"cal140": (140.0,), "cal140_280": (140.0, 280.0)}


def unknowns() -> list[str]:
    """The unknowns, in order: sigma, h, then every spread of SPREADS."""
    return ["sigma", "h", *SPREADS]


def prior_std(name: str) -> float:
    """The prior standard deviation of unknown ``name`` (its unit; "rel" spreads as a
    fraction)."""
    return PRIOR_STD[name] if name in PRIOR_STD else float(SPREADS[name][2])


def nominal_run(run: dict[str, Any] | None = None, seed: int = 1,
                base: Parameters | None = None,
                memory: str = DEFAULT_MEMORY) -> dict[str, np.ndarray]:
    """The traces of the closed-loop run ``run`` (default :data:`NOMINAL_RUN`) on the
    wire ``base`` (thesis Table 4) with the strain-only estimator, plant and estimator
    on the memory rule ``memory``."""
    r = dict(NOMINAL_RUN, **(run or {}))
    return run_case(case_spec("bound", r, seed), base or Parameters.thesis(), {},
                    memory=memory)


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
        out.append(replay(np.asarray(case["voltages"]), p, sigma, h,
                          memory=case.get("memory", DEFAULT_MEMORY)))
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


def block_information(s_strain: np.ndarray, block: int = IDEAL_BLOCK,
                      dt: float = 0.005, noise_variance: float = NOISE_VARIANCE,
                      cutoff_hz: float = NOISE_CUTOFF_HZ) -> np.ndarray:
    """The Fisher information of each block of ``block`` ticks (blocks x unknowns x
    unknowns; the last block may be shorter): the increments whose sum is
    :func:`information`, the whitening applied to the whole run first (it is causal)."""
    w = whiten(s_strain, cutoff_hz, dt)
    return np.stack([w[i:i + block].T @ w[i:i + block] / noise_variance
                     for i in range(0, len(w), block)])


def sample_noise(dJ: np.ndarray, draws: int, rng: np.random.Generator) -> np.ndarray:
    """``draws`` samples of each block's information-space noise n_b ~ N(0, dJ_b)
    (blocks x unknowns x draws), independent between blocks (white whitened noise)."""
    out = np.empty((dJ.shape[0], dJ.shape[1], int(draws)))
    for b, m in enumerate(dJ):
        lam, vec = np.linalg.eigh(0.5 * (m + m.T))
        out[b] = (vec * np.sqrt(np.clip(lam, 0.0, None))) @ rng.standard_normal(
            (m.shape[0], int(draws)))
    return out


def ideal_filter_errors(dJ: np.ndarray, dn: np.ndarray, blocks: np.ndarray):
    """The ideal filter's errors (module docstring) at the end of each block of
    ``blocks``: yields (block, A_b, A_b n_b), A_b = (I + J_b)^-1, J_b and n_b the
    information and the noise summed over blocks 0..b; the error for a truth offset d
    is A_b n_b - A_b d (in units of the prior standard deviations)."""
    p = dJ.shape[1]
    J = np.zeros((p, p))
    n = np.zeros(dn.shape[1:])
    want = set(int(b) for b in blocks)
    for b in range(dJ.shape[0]):
        J += dJ[b]
        n += dn[b]
        if b in want:
            A = np.linalg.inv(np.eye(p) + J)
            yield b, A, A @ n


class _Stats:
    """Running statistics of one case's errors over the window, per draw: the sums the
    benchmark's statistics need (sigma mean; h mean, std, max |.|; T1 max |.|)."""

    def __init__(self, draws: int) -> None:
        self.n = 0
        self.sigma = np.zeros(draws)
        self.h = np.zeros(draws)
        self.h2 = np.zeros(draws)
        self.h_max = np.zeros(draws)
        self.t1_max = np.zeros(draws)

    def add(self, e: np.ndarray, t1: np.ndarray, ticks: int) -> None:
        """Errors ``e`` (unknowns x draws, normalised) held over ``ticks`` ticks whose T1
        errors are ``t1`` (ticks x draws, K)."""
        sig = e[0] * PRIOR_STD["sigma"]
        h = e[1] * PRIOR_STD["h"]
        self.n += ticks
        self.sigma += ticks * sig
        self.h += ticks * h
        self.h2 += ticks * h * h
        self.h_max = np.maximum(self.h_max, np.abs(h))
        self.t1_max = np.maximum(self.t1_max, np.max(np.abs(t1), axis=0))

    def statistics(self) -> dict[str, np.ndarray]:
        """Per draw: |sigma mean| [MPa], |h mean|, h std, h max |.| [W/(m^2 K)], T1 max
        |.| [K] (the keys of the robustness benchmark's TARGETS)."""
        h_mean = self.h / self.n
        return {"sigma_mean_abs": np.abs(self.sigma / self.n),
                "h_std": np.sqrt(np.maximum(self.h2 / self.n - h_mean ** 2, 0.0)),
                "h_mean_abs": np.abs(h_mean), "h_max_abs": self.h_max,
                "T1_max_abs": self.t1_max}

    def met(self) -> dict[str, np.ndarray]:
        """Per draw and target: met; ``all``: every one."""
        ok = {k: v <= TARGETS[k] for k, v in self.statistics().items()}
        ok["all"] = np.logical_and.reduce(list(ok.values()))
        return ok

    def result(self) -> dict[str, Any]:
        def q(x: np.ndarray) -> dict[str, float]:
            return {"median": float(np.median(x)), "p90": float(np.quantile(x, 0.9))}

        return {"share_met": {k: float(np.mean(v)) for k, v in self.met().items()},
                **{k: q(v) for k, v in self.statistics().items()}}


def truth_offsets(names: list[str], run: dict[str, Any],
                  grid: bool = True) -> dict[str, np.ndarray]:
    """The truth's offsets d from the ideal filter's prior mean (normalised units) for
    the nominal wire and (``grid``) each grid row (module docstring): sigma and h from
    the run's start (sigma0f, h0f) to its truth, a grid row's spread at the grid's
    step."""
    d0 = np.zeros(len(names))
    d0[names.index("sigma")] = (run["sigma"] - run["sigma0f"]) / PRIOR_STD["sigma"]
    d0[names.index("h")] = (run["h"] - run["h0f"]) / PRIOR_STD["h"]
    out = {"nominal": d0}
    for g, (_params, kind, step) in GRID.items() if grid else ():
        if SPREADS[g][1] != kind:
            raise ValueError(f"grid {g}: kind {kind} but its spread's is {SPREADS[g][1]}")
        for sign in (1, -1):
            d = d0.copy()
            d[names.index(g)] = sign * step / SPREADS[g][2]
            out[f"{g}{'+' if sign > 0 else '-'}"] = d
    return out


def ideal_filter(s_strain: np.ndarray, s_t1: np.ndarray, t: np.ndarray,
                 names: list[str], run: dict[str, Any], draws: int = IDEAL_DRAWS,
                 seed: int = 1, block: int = IDEAL_BLOCK, dt: float = 0.005,
                 grid: bool = True) -> dict[str, Any]:
    """The ideal filter's statistics on the benchmark's cases (module docstring), from
    the strain and T1 sensitivities (ticks x unknowns, per unit of prior std) of the run
    ``run`` at times ``t`` [s]: per case the share of the ``draws`` on which it meets
    each target of the robustness benchmark, and the median and 90 % quantile of each
    statistic. ``names``: the unknowns of the columns (a spread left out is known to
    the filter: its wire value is the truth's); ``grid`` False: the nominal wire and the
    Monte Carlo only."""
    if draws < 1 or block < 1:
        raise ValueError(f"ideal filter: draws and block >= 1, got {draws}, {block}")
    rng = np.random.default_rng(seed)
    dJ = block_information(s_strain, block, dt)
    dn = sample_noise(dJ, draws, rng)
    offsets = truth_offsets(names, run, grid)
    # the Monte Carlo wires: every spread normal, truncated at 2 sigma (draw_wire's rule)
    D = np.repeat(offsets["nominal"][:, None], draws, axis=1)
    for j, n in enumerate(names):
        if n in SPREADS:
            z = rng.standard_normal(draws)
            while np.any(np.abs(z) > 2.0):
                bad = np.abs(z) > 2.0
                z[bad] = rng.standard_normal(int(bad.sum()))
            D[j] = z
    starts = np.arange(0, len(t), block)
    ends = np.minimum(starts + block, len(t))
    in_window = np.nonzero(t[ends - 1] >= run["transient"] - 1e-9)[0]
    stats = {k: _Stats(draws) for k in [*offsets, "mc"]}
    # the calibration schedules: the estimate fitted at each window's end, then frozen
    shift = float(run.get("excursion", 0.0))  # the windows move with the excursion
    schedules = {k: tuple(x + shift for x in w) for k, w in CALIBRATION_SCHEDULES.items()
                 if grid and w[0] + shift <= run["transient"] + 1e-9}
    frozen: dict[str, tuple[float, np.ndarray, np.ndarray]] = {}
    for k in schedules:
        stats[f"nominal_{k}"] = _Stats(draws)
        stats[f"mc_{k}"] = _Stats(draws)
    for b, A, noise in ideal_filter_errors(dJ, dn, in_window):
        sl = slice(max(starts[b], int(np.searchsorted(t, run["transient"] - 1e-9))),
                   ends[b])
        G = s_t1[sl]
        ticks = sl.stop - sl.start
        t1_noise = G @ noise
        for k, d in offsets.items():
            bias = A @ d
            stats[k].add(noise - bias[:, None], t1_noise - (G @ bias)[:, None], ticks)
        e_mc = noise - A @ D
        stats["mc"].add(e_mc, G @ e_mc, ticks)
        for k, windows in schedules.items():
            due = [w for w in windows if w <= t[ends[b] - 1] + 1e-9][-1]
            if k not in frozen or frozen[k][0] != due:
                frozen[k] = (due, A, noise)
            _w, Af, nf = frozen[k]
            for case, d in (("nominal", offsets["nominal"][:, None]), ("mc", D)):
                e = nf - Af @ d
                stats[f"{case}_{k}"].add(e, G @ e, ticks)
    # the noise draws are common to the nominal and grid cases (the benchmark runs them
    # on one noise seed): the share of draws on which every one of them meets every target
    every = np.logical_and.reduce([stats[k].met()["all"] for k in offsets])
    return {"draws": int(draws), "seed": int(seed), "block_s": block * dt,
            "cases": {k: v.result() for k, v in stats.items()},
            "share_every_grid_case_met": float(np.mean(every))}


def information_bound(duration: float | None = None, frac: float = STEP_FRACTION,
                      seed: int = 1, jobs: int | None = 1,
                      dask: str | None = None, draws: int = IDEAL_DRAWS,
                      memory: str = DEFAULT_MEMORY,
                      excursion: float = 0.0) -> dict[str, Any]:
    """The bounds of the module docstring on the nominal run (``duration`` [s], default
    600; statistics after min(140 s, half the run)), and the ideal filter's statistics
    (``draws`` noise draws per case; 0: not computed); ``memory``: the model's memory
    rule (MODEL.md 6), of the run and of its replays; ``excursion`` [s]: the robustness
    benchmark's ``--excursion`` (a full heating at V_SAT inserted after the rest; the
    reference, the run, the transient and the calibration schedules move by it)."""
    if not 0.0 < frac <= 1.0:
        raise ValueError(f"step fraction: in (0, 1], got {frac}")
    run = dict(NOMINAL_RUN)
    if duration is not None:
        run["duration"] = float(duration)
        run["transient"] = min(NOMINAL_RUN["transient"], 0.5 * float(duration))
    run = with_excursion(run, excursion)
    t, v = applied_voltages(nominal_run(run, seed, memory=memory))
    names = unknowns()
    cases = [{"name": n, "frac": frac, "voltages": v.tolist(), "run": run, "memory": memory}
             for n in names]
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
    ideal = None
    if draws:
        ideal = ideal_filter(s_y, s_t1, np.asarray(t), names, run, draws, seed)
        # what a measurement of one spread is worth: the Monte Carlo with it known
        ideal["mc_with_known"] = {}
        for n in spreads:
            cols = [j for j, k in enumerate(names) if k != n]
            r = ideal_filter(s_y[:, cols], s_t1[:, cols], np.asarray(t),
                             [names[j] for j in cols], run, draws, seed, grid=False)
            ideal["mc_with_known"][n] = r["cases"]["mc"]["share_met"]
    return {"run": run, "seed": seed, "step_fraction": frac, "memory": memory,
            "unknowns": names,
            "prior_std": {n: prior_std(n) for n in names}, "bounds": bounds,
            "sensitivity_per_prior_std": sens, "ideal_filter": ideal}


def summary_markdown(res: dict[str, Any]) -> str:
    """The bounds as a table (one row per set of unknowns)."""
    lines = [f"Bounds on the robustness run ({res['run']['duration']:g} s, step fraction "
             f"{res['step_fraction']:g}): standard deviations no estimator can beat",
             "", "| unknowns | sigma std [MPa] | h std [W/(m^2 K)] | T1 max [K] | "
             "T1 median [K] |", "|---|---|---|---|---|"]
    for k, b in res["bounds"].items():
        lines.append(f"| {k} | {b['sigma_std']:.4f} | {b['h_std']:.4f} | "
                     f"{b['T1_max']:.4f} | {b['T1_median']:.4f} |")
    ideal = res.get("ideal_filter")
    if ideal:
        lines += ["", f"The ideal filter (every spread unknown, {ideal['draws']} noise draws "
                  f"per case, seed {ideal['seed']}): share of draws meeting each target "
                  "after the transient; medians of its statistics", "",
                  "| case | sigma mean | h std | h mean | h max | T1 max | all | "
                  "median \\|sigma mean\\| [MPa] | median h max | median T1 max [K] |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for k, c in ideal["cases"].items():
            sm = c["share_met"]
            lines.append(
                f"| {k} | {sm['sigma_mean_abs']:.3f} | {sm['h_std']:.3f} | "
                f"{sm['h_mean_abs']:.3f} | {sm['h_max_abs']:.3f} | {sm['T1_max_abs']:.3f} | "
                f"**{sm['all']:.3f}** | {c['sigma_mean_abs']['median']:.2f} | "
                f"{c['h_max_abs']['median']:.3f} | {c['T1_max_abs']['median']:.2f} |")
        lines += ["", "Every target on the nominal wire and every grid row at once (one noise "
                  f"draw for all, as one seed of the benchmark): "
                  f"{ideal['share_every_grid_case_met']:.3f} of the draws"]
        known = ideal.get("mc_with_known") or {}
        if known:
            lines += ["", "The Monte Carlo with one spread known to the ideal filter (measured "
                      "or identified exactly): share of the wires meeting each target", "",
                      "| known | sigma mean | T1 max | every h target | all |",
                      "|---|---|---|---|---|"]
            for n, sm in known.items():
                h = min(sm["h_std"], sm["h_mean_abs"], sm["h_max_abs"])
                lines.append(f"| {n} | {sm['sigma_mean_abs']:.3f} | {sm['T1_max_abs']:.3f} | "
                             f"{h:.3f} | **{sm['all']:.3f}** |")
    return "\n".join(lines) + "\n"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("bound options")
    g.add_argument("--duration", type=float, default=None,
                   help="run length [s] (default 600, the robustness run's)")
    g.add_argument("--step-fraction", type=float, default=STEP_FRACTION,
                   help="central-difference step as a fraction of each prior std "
                        f"(default {STEP_FRACTION})")
    g.add_argument("--draws", type=int, default=IDEAL_DRAWS,
                   help="the ideal filter's noise draws per case (0: not computed; "
                        f"default {IDEAL_DRAWS})")
    g.add_argument("--excursion", type=float, default=0.0, metavar="S",
                   help="the robustness run's full heating at V_SAT for S [s] after the "
                        "rest (default 0: none)")
    batch.add_batch_arguments(parser)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """The protocol (module docstring); returns the metrics for metrics.json."""
    if args.draws < 0:
        raise ValueError(f"--draws: >= 0, got {args.draws}")
    res = information_bound(args.duration, args.step_fraction, args.seed,
                            getattr(args, "jobs", 1), getattr(args, "dask", None),
                            args.draws, getattr(args, "memory", DEFAULT_MEMORY),
                            float(getattr(args, "excursion", 0.0) or 0.0))
    text = summary_markdown(res)
    Path(args.out, "summary.md").write_text(text, encoding="utf-8")
    print(text, flush=True)
    return res


__all__ = ["PRIOR_STD", "STEP_FRACTION", "applied_voltages", "bound", "information",
           "information_bound", "nominal_run", "prior_std", "replay", "run", "sensitivity",
           "unknowns"]
