"""Robustness benchmark of the estimator on a wire that is not the nominal one (issue 14;
no rclpy).

    python -m sma_controller.experiment robustness --out DIR [--cases LIST]
        [--wires N] [--seed S] [--estimator strain,fused,...] [--duration S]
        [--plant-params FILE] [--excursion S]

The plant's wire differs from the estimator's (the estimator always keeps its own
parameters, ``--params``, thesis Table 4 by default). Every case is the P5-like run of the
issue: fixed PID on a square reference 1..3 % (period 120 s, 40 s high), 120 s of
parameter conditioning at 0 V, plant sigma 200 MPa, h 15, estimator started at
sigma0f 190 MPa, h0f 10 with the P5 initial variances, 600 s, statistics after 140 s.
``--excursion S`` inserts S seconds at V_SAT, open loop, after the rest (one full heating
into austenite before the reference starts, README "A full heating pins sigma"): the
reference then starts at 120 + S s, the run lasts 600 + S s, the statistics start at
140 + S s and the calibration's default window is [0, 140 + S s].

**Grid** (``--cases grid``, one parameter at a time, both signs, :data:`GRID`): A_S and A_F
+-1.5 degC together, M_S and M_F +-1.5 degC together, C_A and C_M +-5 %, eps_L +-3 %,
D_A +-5 %, c2 +-10 % (silicone heat capacity), L_h +-10 %, rho_A +-5 %, rho_M +-5 %,
k_Si +-10 %, T_inf +-3 degC (the plant's ambient; the estimator assumes 25 degC), and the
measurement noise (:data:`NOISE_CASES`): white instead of the assumed 10 Hz low-pass,
5 Hz and 20 Hz cut-off, 4x the variance; plus the nominal wire.

**Monte Carlo** (``--wires N``, default 20 when ``mc`` is among the cases): every
parameter of :data:`SPREADS` drawn at once, normal with the standard deviation given
there, truncated at 2 standard deviations, so that the grid's one-parameter offsets are
the 2-sigma corners of the Monte Carlo. Wire i of seed S draws from
``numpy.random.default_rng([S, i])`` and its strain noise uses seed 1000 S + i.

**Estimators** (``--estimator``, comma separated, each case runs with each):
:data:`ESTIMATORS` (``strain``: today's, strain only; the others need the self-sensing
and adaptation of issue 14 in ``sma_ekf.filter``).

**Outputs** in DIR: ``metrics.json`` (through the experiment runner; ``cases``: per case
its name, group, parameter, sign, the plant overrides, the estimator, the P5 statistics of
:func:`sma_controller.experiments.protocols_ekf.case_metrics` (``sigma_err``, ``h_err``, ``T1_err``
{mean, std, max_abs}, the NIS statistics, per channel when the estimator has two) and the
verdict on the issue's targets (:func:`targets`)); ``summary.md`` (one table row per case
and estimator, Monte Carlo pass rates); ``tornado_<quantity>.png`` per estimated quantity
and estimator (the grid's errors, both signs, per parameter).

Structure: :func:`grid_cases` and :func:`monte_carlo_cases` build JSON-able case dicts;
:func:`run_one` runs one of them and returns its JSON-able entry; the loop over cases is
one line (so that a parallel batch runner can take its place).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
from sma_plant.identify.spreads import SPREADS, moved as _moved
from sma_plant.model import DEFAULT_MEMORY, NOISE_CUTOFF_HZ, NOISE_VARIANCE, Parameters

from sma_controller.experiments import batch
from sma_controller.experiments.protocols_ekf import (
    P0_WRONG,
    P5_TRANSIENT,
    CaseSpec,
    add_plant_params_argument,
    case_metrics,
    load_plant_overrides,
    nis_statistics,
    run_case,
)

#: the run of every case (the issue's table): plant load / h, estimator initial values
NOMINAL_RUN = {"sigma": 200.0, "h": 15.0, "sigma0f": 190.0, "h0f": 10.0, "delay": 120.0,
               "duration": 600.0, "transient": P5_TRANSIENT, "excursion": 0.0}

#: one-parameter grid: name -> (parameters moved together, "abs" [their unit] or "rel"
#: [fraction], step). Each runs with +step and -step.
GRID: dict[str, tuple[tuple[str, ...], str, float]] = {
    "A_S_A_F": (("A_S", "A_F"), "abs", 1.5),
    "M_S_M_F": (("M_S", "M_F"), "abs", 1.5),
    "C_A_C_M": (("C_A", "C_M"), "rel", 0.05),
    "eps_L": (("eps_L",), "rel", 0.03),
    "D_A": (("D_A",), "rel", 0.05),
    "c2": (("c2",), "rel", 0.10),
    "L_h": (("L_h",), "rel", 0.10),
    "rho_A": (("rho_A",), "rel", 0.05),
    "rho_M": (("rho_M",), "rel", 0.05),
    "k_Si": (("k_si",), "rel", 0.10),
    "T_inf": (("T_inf",), "abs", 3.0),
}

#: measurement-noise cases: the plant's strain noise (MODEL.md 7 assumes N(0, 5e-8)
#: through a 10 Hz first-order low-pass; the estimator keeps that model). White noise is a
#: cut-off so high that the low-pass passes every sample unchanged (alpha = 1).
NOISE_CASES: dict[str, dict[str, float]] = {
    "noise_white": {"noise_cutoff_hz": 1e9, "noise_variance": NOISE_VARIANCE},
    "noise_5Hz": {"noise_cutoff_hz": 5.0, "noise_variance": NOISE_VARIANCE},
    "noise_20Hz": {"noise_cutoff_hz": 20.0, "noise_variance": NOISE_VARIANCE},
    "noise_var4x": {"noise_cutoff_hz": NOISE_CUTOFF_HZ, "noise_variance": 4.0 * NOISE_VARIANCE},
}

#: the issue's targets (after the transient)
TARGETS = {"sigma_mean_abs": 2.0, "h_std": 0.5, "h_mean_abs": 1.0, "h_max_abs": 3.0,
           "T1_max_abs": 1.5}
#: Monte Carlo: share of wires that must meet every target
MC_PASS_SHARE = 0.9

#: estimator variants: name -> keyword arguments of sma_ekf.filter.StateEstimator, and
#: whether the case publishes the self-sensing resistance
ESTIMATORS: dict[str, dict[str, Any]] = {
    # today's estimator, strain only
    "strain": {"adaptive": False, "kwargs": {}, "resistance": False},
    # strain + self-sensing resistance, no parameter correction
    "fused": {"adaptive": True, "kwargs": {"adapt": ()}, "resistance": True},
    # strain only, eps_L correction in the state
    "strain_eps": {"adaptive": True, "kwargs": {"adapt": ("eps_L",),
                                                "use_resistance": False},
                   "resistance": False},
    # strain + resistance, eps_L correction (experimental: see the README)
    "adaptive": {"adaptive": True, "kwargs": {"adapt": ("eps_L",)}, "resistance": True},
    # strain + resistance, the common transformation-temperature offset dT
    "adaptive_dT": {"adaptive": True, "kwargs": {"adapt": ("dT",)}, "resistance": True},
    # strain only, the common transformation-temperature offset dT
    "strain_dT": {"adaptive": True, "kwargs": {"adapt": ("dT",), "use_resistance": False},
                  "resistance": False},
    # strain only, separate offsets of the austenite (A_S, A_F) and martensite (M_S, M_F)
    # transformation temperatures, each learnt only while its law moves a fraction
    "strain_dTAM": {"adaptive": True, "kwargs": {"adapt": ("dT_A", "dT_M"),
                                                 "use_resistance": False},
                    "resistance": False},
    # strain + resistance, dT_A and dT_M
    "adaptive_dTAM": {"adaptive": True, "kwargs": {"adapt": ("dT_A", "dT_M")},
                      "resistance": True},
    # strain only, the ambient-temperature offset (the estimator's t_inf is not measured)
    "strain_Tinf": {"adaptive": True, "kwargs": {"adapt": ("T_inf",), "use_resistance": False},
                    "resistance": False},
    # strain only, dT and the ambient offset
    "strain_dT_Tinf": {"adaptive": True, "kwargs": {"adapt": ("dT", "T_inf"),
                                                    "use_resistance": False},
                       "resistance": False},
    # strain only, dT_A, dT_M and the ambient offset
    "strain_dTAM_Tinf": {"adaptive": True, "kwargs": {"adapt": ("dT_A", "dT_M", "T_inf"),
                                                      "use_resistance": False},
                         "resistance": False},
    # strain only, dT_A, dT_M and the coating's heat capacity scale
    "strain_dTAM_c2": {"adaptive": True, "kwargs": {"adapt": ("dT_A", "dT_M", "c2"),
                                                    "use_resistance": False},
                       "resistance": False},
    # strain only, dT_A, dT_M and the Joule heat's scale
    "strain_dTAM_P": {"adaptive": True, "kwargs": {"adapt": ("dT_A", "dT_M", "P_in"),
                                                   "use_resistance": False},
                      "resistance": False},
    # strain only, dT_A, dT_M, the heat capacity and the Joule heat's scales
    "strain_dTAM_c2_P": {"adaptive": True,
                         "kwargs": {"adapt": ("dT_A", "dT_M", "c2", "P_in"),
                                    "use_resistance": False},
                         "resistance": False},
    # strain + resistance, eps_L and dT
    "adaptive_eps_dT": {"adaptive": True, "kwargs": {"adapt": ("eps_L", "dT")},
                        "resistance": True},
    # strain + resistance, eps_L and a common resistivity correction
    "adaptive_rho": {"adaptive": True, "kwargs": {"adapt": ("eps_L", "rho")},
                     "resistance": True},
    # the in-situ calibration (sma_plant.identify.insitu) on the first CALIBRATION_WINDOW
    # seconds of the run made with the strain-only filter, then the strain-only filter
    # on the calibrated wire, started at the fitted sigma and h (run_calibrated)
    "strain_calibrated": {"adaptive": False, "kwargs": {}, "resistance": False,
                          "calibrate": True},
}

#: the calibration's window [s] from the start of the run (statistics after it; or a
#: schedule of re-calibrations, run_calibrated), its strategy
#: (sma_plant.identify.insitu.STRATEGIES), unknowns ("all": sigma, h and every spread)
#: and iteration cap
CALIBRATION = {"window": 140.0, "strategy": "plain", "unknowns": "all", "max_iter": 15}

_PLANT_NOISE_KEYS = ("noise_cutoff_hz", "noise_variance")


# --------------------------------------------------------------------------------------
# Cases


def _case(name: str, group: str, overrides: dict[str, float], seed: int,
          estimator: str, param: str | None = None, sign: int = 0,
          plant_noise: dict[str, float] | None = None, run: dict | None = None,
          base_plant: dict[str, float] | None = None) -> dict[str, Any]:
    c: dict[str, Any] = {"name": name, "group": group, "param": param, "sign": sign,
                         "overrides": dict(overrides), "seed": int(seed),
                         "estimator": estimator, "plant_noise": dict(plant_noise or {}),
                         "base_plant": dict(base_plant or {})}
    c.update(run or NOMINAL_RUN)
    return c


def grid_cases(seed: int = 1, estimator: str = "strain", names: list[str] | None = None,
               run: dict | None = None, base: Parameters | None = None,
               base_plant: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """The nominal case, the one-parameter grid (both signs) and the noise cases (or those
    of ``names``: case names like ``eps_L-``, grid names like ``eps_L``, ``nominal``,
    ``noise_white``). ``base``: the estimator's parameters (offsets are relative to
    them, or to ``base_plant`` overrides when given, a ``--plant-params`` wire)."""
    b = base or Parameters.thesis()
    if base_plant:
        b = Parameters.from_dict(base_plant, b)
    out = []
    want = set(names) if names else None

    def keep(case_name: str, group_name: str) -> bool:
        return want is None or case_name in want or group_name in want

    if keep("nominal", "nominal"):
        out.append(_case("nominal", "nominal", {}, seed, estimator, run=run,
                         base_plant=base_plant))
    for g, (params, kind, step) in GRID.items():
        for sign in (+1, -1):
            nm = f"{g}{'+' if sign > 0 else '-'}"
            if keep(nm, g):
                out.append(_case(nm, "grid", _moved(b, params, kind, sign * step), seed,
                                 estimator, g, sign, run=run, base_plant=base_plant))
    for nm, noise in NOISE_CASES.items():
        if keep(nm, "noise"):
            out.append(_case(nm, "noise", {}, seed, estimator, nm, 0, noise, run=run,
                             base_plant=base_plant))
    return out


def draw_wire(rng: np.random.Generator, base: Parameters) -> dict[str, float]:
    """One Monte Carlo wire: overrides of ``base`` from :data:`SPREADS` (module docstring)."""
    out: dict[str, float] = {}
    for params, kind, std, _src in SPREADS.values():
        z = float(rng.standard_normal())
        while abs(z) > 2.0:
            z = float(rng.standard_normal())
        out.update(_moved(base, params, kind, z * std))
    return out


def monte_carlo_cases(wires: int = 20, seed: int = 1, estimator: str = "strain",
                      run: dict | None = None, base: Parameters | None = None,
                      base_plant: dict[str, float] | None = None) -> list[dict[str, Any]]:
    """``wires`` Monte Carlo wires of seed ``seed`` (module docstring)."""
    b = base or Parameters.thesis()
    if base_plant:
        b = Parameters.from_dict(base_plant, b)
    out = []
    for i in range(int(wires)):
        rng = np.random.default_rng([int(seed), i])
        out.append(_case(f"mc{seed}_{i:03d}", "mc", draw_wire(rng, b), 1000 * int(seed) + i,
                         estimator, run=run, base_plant=base_plant))
    return out


# --------------------------------------------------------------------------------------
# One case


def targets(m: dict[str, Any]) -> dict[str, bool]:
    """The issue's targets on one case's metrics (:data:`TARGETS`); ``all``: every one."""
    v = {"sigma_mean_abs": abs(m["sigma_err"]["mean"]) <= TARGETS["sigma_mean_abs"],
         "h_std": m["h_err"]["std"] <= TARGETS["h_std"],
         "h_mean_abs": abs(m["h_err"]["mean"]) <= TARGETS["h_mean_abs"],
         "h_max_abs": m["h_err"]["max_abs"] <= TARGETS["h_max_abs"],
         "T1_max_abs": m["T1_err"]["max_abs"] <= TARGETS["T1_max_abs"]}
    v = {k: bool(x) for k, x in v.items()}  # NaN compares False: a missing figure fails
    v["all"] = all(v.values())
    return v


def case_spec(name: str, run: dict[str, Any], seed: int) -> CaseSpec:
    """The P5-like run of the module docstring as a CaseSpec: ``run`` holds the
    :data:`NOMINAL_RUN` keys (a case dict does), the estimator starts with the P5
    initial variances."""
    return CaseSpec(name, "robustness", "square", run["sigma"], run["h"], run["sigma0f"],
                    run["h0f"], run["delay"], run["duration"], run["transient"], seed, None,
                    P0_WRONG[0], P0_WRONG[1], excursion=float(run.get("excursion", 0.0)))


def calibration_windows(value: Any) -> list[float]:
    """The calibration schedule [s]: a number or a comma-separated increasing list."""
    parts = value if isinstance(value, (list, tuple)) else str(value).split(",")
    w = [float(x) for x in parts if str(x).strip()]
    if not w or any(x <= 0.0 for x in w) or any(b <= a for a, b in zip(w, w[1:])):
        raise ValueError(f"calibration windows: positive and increasing, got {value!r}")
    return w


def run_calibrated(case: dict[str, Any], est_params: Parameters,
                   plant_params: Parameters, ekw: dict[str, Any],
                   plant_kwargs: dict[str, Any]) -> tuple[dict, float, dict[str, Any]]:
    """The ``strain_calibrated`` variant: (traces, statistics start [s], the calibration's
    record). The run with the strain-only filter on ``est_params`` is the recorded data
    (the fixed PID acts on the measured strain, so the applied voltages do not depend on
    the estimator). At each time W_i of the schedule ``window`` (e.g. 140 or
    140,280,420 [s]) the in-situ calibration is fitted to the data [0, W_i] (applied
    voltage, measured strain; priors: sigma and h the filter's initial values and
    variances, the spreads of SPREADS about ``est_params``; each with ``strategy``, the
    ``plain`` one from W_2 on warm-started at the previous fit), and the strain-only
    filter is run on the calibrated wire from t = 0 over the same data, started at the
    fitted sigma and h with the P5 initial variances (checked: ``same_data``, the
    voltage traces equal). The reported trace on [W_i, W_i+1) is that of calibration
    i: at every time the filter's wire comes from past data only. Statistics after
    max(transient, W_1); each fit's record has its own segment's statistics."""
    from sma_plant.identify import insitu
    from sma_plant.identify.spreads import offsets

    from sma_controller.experiments.loop import applied_voltages

    opts = dict(CALIBRATION, **(case.get("calibration") or {}))
    spec = case_spec(case["name"], case, case["seed"])
    memory = case.get("memory", DEFAULT_MEMORY)
    a0 = run_case(spec, est_params, dict(ekw), plant_params=plant_params,
                  plant_kwargs=plant_kwargs, memory=memory)
    t, v = applied_voltages(a0)
    windows = calibration_windows(opts["window"])
    names = insitu.parse_unknowns(opts["unknowns"])
    truth = offsets(est_params, plant_params)
    out = {k: np.array(x, copy=True) for k, x in a0.items()}
    fits, z0, same = [], None, True
    for window in windows:
        n = int(round(window / est_params.t_s))
        fit = insitu.calibrate(v[:n], a0["true_strain_measured"][:n], est_params,
                               (spec.sigma0f, math.sqrt(spec.p0_sigma)),
                               (spec.h0f, math.sqrt(spec.p0_h)), names,
                               strategy=str(opts["strategy"]),
                               max_iter=int(opts["max_iter"]), dt=est_params.t_s, z0=z0,
                               memory=memory)
        z0 = fit.z
        run2 = dict(case, sigma0f=fit.sigma, h0f=fit.h)
        a = run_case(case_spec(case["name"], run2, case["seed"]), fit.params, dict(ekw),
                     plant_params=plant_params, plant_kwargs=plant_kwargs, memory=memory)
        same = same and bool(np.array_equal(a0["voltage"], a["voltage"]))
        use = t >= window - 1e-9
        for k in out:
            out[k][use] = np.asarray(a[k])[use]
        rec = fit.to_dict()
        rec["window_s"] = window
        fits.append(rec)
        print(f"  {case['name']} calibration on [0, {window:g} s] ({rec['strategy']}): "
              f"sigma {fit.sigma:.2f} h {fit.h:.3f} cost {fit.cost:.6g} (n {fit.samples}) "
              f"{fit.iterations} iterations, {fit.replays} replays, {fit.seconds:.0f} s",
              flush=True)
    start = max(spec.transient, windows[0])
    ends = [*windows[1:], math.inf]
    for rec, w0, w1 in zip(fits, windows, ends):  # each calibration's own segment
        seg = (t >= max(start, w0) - 1e-9) & (t < w1 - 1e-9)
        rec["segment_s"] = [max(start, w0), min(w1, float(t[-1]) + est_params.t_s)]
        for q in ("sigma", "h", "T1"):
            e = (out["est_" + q] - out["true_" + q])[seg]
            rec["segment_" + q + "_err"] = ({"mean": float(np.mean(e)), "std": float(np.std(e)),
                                             "max_abs": float(np.max(np.abs(e)))}
                                            if e.size else None)
    before = case_metrics(a0, start)
    print(f"  {case['name']} [strain, the data run, thesis wire]: sigma err mean "
          f"{before['sigma_err']['mean']:+.3f} | h err mean {before['h_err']['mean']:+.3f} "
          f"std {before['h_err']['std']:.3f} max {before['h_err']['max_abs']:.3f} | T1 max "
          f"{before['T1_err']['max_abs']:.3f}", flush=True)
    record = {"windows_s": windows, "fits": fits, "same_data": same,
              "z_true": {k: truth[k] for k in names if k in truth},
              "sigma_true": float(case["sigma"]), "h_true": float(case["h"]),
              "before": {k: before[k] for k in ("sigma_err", "h_err", "T1_err")}}
    return out, start, record


def run_one(case: dict[str, Any]) -> dict[str, Any]:
    """Run one case dict of :func:`grid_cases` / :func:`monte_carlo_cases` and return its
    JSON-able entry (module docstring). The estimator uses the thesis parameters; the
    plant those with ``base_plant`` and ``overrides`` applied (``strain_calibrated``:
    the calibrated parameters, :func:`run_calibrated`)."""
    from sma_plant.model.self_sensing import ResistanceSensor

    est_params = Parameters.thesis()
    plant_params = Parameters.from_dict(case.get("base_plant") or {}, est_params)
    plant_params = Parameters.from_dict(case["overrides"], plant_params)
    variant = ESTIMATORS[case["estimator"]]
    spec = case_spec(case["name"], case, case["seed"])
    sensor = (ResistanceSensor(seed=10_000 + case["seed"]) if variant["resistance"]
              else None)
    ekw = dict(variant["kwargs"])
    ekw.update(case.get("estimator_kwargs") or {})
    if variant["adaptive"]:
        from sma_ekf.filter.adaptive import AdaptiveEstimator

        ekw["estimator_class"] = AdaptiveEstimator
    plant_kwargs = {k: case["plant_noise"][k] for k in _PLANT_NOISE_KEYS
                    if k in case["plant_noise"]}
    calibration = None
    start = spec.transient
    if variant.get("calibrate"):
        a, start, calibration = run_calibrated(case, est_params, plant_params, ekw,
                                               plant_kwargs)
    else:
        a = run_case(spec, est_params, ekw, plant_params=plant_params,
                     plant_kwargs=plant_kwargs, resistance_sensor=sensor,
                     memory=case.get("memory", DEFAULT_MEMORY))
    m = case_metrics(a, start)
    entry = {k: case[k] for k in ("name", "group", "param", "sign", "estimator", "seed",
                                  "overrides", "plant_noise")}
    entry["statistics_from_s"] = start
    entry["memory"] = case.get("memory", DEFAULT_MEMORY)
    if case.get("estimator_kwargs"):
        entry["estimator_kwargs"] = dict(case["estimator_kwargs"])
    entry["run"] = {k: case[k] for k in NOMINAL_RUN}
    entry.update(m)
    if calibration is not None:
        entry["calibration"] = calibration
    after = a["t"] >= start - 1e-9
    channels = {}
    for ch in ("strain", "resistance"):
        col = a.get("est_nis_" + ch)
        if col is not None and np.isfinite(col).any():
            channels[ch] = nis_statistics(col[after])
    if channels:
        entry["nis_channels"] = channels
    for col, corr in a.items():  # the corrections the trace recorder keeps
        if col.startswith("est_") and col.endswith("_correction") and np.isfinite(corr).any():
            entry[col[4:] + "_final"] = float(corr[-1])
    entry["targets"] = targets(m)
    print(f"  {case['name']} [{case['estimator']}]: sigma err mean "
          f"{m['sigma_err']['mean']:+.3f} | h err mean {m['h_err']['mean']:+.3f} std "
          f"{m['h_err']['std']:.3f} max {m['h_err']['max_abs']:.3f} | T1 max "
          f"{m['T1_err']['max_abs']:.3f} | {'ok' if entry['targets']['all'] else 'FAIL'}",
          flush=True)
    return entry


# --------------------------------------------------------------------------------------
# Summary and plots

_TORNADO = {
    "sigma_mean": (("sigma_err", "mean"), "sigma error mean [MPa]", TARGETS["sigma_mean_abs"],
                   True),
    "h_mean": (("h_err", "mean"), "h error mean [W/(m^2 K)]", TARGETS["h_mean_abs"], True),
    "h_std": (("h_err", "std"), "h error std [W/(m^2 K)]", TARGETS["h_std"], False),
    "h_max": (("h_err", "max_abs"), "h error max |.| [W/(m^2 K)]", TARGETS["h_max_abs"],
              False),
    "T1_max": (("T1_err", "max_abs"), "T1 error max |.| [K]", TARGETS["T1_max_abs"], False),
}


def _fmt(x: float, nd: int = 2) -> str:
    return "nan" if x is None or not math.isfinite(x) else f"{x:+.{nd}f}"


def summary(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Per estimator: grid cases failing a target, Monte Carlo pass share."""
    out: dict[str, Any] = {}
    for est in sorted({r["estimator"] for r in results}):
        rs = [r for r in results if r["estimator"] == est]
        grid = [r for r in rs if r["group"] in ("nominal", "grid", "noise")]
        mc = [r for r in rs if r["group"] == "mc"]
        s: dict[str, Any] = {"grid_cases": len(grid),
                             "grid_failing": [r["name"] for r in grid
                                              if not r["targets"]["all"]]}
        if mc:
            share = float(np.mean([r["targets"]["all"] for r in mc]))
            s["mc_wires"] = len(mc)
            s["mc_pass_share"] = share
            s["mc_target_met"] = share >= MC_PASS_SHARE
            s["mc_pass_share_per_target"] = {
                k: float(np.mean([r["targets"][k] for r in mc])) for k in TARGETS}
        out[est] = s
    return out


def summary_markdown(results: list[dict[str, Any]], summ: dict[str, Any]) -> str:
    lines = ["# Robustness benchmark (issue 14)", "",
             "Targets after the transient: |sigma mean| <= 2 MPa, h std <= 0.5, |h mean| "
             "<= 1.0, h max <= 3, T1 max <= 1.5 K.", "",
             "| case | estimator | sigma err mean [MPa] | h err mean / std / max | T1 err "
             "max [K] | NIS in 95 % (strain / R) | targets |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        ch = r.get("nis_channels", {})
        nis = " / ".join(f"{ch[c]['inside_95']:.3f}" for c in ("strain", "resistance")
                         if c in ch) or f"{r['nis_after_transient']['inside_95']:.3f}"
        fails = [k for k, v in r["targets"].items() if k != "all" and not v]
        lines.append(
            f"| {r['name']} | {r['estimator']} | {_fmt(r['sigma_err']['mean'])} | "
            f"{_fmt(r['h_err']['mean'])} / {r['h_err']['std']:.2f} / "
            f"{r['h_err']['max_abs']:.2f} | {r['T1_err']['max_abs']:.2f} | {nis} | "
            f"{'ok' if not fails else 'FAIL ' + ', '.join(fails)} |")
    lines.append("")
    for est, s in summ.items():
        lines.append(f"- {est}: grid cases failing a target: {len(s['grid_failing'])} of "
                     f"{s['grid_cases']} ({', '.join(s['grid_failing']) or 'none'})")
        if "mc_wires" in s:
            lines.append(f"- {est}: Monte Carlo {s['mc_wires']} wires, all targets met by "
                         f"{100 * s['mc_pass_share']:.0f} % (target >= "
                         f"{100 * MC_PASS_SHARE:.0f} %); per target: "
                         + ", ".join(f"{k} {100 * v:.0f} %"
                                     for k, v in s["mc_pass_share_per_target"].items()))
    return "\n".join(lines) + "\n"


def tornado_plots(results: list[dict[str, Any]], out: Path) -> list[str]:
    """One horizontal bar chart per quantity of :data:`_TORNADO` and estimator: the grid's
    value at +step (right bar colour) and -step per parameter, the nominal as a line."""
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    files = []
    for est in sorted({r["estimator"] for r in results}):
        rs = [r for r in results if r["estimator"] == est]
        nominal = next((r for r in rs if r["name"] == "nominal"), None)
        rows = [g for g in list(GRID) + list(NOISE_CASES)
                if any(r["param"] == g for r in rs)]
        if not rows:
            continue
        for key, ((q, stat), label, target, signed) in _TORNADO.items():
            fig, ax = plt.subplots(figsize=(8, 0.45 * len(rows) + 1.5))
            for i, g in enumerate(rows):
                for r in rs:
                    if r["param"] != g:
                        continue
                    v = r[q][stat]
                    colour = {1: "tab:red", -1: "tab:blue", 0: "tab:gray"}[r["sign"]]
                    ax.barh(i, v, color=colour, alpha=0.7, height=0.6)
            if nominal is not None:
                ax.axvline(nominal[q][stat], color="k", lw=0.8, label="nominal wire")
            ax.axvline(target, color="g", ls="--", lw=0.8, label="target")
            if signed:
                ax.axvline(-target, color="g", ls="--", lw=0.8)
            ax.set_yticks(range(len(rows)), rows)
            ax.set_xlabel(label + "  (red: +step, blue: -step, grey: noise case)")
            ax.set_title(f"robustness, estimator '{est}': {label}")
            ax.grid(True, axis="x", alpha=0.3)
            ax.legend(loc="lower right", fontsize=8)
            fig.tight_layout()
            f = out / f"tornado_{key}_{est}.png"
            fig.savefig(f, dpi=90)
            plt.close(fig)
            files.append(f.name)
    return files


# --------------------------------------------------------------------------------------
# Command line (sma_controller.experiments.runner)


def add_arguments_robustness(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("robustness options")
    g.add_argument("--cases", default="grid",
                   help="comma-separated: grid (nominal + one-parameter grid + noise), mc "
                        "(Monte Carlo), nominal, a grid name (eps_L, A_S_A_F, ...), a case "
                        "name (eps_L-, noise_white, ...); default grid")
    g.add_argument("--wires", type=int, default=None,
                   help="Monte Carlo wires (default 20 when mc is in --cases; > 0 adds mc)")
    g.add_argument("--estimator", default="strain",
                   help="comma-separated estimator variants: " + ", ".join(ESTIMATORS))
    g.add_argument("--duration", type=float, default=None,
                   help="run length [s] (default 600; the transient stays 140 s, capped "
                        "at half the run)")
    g.add_argument("--estimator-kwargs", default=None, metavar="JSON",
                   help="a JSON object of estimator keyword arguments merged into every "
                        "variant's (e.g. '{\"underweighting\": 0}'), recorded per case")
    g.add_argument("--excursion", type=float, default=0.0, metavar="S",
                   help="a full heating at V_SAT for S [s] inserted after the 120 s rest, "
                        "open loop, before the reference starts (the reference, the run "
                        "and the transient move by S; default 0: none)")
    g.add_argument("--calibration-window", default=None,
                   help="strain_calibrated: the calibration's window from the start [s], "
                        "or an increasing comma-separated schedule of re-calibrations "
                        "(statistics after the first; default "
                        f"{CALIBRATION['window']:g} + the excursion)")
    g.add_argument("--calibration-strategy", default=CALIBRATION["strategy"],
                   help="strain_calibrated: plain, staged or multistart (default "
                        f"{CALIBRATION['strategy']})")
    g.add_argument("--calibration-unknowns", default=CALIBRATION["unknowns"],
                   help="strain_calibrated: comma-separated unknowns (sigma, h, names of "
                        "SPREADS) or all (default)")
    add_plant_params_argument(g)
    batch.add_batch_arguments(parser)


def with_excursion(run: dict[str, Any], seconds: float) -> dict[str, Any]:
    """``run`` (the :data:`NOMINAL_RUN` keys) with the excursion of ``--excursion``
    (module docstring): ``seconds`` [s] at V_SAT inserted after the rest, so that the
    reference's delay, the run and the transient move by it; ValueError outside
    [0, 120 s]. The robustness cases and the bound (``bound --excursion``) both use it."""
    e = float(seconds)
    if not math.isfinite(e) or not 0.0 <= e <= 120.0:
        raise ValueError(f"--excursion: between 0 and 120 s, got {e!r}")
    if e == 0.0:
        return dict(run)
    return dict(run, excursion=e, delay=run["delay"] + e, duration=run["duration"] + e,
                transient=run["transient"] + e)


def build_cases(args: argparse.Namespace) -> list[dict[str, Any]]:
    """The case dicts of the command line (see :func:`add_arguments_robustness`)."""
    sel = [s.strip() for s in str(args.cases).split(",") if s.strip()]
    ests = [s.strip() for s in str(args.estimator).split(",") if s.strip()]
    unknown = [e for e in ests if e not in ESTIMATORS]
    if unknown:
        raise ValueError(f"--estimator: unknown {unknown}; known: {list(ESTIMATORS)}")
    run = dict(NOMINAL_RUN)
    if args.duration is not None:
        run["duration"] = float(args.duration)
        run["transient"] = min(P5_TRANSIENT, 0.5 * float(args.duration))
    excursion = float(getattr(args, "excursion", 0.0) or 0.0)
    run = with_excursion(run, excursion)
    base = getattr(args, "parameters", None) or Parameters.thesis()
    base_plant: dict[str, float] = {}
    if getattr(args, "plant_params", None):
        pp = load_plant_overrides(args.plant_params, base)
        base_plant = {k: v for k, v in pp.to_dict().items() if v != base.to_dict()[k]}
    wires = args.wires
    if wires is None:
        wires = 20 if "mc" in sel else 0
    names = [s for s in sel if s not in ("grid", "mc")]
    cases: list[dict[str, Any]] = []
    for est in ests:
        if "grid" in sel:
            cases += grid_cases(args.seed, est, None, run, base, base_plant)
        elif names:
            cases += grid_cases(args.seed, est, names, run, base, base_plant)
        if wires > 0:
            cases += monte_carlo_cases(wires, args.seed, est, run, base, base_plant)
    if not cases:
        raise ValueError(f"--cases {args.cases!r}: no case selected")
    memory = getattr(args, "memory", DEFAULT_MEMORY)
    for c in cases:  # the plant's and the estimator's rule (and the calibration's model)
        c["memory"] = memory
    extra = parse_estimator_kwargs(getattr(args, "estimator_kwargs", None))
    if extra:
        for c in cases:
            c["estimator_kwargs"] = dict(extra)
    window = getattr(args, "calibration_window", None)
    if window is None:
        window = CALIBRATION["window"] + excursion
    cal = {"window": calibration_windows(window),
           "strategy": str(getattr(args, "calibration_strategy", CALIBRATION["strategy"])),
           "unknowns": str(getattr(args, "calibration_unknowns", CALIBRATION["unknowns"]))}
    if any(ESTIMATORS[c["estimator"]].get("calibrate") for c in cases):
        from sma_plant.identify.insitu import STRATEGIES, parse_unknowns

        if cal["strategy"] not in STRATEGIES:
            raise ValueError(f"--calibration-strategy: one of {STRATEGIES}, got "
                             f"{cal['strategy']!r}")
        parse_unknowns(cal["unknowns"])
        if cal["window"][-1] > run["duration"]:
            raise ValueError(f"--calibration-window: within the run ({run['duration']:g} "
                             f"s), got {cal['window']}")
        for c in cases:
            if ESTIMATORS[c["estimator"]].get("calibrate"):
                c["calibration"] = dict(cal)
    return cases


def parse_estimator_kwargs(text: str | None) -> dict[str, Any]:
    """``--estimator-kwargs``: a JSON object whose keys are keyword arguments of the
    estimator (:class:`sma_ekf.filter.StateEstimator` or, for the adaptive variants,
    :class:`sma_ekf.filter.adaptive.AdaptiveEstimator`); ValueError with the reason."""
    if not text:
        return {}
    import inspect
    import json

    from sma_ekf.filter import StateEstimator
    from sma_ekf.filter.adaptive import AdaptiveEstimator

    try:
        kw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"--estimator-kwargs: not JSON ({exc})") from None
    if not isinstance(kw, dict):
        raise ValueError("--estimator-kwargs: a JSON object of keyword arguments, got "
                         f"{type(kw).__name__}")
    known = set(inspect.signature(StateEstimator.__init__).parameters) | set(
        inspect.signature(AdaptiveEstimator.__init__).parameters)
    unknown = sorted(set(kw) - known - {"self"})
    if unknown:
        raise ValueError(f"--estimator-kwargs: unknown estimator argument(s) {unknown}")
    return kw


def run_robustness(args: argparse.Namespace) -> dict[str, Any]:
    """The benchmark (module docstring); returns the metrics for metrics.json."""
    cases = build_cases(args)
    print(f"robustness: {len(cases)} case(s)", flush=True)
    done = batch.run_cases(run_one, cases, jobs=getattr(args, "jobs", 1),
                           dask=getattr(args, "dask", None), label="robustness")
    failed = batch.failures(done)
    results = [r for r in done if not batch.is_failure(r)]
    summ = summary(results)
    out = Path(args.out)
    (out / "summary.md").write_text(summary_markdown(results, summ), encoding="utf-8")
    plots = tornado_plots(results, out) if args.plots else []
    return {"cases": results, "failed_cases": failed, "summary": summ, "targets": TARGETS,
            "spreads": {
        k: {"parameters": list(v[0]), "kind": v[1], "std": v[2], "source": v[3]}
        for k, v in SPREADS.items()}, "plots": plots,
        "seeds": {"grid_noise": args.seed, "monte_carlo": args.seed,
                  "monte_carlo_wire_noise": f"1000 * {args.seed} + wire index"}}


__all__ = ["CALIBRATION", "ESTIMATORS", "GRID", "NOISE_CASES", "NOMINAL_RUN", "SPREADS",
           "TARGETS", "add_arguments_robustness", "build_cases",
           "calibration_windows", "case_spec", "draw_wire", "grid_cases",
           "monte_carlo_cases", "parse_estimator_kwargs", "run_calibrated", "run_one",
           "run_robustness", "summary", "targets", "with_excursion"]
