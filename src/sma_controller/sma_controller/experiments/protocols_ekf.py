"""Estimator protocols P3, P4, P5 (MODEL.md section 10, thesis 7.6 and chapter 8): runs,
metrics and plots (no rclpy).

* P3, open loop: a 1 V pulse train after 60 s, sigma = 200 MPa, h = 5, 15, 35, correct
  initial values. The thesis gives no pulse lengths ("they vary with h"). Here every
  pulse lasts until the wire reaches A_F(sigma) + 5 degC (the austenite transformation is
  complete, thesis 8.1 "complete cycles") and the next one starts when the wire has cooled
  to 5 degC below the end of the stress-induced martensite transformation
  M_S + (sigma - sigma_F_cr)/C_M (the martensite is complete). The schedule is computed
  once, before the run, on a noise-free copy of the plant: it is a fixed open-loop pulse
  train (it never looks at the estimate), it completes every transformation and it cannot
  overheat the wire however warm the coating gets (fixed pulse lengths would: the second
  13 s pulse at h = 5 takes T1 to 118 degC).
* P4, closed loop with the fixed PID (MODEL.md 9) on random steps in 1..3 % strain, 120 s
  each, 120 s initial delay, h = 5 and 35, correct initial values.
* P5, wrong initial values: fixed PID on a square reference 1..3 %, period 120 s, 40 s
  at 3 %, 120 s delay, (h0f, sigma0f) = (h0 + 10, s0 + 10), (h0 + 15, s0 - 20),
  (h0 - 10, s0 - 20), (h0 - 15, s0 + 10), h0 = 15, s0 = 200; and the delay study of
  thesis 8.3.5 (case 4 with 10, 120 and 200 s of parameter conditioning). h0 - 15 = 0 is
  not a convection coefficient (R_t2 = 1/(2 pi a2 h L0) is infinite): the filter starts
  at its floor ``h_floor`` (0.5 W/(m^2 K)).

During the initial delay the controller outputs 0 V (the reference is not active): the
estimator's parameter conditioning. The plant's measured strain carries the noise of
MODEL.md 7 with the case's seed.

**Metrics** (``metrics.json``, a list ``cases``): each case names its inputs and the
``transient_s`` after which its statistics are taken; ``sigma_err``, ``h_err`` and ``T1_err`` (error
= estimate - truth) as {mean, std, max_abs}; ``T1_err_zone_a_max_abs`` and
``T2_err_zone_a_max_abs`` (largest |error| while the *plant* is in zone 1, thesis 8.3
"zoom on zone 1"); ``nis_inside_95`` (defined in :func:`nis_statistics`); the thesis's
figures for the case and a per-figure ``no_worse_than_thesis`` verdict. The transient is 0
for P3 and P4 (the thesis's statistics are over "the simulated timespan") and 140 s for
P5 (thesis 8.3.1: "after the initial transitory, considered of 140 s"; the other P5
sections do not state theirs).

**The thesis's figures** (chapter 8; error mean = reported mean of the estimate minus the
true value; std of the estimate = std of the error since the truth is constant):

=================  ============================  ============================
case               sigma error [MPa]             h error [W/(m^2 K)]
                   mean / std / max_abs          mean / std / max_abs
=================  ============================  ============================
P3 h = 5           0.0 / 0.075 / 0.169           +0.02 / 0.112 / 0.7361
P3 h = 15          -0.1 / 0.079 / 0.53           +0.04 / 1.176 / 11.55
P3 h = 35          +0.1 / 0.044 / 0.2            -0.12 / 0.190 / 0.61
P4 h = 5           +0.2 / 0.131 / 0.42           +0.04 / 0.416 / 3.25
P4 h = 35          +0.3 / 0.278 / 1.1            +0.06 / 0.512 / 4.62
P5 case 1          +0.38 / 0.195 / 0.7           +0.04 / 0.152 / 1.25
P5 case 2          -0.7 / 0.182 / 0.25 (sic)     +0.11 / 0.168 / 1.32
P5 case 3          -0.37 / 0.323 / 0.05 (sic)    +0.09 / 0.157 / 1.30
P5 case 4          +2.21 / 1.093 / 4.00          +9.89 / 0.272 / 2.77 (sic)
=================  ============================  ============================

T1 / T2 errors in zone 1 (P5): case 1 2.0 / 0.38, case 2 1.7 / 0.8, case 3 1.8 / 0.4,
case 4 2.6 / 1.3 degC; P4 h = 5: about 1.2 degC on T1 and T2 during cooling. The delay
study (8.3.5) is qualitative. "(sic)": a max |error| below the |mean| error is impossible;
we compare with the printed numbers anyway. Means are compared at their printed
resolution: "5.02" for a true 5 means a mean error in [0.015, 0.025), so ours is no worse
when |mean error| <= 0.025; "200 MPa" (P3 h = 5) is read at the 0.1 MPa of its
neighbours (199.9, 200.1): <= 0.05.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from sma_ekf.filter import StateEstimator, estimator_zone_of_plant_zone
from sma_plant.model import DEFAULT_MEMORY, ZONE_AUSTENITE, Actuator, Parameters

from sma_controller.experiments import batch
from sma_controller.experiments.loop import (
    ClosedLoop,
    ErrorController,
    OpenLoopVoltage,
    PulseTrain,
    TraceRecorder,
)
from sma_controller.control.pid import FixedPid
from sma_controller.control.reference import RandomSteps, Square
from sma_controller.control.zones import ZoneSelector

H0 = 15.0
SIGMA0 = 200.0

#: thesis chapter 8: error of the estimate (mean, std, max_abs) per case
THESIS_FIGURES: dict[str, dict[str, Any]] = {
    "p3_h5": {"sigma_err": (0.0, 0.075, 0.169), "h_err": (0.02, 0.112, 0.7361),
              "section": "8.1.1"},
    "p3_h15": {"sigma_err": (-0.1, 0.079, 0.53), "h_err": (0.04, 1.176, 11.55),
               "section": "8.1.2"},
    "p3_h35": {"sigma_err": (0.1, 0.044, 0.2), "h_err": (-0.12, 0.190, 0.61),
               "section": "8.1.3"},
    "p4_h5": {"sigma_err": (0.2, 0.131, 0.42), "h_err": (0.04, 0.416, 3.25),
              "T1_err_max_abs": 1.2, "T2_err_max_abs": 1.2, "section": "8.2.1"},
    "p4_h35": {"sigma_err": (0.3, 0.278, 1.1), "h_err": (0.06, 0.512, 4.62),
               "section": "8.2.2"},
    "p5_case1": {"sigma_err": (0.38, 0.195, 0.7), "h_err": (0.04, 0.152, 1.25),
                 "T1_err_zone_a_max_abs": 2.0, "T2_err_zone_a_max_abs": 0.38,
                 "section": "8.3.1"},
    "p5_case2": {"sigma_err": (-0.7, 0.182, 0.25), "h_err": (0.11, 0.168, 1.32),
                 "T1_err_zone_a_max_abs": 1.7, "T2_err_zone_a_max_abs": 0.8,
                 "section": "8.3.2"},
    "p5_case3": {"sigma_err": (-0.37, 0.323, 0.05), "h_err": (0.09, 0.157, 1.30),
                 "T1_err_zone_a_max_abs": 1.8, "T2_err_zone_a_max_abs": 0.4,
                 "section": "8.3.3"},
    "p5_case4": {"sigma_err": (2.21, 1.093, 4.00), "h_err": (9.89, 0.272, 2.77),
                 "T1_err_zone_a_max_abs": 2.6, "T2_err_zone_a_max_abs": 1.3,
                 "section": "8.3.4"},
}

#: P5 wrong initial values (h0f - h0, sigma0f - sigma0), thesis 8.3.1-8.3.4
#: resolution of the printed means (digits of "199.9", "15.04", "199.63"): the estimate's
#: mean error is no worse when it is within half a unit of the printed |mean error|
_MEAN_RESOLUTION = {
    "p3_h5": (0.1, 0.01), "p3_h15": (0.1, 0.01), "p3_h35": (0.1, 0.01),
    "p4_h5": (0.1, 0.01), "p4_h35": (0.1, 0.01), "p5_case1": (0.01, 0.01),
    "p5_case2": (0.1, 0.01), "p5_case3": (0.01, 0.01), "p5_case4": (0.01, 0.01),
}

P5_OFFSETS = {"p5_case1": (10.0, 10.0), "p5_case2": (15.0, -20.0),
              "p5_case3": (-10.0, -20.0), "p5_case4": (-15.0, 10.0)}
P5_DELAYS = (10.0, 120.0, 200.0)

#: initial variances (sigma [MPa^2], h [(W/(m^2 K))^2]) when the initial values are known
#: to be correct (P3, P4): the thesis's own Q0 for sigma and h (A.45), std 0.1
P0_CORRECT = (1e-2, 1e-2)
#: when they may be wrong by up to +-20 MPa and +-15 W/(m^2 K) (P5): that range as 1 std
P0_WRONG = (400.0, 225.0)

DEFAULT_SEED = 1
P3_DURATION = 600.0
P4_DURATION = 720.0  # 120 s delay + 5 random steps of 120 s
P5_DURATION = 600.0  # 120 s delay + 4 square periods of 120 s
P5_TRANSIENT = 140.0


@dataclass
class CaseSpec:
    """One run. sigma, h: the plant's load [MPa] and convection [W/(m^2 K)]; sigma0f,
    h0f: the estimator's initial values; delay [s]: the P3 pulse start or the P4/P5
    conditioning delay; duration, transient [s]; seed: plant noise (and random steps);
    reference: 'pulses', 'random' or 'square'; p0_sigma [MPa^2], p0_h [(W/(m^2 K))^2]: the
    estimator's initial variances of sigma and h, i.e. what the experimenter knows about
    the initial values (see :data:`P0_CORRECT`, :data:`P0_WRONG`); excursion [s]: the
    last ``excursion`` seconds of the conditioning delay at V_SAT, open loop (one full
    heating into austenite before the reference starts: the calibration excursion of
    issue 14, README "A full heating pins sigma"), 0: none (the thesis protocols)."""

    name: str
    protocol: str
    reference: str
    sigma: float
    h: float
    sigma0f: float
    h0f: float
    delay: float
    duration: float
    transient: float
    seed: int
    thesis: str | None = None
    p0_sigma: float = 400.0
    p0_h: float = 225.0
    notes: list[str] = field(default_factory=list)
    excursion: float = 0.0


# --------------------------------------------------------------------------------------
# P3 pulse schedule


def pulse_schedule(params: Parameters, sigma: float, h: float, start: float,
                   duration: float, over: float = 5.0, under: float = 5.0,
                   dt: float | None = None,
                   memory: str = DEFAULT_MEMORY) -> list[tuple[float, float]]:
    """The P3 pulse train (module docstring): [(t_on, t_off), ...] [s] on a noise-free
    plant at load ``sigma`` [MPa] and ``h``: on at 1 V until T1 >= A_F(sigma) + ``over``,
    off until T1 <= M_S + (sigma - sigma_F_cr)/C_M - ``under`` [degC]."""
    p = params
    dt = p.t_s if dt is None else dt
    a = Actuator(p, sigma=sigma, h=h, noise=False, memory=memory)
    t_hot = p.austenite_window(sigma)[1] + over
    t_cold = p.M_S + (sigma - p.sigma_F_cr) / p.C_M - under
    pulses: list[tuple[float, float]] = []
    n = int(round(duration / dt))
    on = False
    t_on = 0.0
    for k in range(n):
        t = k * dt
        T1 = a.state.T1
        if not on and t >= start - 1e-9 and T1 <= t_cold:
            on, t_on = True, t
        elif on and T1 >= t_hot:
            on = False
            pulses.append((t_on, t))
        a.step(p.V_SAT if on else 0.0, dt)
    if on:
        pulses.append((t_on, duration))
    return pulses


# --------------------------------------------------------------------------------------
# Running a case


def make_estimator(params: Parameters, spec: CaseSpec, **kw: Any) -> StateEstimator:
    """The case's estimator: initial values sigma0f, h0f with variances p0_sigma, p0_h
    (other entries of P0 and all of Q, R: the library defaults, unless ``kw`` says;
    ``estimator_class``: another class with StateEstimator's arguments, e.g.
    ``sma_ekf.filter.adaptive.AdaptiveEstimator``)."""
    p0 = dict(kw.pop("p0", None) or {})
    p0.setdefault("sigma", spec.p0_sigma)
    p0.setdefault("h", spec.p0_h)
    cls = kw.pop("estimator_class", None) or StateEstimator
    return cls(params, sigma0=spec.sigma0f, h0=spec.h0f, dt=params.t_s, p0=p0, **kw)


#: MODEL.md spellings accepted in a ``--plant-params`` file besides the field names
PARAMETER_ALIASES = {"k_Si": "k_si"}


def load_plant_overrides(path: str | Path, base: Parameters | None = None) -> Parameters:
    """The plant's parameters from ``--plant-params FILE`` (issue 14): a YAML mapping of
    MODEL.md parameter names (or field names, :data:`PARAMETER_ALIASES`) to values,
    applied on top of ``base`` (the estimator's set, thesis by default), or any layout of
    :meth:`sma_plant.model.Parameters.from_yaml` (a full set, e.g. from
    ``sma_plant.identify``). Unknown names are refused."""
    import yaml

    with open(path, encoding="utf-8") as fh:
        doc = yaml.safe_load(fh) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: expected a mapping of parameter names to values")
    flat = {PARAMETER_ALIASES.get(k, k): v for k, v in doc.items()}
    if all(not isinstance(v, dict) for v in flat.values()) and "parameter_set" not in flat:
        return Parameters.from_dict(flat, base or Parameters.thesis())
    return Parameters.from_mapping(doc)


def excursion_voltage(spec: CaseSpec, v_sat: float) -> PulseTrain | None:
    """The open-loop voltage of the conditioning delay: ``v_sat`` [V] over its last
    ``spec.excursion`` seconds, 0 V before (None when there is no excursion);
    ValueError when the excursion is negative or longer than the delay."""
    e = float(spec.excursion)
    if not math.isfinite(e) or e < 0.0 or e > spec.delay + 1e-9:
        raise ValueError(f"excursion: between 0 and the delay ({spec.delay:g} s), got {e!r}")
    if e == 0.0:
        return None
    return PulseTrain([(spec.delay - e, spec.delay)], v_sat)


def run_case(spec: CaseSpec, params: Parameters | None = None,
             estimator_kwargs: dict[str, Any] | None = None,
             zone_selector: bool = True, memory: str = DEFAULT_MEMORY,
             estimator_memory: str | None = None, plant_params: Parameters | None = None,
             plant_kwargs: dict[str, Any] | None = None,
             resistance_sensor: Any = None) -> dict[str, np.ndarray]:
    """Run one case and return its traces (:class:`~sma_controller.experiments.loop.TraceRecorder`).

    ``memory``: the memory rule of MODEL.md 6 of the plant and (unless
    ``estimator_memory`` says otherwise) of the estimator. ``params``: the estimator's
    (and the controller's) model; ``plant_params``: the plant's wire when it differs
    (issue 14, ``--plant-params``; its T_inf is the plant's ambient), default ``params``;
    ``plant_kwargs``: more :class:`Actuator` arguments (e.g. its noise model);
    ``resistance_sensor``: self-sensing (see
    :class:`~sma_controller.experiments.loop.ClosedLoop`)."""
    p = params or Parameters.thesis()
    pp = plant_params or p
    akw: dict[str, Any] = {"noise_seed": spec.seed, "t_inf": pp.T_inf, "memory": memory}
    akw.update(plant_kwargs or {})
    plant = Actuator(pp, sigma=spec.sigma, h=spec.h, noise=True, **akw)
    ekw = dict(estimator_kwargs or {})
    ekw.setdefault("memory", estimator_memory or memory)
    ekw.setdefault("t_inf", p.T_inf)
    est = make_estimator(p, spec, **ekw)
    if spec.reference == "pulses":
        # the open-loop schedule is designed on (a noise-free copy of) the plant's wire
        pulses = pulse_schedule(pp, spec.sigma, spec.h, spec.delay, spec.duration,
                                memory=memory)
        loop = ClosedLoop(plant, est, OpenLoopVoltage(PulseTrain(pulses, p.V_SAT)),
                          resistance_sensor=resistance_sensor)
    else:
        if spec.reference == "random":
            ref = RandomSteps(step_length=120.0, low=0.01, high=0.03, delay=spec.delay,
                              seed=spec.seed)
        elif spec.reference == "square":
            ref = Square(period=120.0, time_high=40.0, low=0.01, high=0.03,
                         delay=spec.delay)
        else:
            raise ValueError(f"unknown reference {spec.reference!r}")
        zs = ZoneSelector(p) if zone_selector else None
        pid = FixedPid.from_params(p)
        loop = ClosedLoop(plant, est, ErrorController(pid), ref, zs,
                          resistance_sensor=resistance_sensor,
                          rest_voltage=excursion_voltage(spec, p.V_SAT))
    rec = loop.run(spec.duration, TraceRecorder(optional=hasattr(est, "adapt")))
    return rec.arrays()


# --------------------------------------------------------------------------------------
# Metrics


def _chi2_bounds_1(level: float = 0.95) -> tuple[float, float]:
    """Two-sided quantiles of chi^2 with 1 degree of freedom: (z_{(1-l)/4})^2 ... exactly
    the squares of the normal quantiles 0.5 +- l/4 ... i.e. P(chi2_1 < q) = 2 Phi(sqrt q) - 1."""
    nd = statistics.NormalDist()
    lo = nd.inv_cdf(0.5 + (1.0 - level) / 4.0) ** 2  # P(chi2 < lo) = (1 - level) / 2
    hi = nd.inv_cdf(1.0 - (1.0 - level) / 4.0) ** 2  # P(chi2 > hi) = (1 - level) / 2
    return lo, hi


def _chi2_bounds_mean(n: int, level: float = 0.95) -> tuple[float, float]:
    """Bounds of the mean of n independent chi^2_1 samples (chi^2_n / n), Wilson-Hilferty."""
    nd = statistics.NormalDist()
    out = []
    for q in ((1.0 - level) / 2.0, (1.0 + level) / 2.0):
        z = nd.inv_cdf(q)
        a = 2.0 / (9.0 * n)
        out.append((1.0 - a + z * math.sqrt(a)) ** 3)
    return out[0], out[1]


def nis_statistics(nis: np.ndarray, window: int = 200, level: float = 0.95) -> dict[str, Any]:
    """NIS consistency (NaN samples, i.e. predict-only steps, are skipped).

    ``inside_95`` (the metric ``nis_inside_95``): the fraction of samples whose NIS lies
    inside the two-sided 95 % interval of chi^2 with 1 degree of freedom,
    [0.000982, 5.024] (single-sample test; a consistent filter gives 0.95).
    ``window_inside_95``: the fraction of non-overlapping windows of ``window`` samples
    (1 s at 200 Hz) whose mean NIS lies inside the 95 % interval of chi^2_n / n
    (n = window; [0.814, 1.205] for 200), a much sharper test that also sees an
    over-cautious filter and correlated innovations. ``mean``: the mean NIS (1 if
    consistent).
    """
    x = np.asarray(nis, dtype=float)
    x = x[np.isfinite(x)]
    lo, hi = _chi2_bounds_1(level)
    out: dict[str, Any] = {"samples": int(x.size), "bounds": [lo, hi]}
    if x.size == 0:
        out.update(inside_95=math.nan, mean=math.nan, window_inside_95=math.nan)
        return out
    out["inside_95"] = float(np.mean((x >= lo) & (x <= hi)))
    out["mean"] = float(np.mean(x))
    m = x.size // window
    wlo, whi = _chi2_bounds_mean(window, level)
    out["window"] = window
    out["window_bounds"] = [wlo, whi]
    if m:
        w = x[: m * window].reshape(m, window).mean(axis=1)
        out["window_inside_95"] = float(np.mean((w >= wlo) & (w <= whi)))
    else:
        out["window_inside_95"] = math.nan
    return out


def _err_stats(e: np.ndarray) -> dict[str, float]:
    if e.size == 0:
        return {"mean": math.nan, "std": math.nan, "max_abs": math.nan}
    return {"mean": float(np.mean(e)), "std": float(np.std(e)),
            "max_abs": float(np.max(np.abs(e)))}


def case_metrics(a: dict[str, np.ndarray], transient: float) -> dict[str, Any]:
    """The metrics of the module docstring from the traces ``a`` after ``transient`` [s]."""
    after = a["t"] >= transient - 1e-9
    zone_a = after & (a["true_zone"] == ZONE_AUSTENITE)
    m: dict[str, Any] = {"transient_s": transient}
    m["sigma_err"] = _err_stats((a["est_sigma"] - a["true_sigma"])[after])
    m["h_err"] = _err_stats((a["est_h"] - a["true_h"])[after])
    m["T1_err"] = _err_stats((a["est_T1"] - a["true_T1"])[after])
    for q in ("T1", "T2"):
        e = np.abs(a["est_" + q] - a["true_" + q])
        m[f"{q}_err_zone_a_max_abs"] = float(e[zone_a].max()) if zone_a.any() else math.nan
        m[f"{q}_err_max_abs"] = float(e[after].max()) if after.any() else math.nan
    for q in ("xi", "strain"):
        e = np.abs(a["est_" + q] - a["true_" + q])[after]
        m[f"{q}_err_max_abs"] = float(e.max()) if e.size else math.nan
    nis_all = nis_statistics(a["est_nis"])
    m["nis_inside_95"] = nis_all["inside_95"]
    m["nis"] = nis_all
    m["nis_after_transient"] = nis_statistics(a["est_nis"][after])
    true_ez = np.array([estimator_zone_of_plant_zone(int(z)) for z in a["true_zone"]])
    m["zone_agreement"] = float(np.mean(true_ez == a["est_prediction_zone"]))
    m["peak_true_T1"] = float(np.max(a["true_T1"]))
    return m


def case_entry(a: dict[str, np.ndarray], spec: CaseSpec,
               plot_dir: Path | None) -> dict[str, Any]:
    """One entry of ``metrics.json``'s ``cases`` from the traces ``a`` of ``spec``: name,
    inputs, :func:`case_metrics`, the thesis comparison (thesis cases) and, with
    ``plot_dir``, the plots written there (the offline runner and the bag report)."""
    m = case_metrics(a, spec.transient)
    entry: dict[str, Any] = {"name": spec.name, "inputs": asdict(spec)}
    entry.update(m)
    cmp = compare_with_thesis(m, spec.thesis)
    if cmp is not None:
        entry["thesis"] = cmp
    if plot_dir is not None:
        entry["plots"] = plot_case(a, spec, plot_dir)
    return entry


def compare_with_thesis(m: dict[str, Any], key: str | None) -> dict[str, Any] | None:
    """Per-figure verdict: ours <= thesis for |mean| (at the thesis's printed resolution:
    |ours| <= |thesis| + half a unit of its last digit), std and max_abs of sigma and h,
    and the zone-1 temperature errors where the thesis gives them."""
    if key is None or key not in THESIS_FIGURES:
        return None
    th = THESIS_FIGURES[key]
    out: dict[str, Any] = {"section": th["section"]}
    ok_all = True
    for q in ("sigma_err", "h_err"):
        tm, ts, tx = th[q]
        ours = m[q]
        res = _MEAN_RESOLUTION.get(key, (0.0, 0.0))[0 if q == "sigma_err" else 1]
        bound = abs(tm) + 0.5 * res
        verdict = {"mean_abs": abs(ours["mean"]) <= bound,
                   "std": ours["std"] <= ts, "max_abs": ours["max_abs"] <= tx}
        out[q] = {"thesis": {"mean": tm, "std": ts, "max_abs": tx}, "no_worse": verdict}
        ok_all = ok_all and all(verdict.values())
    for q in ("T1_err_zone_a_max_abs", "T2_err_zone_a_max_abs"):
        if q in th:
            ok = not (m[q] > th[q])
            out[q] = {"thesis": th[q], "no_worse": ok}
            ok_all = ok_all and ok
    out["no_worse_than_thesis"] = ok_all
    return out


# --------------------------------------------------------------------------------------
# Plots


def plot_case(a: dict[str, np.ndarray], spec: CaseSpec, out: Path) -> list[str]:
    """Estimate vs truth (T1, T2, xi_s, strain, R_el, sigma, h, zones, NIS) as PNGs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    step = max(1, len(a["t"]) // 6000)
    t = a["t"][::step]

    def pair(ax, q, label, scale=1.0):
        ax.plot(t, a["true_" + q][::step] * scale, "k-", lw=1.0, label="plant")
        ax.plot(t, a["est_" + q][::step] * scale, "r--", lw=0.9, label="estimate")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)

    files = []
    title = (f"{spec.name}: sigma {spec.sigma:g} MPa, h {spec.h:g}, sigma0f {spec.sigma0f:g},"
             f" h0f {spec.h0f:g}, delay {spec.delay:g} s")
    fig, axs = plt.subplots(5, 1, figsize=(10, 12), sharex=True)
    pair(axs[0], "T1", "T1 [degC]")
    pair(axs[1], "T2", "T2 [degC]")
    pair(axs[2], "xi_s", "xi_s [-]")
    pair(axs[3], "strain", "strain [%]", 100.0)
    axs[3].plot(t, a["reference"][::step] * 100.0, "b:", lw=0.8, label="reference")
    pair(axs[4], "r_el", "R_el [ohm]")
    axs[0].legend(loc="upper right")
    axs[3].legend(loc="upper right")
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(title + " - state variables")
    fig.tight_layout()
    f = out / f"{spec.name}_states.png"
    fig.savefig(f, dpi=90)
    plt.close(fig)
    files.append(f.name)

    fig, axs = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    pair(axs[0], "sigma", "sigma [MPa]")
    axs[1].plot(t, (a["est_sigma"] - a["true_sigma"])[::step], "r-", lw=0.8)
    sd = np.sqrt(a["var_sigma"][::step])
    axs[1].fill_between(t, -2 * sd, 2 * sd, color="0.8", label="+-2 std (filter)")
    axs[1].set_ylabel("sigma error [MPa]")
    axs[1].set_ylim(-2, 2)
    axs[1].grid(True, alpha=0.3)
    axs[1].legend(loc="upper right")
    pair(axs[2], "h", "h [W/(m^2 K)]")
    axs[3].plot(t, (a["est_h"] - a["true_h"])[::step], "r-", lw=0.8)
    sd = np.sqrt(a["var_h"][::step])
    axs[3].fill_between(t, -2 * sd, 2 * sd, color="0.8")
    axs[3].set_ylabel("h error [W/(m^2 K)]")
    axs[3].set_ylim(-5, 5)
    axs[3].grid(True, alpha=0.3)
    for ax in axs:
        ax.axvline(spec.transient, color="g", lw=0.8, ls=":")
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(title + " - unknown parameters")
    fig.tight_layout()
    f = out / f"{spec.name}_parameters.png"
    fig.savefig(f, dpi=90)
    plt.close(fig)
    files.append(f.name)

    fig, axs = plt.subplots(3, 1, figsize=(10, 7), sharex=True)
    true_ez = np.array([estimator_zone_of_plant_zone(int(z)) for z in a["true_zone"][::step]])
    axs[0].step(t, true_ez, "k-", where="post", label="plant (as estimator zone)")
    axs[0].step(t, a["est_prediction_zone"][::step] + 0.05, "r--", where="post",
                label="estimator")
    axs[0].set_yticks([0, 1, 2, 3], ["none", "a", "b", "c"])
    axs[0].legend(loc="upper right")
    axs[0].grid(True, alpha=0.3)
    axs[1].plot(t, a["voltage"][::step], "b-", lw=0.8)
    axs[1].set_ylabel("voltage [V]")
    axs[1].grid(True, alpha=0.3)
    nis = a["est_nis"]
    nb = len(nis) // 200
    if nb:
        w = nis[: nb * 200].reshape(nb, 200).mean(axis=1)
        axs[2].semilogy(np.arange(nb) * 200 * (a["t"][1] - a["t"][0]) if len(a["t"]) > 1
                        else np.arange(nb), w, "m-", lw=0.8, label="1 s mean NIS")
        lo, hi = _chi2_bounds_mean(200)
        axs[2].axhline(lo, color="k", ls=":")
        axs[2].axhline(hi, color="k", ls=":")
        axs[2].legend(loc="upper right")
    axs[2].set_ylabel("NIS")
    axs[2].grid(True, alpha=0.3)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(title + " - zones, input, NIS")
    fig.tight_layout()
    f = out / f"{spec.name}_zones.png"
    fig.savefig(f, dpi=90)
    plt.close(fig)
    files.append(f.name)
    return files


# --------------------------------------------------------------------------------------
# Protocols


def _opt(value: Any, default: Any) -> Any:
    return default if value is None else value


def _single_h_cases(protocol: str, excitation: str, thesis_hs: tuple[float, ...],
                    default_delay: float, default_duration: float, h: float | None,
                    sigma: float | None, h0f: float | None, sigma0f: float | None,
                    delay: float | None, duration: float | None,
                    seed: int | None) -> list[CaseSpec]:
    """One case per h (the thesis's ``thesis_hs`` without ``h``) of P3 or P4; a thesis
    case when no option changes it."""
    hs = thesis_hs if h is None else (float(h),)
    s = _opt(sigma, SIGMA0)
    out = []
    for hv in hs:
        thesis = f"{protocol}_h{hv:g}" if (h is None and sigma is None and h0f is None
                                           and sigma0f is None) else None
        p0s, p0h = P0_CORRECT if (h0f is None and sigma0f is None) else P0_WRONG
        out.append(CaseSpec(f"{protocol}_h{hv:g}", protocol, excitation, s, hv,
                            _opt(sigma0f, s), _opt(h0f, hv), _opt(delay, default_delay),
                            _opt(duration, default_duration), 0.0,
                            _opt(seed, DEFAULT_SEED), thesis, p0s, p0h))
    return out


def p3_cases(h: float | None = None, sigma: float | None = None, h0f: float | None = None,
             sigma0f: float | None = None, delay: float | None = None,
             duration: float | None = None, seed: int | None = None) -> list[CaseSpec]:
    return _single_h_cases("p3", "pulses", (5.0, 15.0, 35.0), 60.0, P3_DURATION, h, sigma,
                           h0f, sigma0f, delay, duration, seed)


def p4_cases(h: float | None = None, sigma: float | None = None, h0f: float | None = None,
             sigma0f: float | None = None, delay: float | None = None,
             duration: float | None = None, seed: int | None = None) -> list[CaseSpec]:
    return _single_h_cases("p4", "random", (5.0, 35.0), 120.0, P4_DURATION, h, sigma, h0f,
                           sigma0f, delay, duration, seed)


def p5_cases(h: float | None = None, sigma: float | None = None, h0f: float | None = None,
             sigma0f: float | None = None, delay: float | None = None,
             duration: float | None = None, seed: int | None = None,
             h_floor: float = 0.5, delay_study: bool = True) -> list[CaseSpec]:
    """The four thesis cases and the delay study, or one case from the options."""
    hv = _opt(h, H0)
    s = _opt(sigma, SIGMA0)
    sd = _opt(seed, DEFAULT_SEED)
    d = _opt(delay, 120.0)
    dur = _opt(duration, P5_DURATION)
    trans = P5_TRANSIENT + (d - 120.0)
    out = []
    if h0f is not None or sigma0f is not None:
        hf, sf = _opt(h0f, hv), _opt(sigma0f, s)
        spec = CaseSpec("p5_custom", "p5", "square", s, hv, sf, max(hf, h_floor), d, dur,
                        max(trans, 0.0), sd)
        if hf < h_floor:
            spec.notes.append(f"h0f {hf:g} raised to the filter's floor {h_floor:g}")
        return [spec]
    custom = h is not None or sigma is not None
    for name, (dh, ds) in P5_OFFSETS.items():
        hf = hv + dh
        spec = CaseSpec(name, "p5", "square", s, hv, s + ds, max(hf, h_floor), d, dur,
                        max(trans, 0.0), sd, None if custom or delay is not None else name)
        if hf < h_floor:
            spec.notes.append(f"h0f = h0 {dh:+g} = {hf:g} is not a convection coefficient;"
                              f" the filter starts at its floor {h_floor:g}")
        out.append(spec)
    if delay_study and delay is None:
        dh, ds = P5_OFFSETS["p5_case4"]
        for dl in P5_DELAYS:
            hf = hv + dh
            spec = CaseSpec(f"p5_delay{dl:g}", "p5", "square", s, hv, s + ds,
                            max(hf, h_floor), dl, dl + (dur - 120.0),
                            P5_TRANSIENT + (dl - 120.0), sd)
            spec.notes.append("thesis 8.3.5 delay study (case 4 initial values)")
            out.append(spec)
    return out


#: sweep offset signs (dh, dsigma) -> the thesis P5 case with the same signs
_SWEEP_SIGNS = {(1, 1): "p5_case1", (1, -1): "p5_case2", (-1, -1): "p5_case3",
                (-1, 1): "p5_case4"}


def sweep_cases(sigmas: tuple[float, ...] = (150.0, 200.0, 250.0),
                hs: tuple[float, ...] = (5.0, 15.0, 35.0), dsigma: float = 20.0,
                dh: float = 15.0, delay: float | None = None, duration: float | None = None,
                seed: int | None = None, h_floor: float = 0.5) -> list[CaseSpec]:
    """The robustness requirement of issue 4: the P5 protocol at every load in ``sigmas``
    and h in ``hs`` with the four sign combinations of wrong initial values
    (h +- dh, sigma +- dsigma). Each case is compared with the thesis P5 case of the same
    signs (case 1 ++, case 2 h+ sigma-, case 3 --, case 4 h- sigma+)."""
    d = _opt(delay, 120.0)
    dur = _opt(duration, P5_DURATION)
    out = []
    for sv in sigmas:
        for hv in hs:
            for (sh, ss), key in _SWEEP_SIGNS.items():
                hf = hv + sh * dh
                spec = CaseSpec(f"sweep_s{sv:g}_h{hv:g}_h{sh * dh:+g}_s{ss * dsigma:+g}",
                                "p5", "square", sv, hv, sv + ss * dsigma, max(hf, h_floor),
                                d, dur, max(P5_TRANSIENT + (d - 120.0), 0.0), _opt(seed,
                                                                                  DEFAULT_SEED),
                                key)
                if hf < h_floor:
                    spec.notes.append(f"h0f = {hf:g} raised to the filter's floor {h_floor:g}")
                out.append(spec)
    return out


def run_one(case: dict[str, Any]) -> dict[str, Any]:
    """The batch worker (:mod:`sma_controller.experiments.batch`): run one case described by the
    JSON-able dict of :func:`case_dicts` (``spec``: the :class:`CaseSpec` fields, seed
    included; ``params``: the model parameter values; ``plot_dir``: where its plots go, or
    None; ``estimator_kwargs``, ``zone_selector``, ``memory``: as in :func:`run_case`) and
    return its ``metrics.json`` entry (:func:`case_entry`)."""
    spec = CaseSpec(**case["spec"])
    p = Parameters.from_dict(case["params"])
    pp = case.get("plant_params")
    a = run_case(spec, p, case.get("estimator_kwargs"), bool(case.get("zone_selector", True)),
                 case.get("memory", DEFAULT_MEMORY),
                 plant_params=None if pp is None else Parameters.from_dict(pp))
    plot_dir = case.get("plot_dir")
    return case_entry(a, spec, Path(plot_dir) if plot_dir else None)


def case_dicts(cases: list[CaseSpec], params: Parameters | None = None,
               plot_dir: str | Path | None = None,
               estimator_kwargs: dict[str, Any] | None = None,
               zone_selector: bool = True,
               memory: str = DEFAULT_MEMORY,
               plant_params: Parameters | None = None) -> list[dict[str, Any]]:
    """The JSON-able descriptions of ``cases`` that :func:`run_one` runs (``plant_params``:
    the plant's wire when it differs from ``params``, issue 14)."""
    p = params or Parameters.thesis()
    values = p.to_dict()
    pvalues = None if plant_params is None else plant_params.to_dict()
    return [{"name": spec.name, "spec": asdict(spec), "params": values,
             "plant_params": pvalues,
             "plot_dir": None if plot_dir is None else str(plot_dir),
             "estimator_kwargs": dict(estimator_kwargs or {}),
             "zone_selector": bool(zone_selector), "memory": memory} for spec in cases]


def _summary(m: dict[str, Any]) -> str:
    if batch.is_failure(m):
        proto = ((m.get("case") or {}).get("spec") or {}).get("protocol", "case")
        return f"[{proto}] {m['name']}: FAILED ({m['error']})"

    def f(v: Any, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    se, he, cmp = m["sigma_err"], m["h_err"], m.get("thesis")
    return (f"[{m['inputs']['protocol']}] {m['name']}: sigma err mean {f(se['mean'], '+.4f')}"
            f" std {f(se['std'], '.4f')} max {f(se['max_abs'], '.4f')} | h err mean "
            f"{f(he['mean'], '+.4f')} std {f(he['std'], '.4f')} max {f(he['max_abs'], '.4f')}"
            f" | NIS in {f(m['nis_inside_95'], '.3f')}"
            + ("" if cmp is None else
               f" | no worse than thesis: {cmp['no_worse_than_thesis']}"))


def run_cases(cases: list[CaseSpec], out: str | Path | None = None,
              params: Parameters | None = None, plots: bool = True,
              estimator_kwargs: dict[str, Any] | None = None,
              zone_selector: bool = True, progress: bool = True,
              write_metrics: bool = True, memory: str = DEFAULT_MEMORY,
              jobs: int | None = 1, dask: str | None = None,
              plant_params: Parameters | None = None) -> dict[str, Any]:
    """Run the cases, write the plots and (``write_metrics``) ``metrics.json`` into ``out``
    (if given), and return the metrics dict ``{"cases": [...], "failed_cases": [...]}``.

    The cases run through :func:`sma_controller.experiments.batch.run_cases` with :func:`run_one`:
    ``jobs`` processes (1: in this process; None: one per core) or the Dask scheduler
    ``dask``; the entries are in case order and the same whichever way they ran (plain JSON
    types: NaN is None). A case that fails is an error record in ``cases`` (its name,
    arguments and traceback) and is listed in ``failed_cases``; the others still run.
    ``progress``: cases done / total and time left on stderr, and each case's summary."""
    outdir = Path(out) if out is not None else None
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
    descr = case_dicts(cases, params, outdir if plots else None, estimator_kwargs,
                       zone_selector, memory, plant_params)
    label = "/".join(dict.fromkeys(spec.protocol for spec in cases)) or "cases"
    results = batch.run_cases(run_one, descr, jobs=jobs, dask=dask, label=label,
                              progress=sys.stderr if progress else None)
    if progress:
        for m in results:
            print(_summary(m), flush=True)
    doc = {"cases": results, "failed_cases": batch.failures(results)}
    if outdir is not None and write_metrics:
        with open(outdir / "metrics.json", "w", encoding="utf-8") as fh:
            json.dump(doc, fh, indent=2, default=_json_default)
    return doc


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


_CASE_OPTIONS = ("h", "sigma", "h0f", "sigma0f", "delay", "duration", "seed")


def _cases(name: str, opts: dict[str, Any], sweep: bool = False) -> list[CaseSpec]:
    if name == "p3":
        return p3_cases(**opts)
    if name == "p4":
        return p4_cases(**opts)
    if sweep:
        return sweep_cases(sigmas=(150.0, 200.0, 250.0) if opts["sigma"] is None
                           else (opts["sigma"],),
                           hs=(5.0, 15.0, 35.0) if opts["h"] is None else (opts["h"],),
                           delay=opts["delay"], duration=opts["duration"], seed=opts["seed"])
    return p5_cases(**opts)


def _estimator_options(ns: argparse.Namespace) -> dict[str, Any]:
    """The run_cases keywords of the estimator options on the command line
    (``--underweighting``): ``{"estimator_kwargs": {...}}``, or nothing."""
    beta = getattr(ns, "underweighting", None)
    return {} if beta is None else {"estimator_kwargs": {"underweighting": float(beta)}}


def _run(name: str, args: argparse.Namespace | None, kw: dict[str, Any]) -> dict[str, Any]:
    """Shared body of run_p3/4/5: from the experiment runner's namespace (``args``: the
    options of :func:`add_arguments_p3` etc. plus ``out``, ``seed``, ``plots``,
    ``parameters``; the runner writes metrics.json itself) or from keywords."""
    if args is not None:
        opts = {k: getattr(args, k, None) for k in _CASE_OPTIONS}
        sweep = bool(getattr(args, "sweep", False))
        extra = {"out": getattr(args, "out", None), "plots": bool(getattr(args, "plots", True)),
                 "params": getattr(args, "parameters", None), "write_metrics": False,
                 "memory": getattr(args, "memory", DEFAULT_MEMORY),
                 "jobs": getattr(args, "jobs", 1), "dask": getattr(args, "dask", None)}
        if getattr(args, "plant_params", None):
            extra["plant_params"] = load_plant_overrides(args.plant_params,
                                                         extra["params"])
        extra.update(_estimator_options(args))
    else:
        opts = {k: kw.pop(k, None) for k in _CASE_OPTIONS}
        sweep = bool(kw.pop("sweep", False))
        extra = {"out": kw.pop("out", None)}
    extra.update(kw)
    doc = run_cases(_cases(name, opts, sweep), **extra)
    doc["seeds"] = {"noise_and_reference": DEFAULT_SEED if opts["seed"] is None
                    else int(opts["seed"])}
    return doc


def run_p3(args: argparse.Namespace | None = None, **kw: Any) -> dict[str, Any]:
    """P3 (open loop). Without options: the thesis cases h = 5, 15, 35. Keywords: h, sigma,
    h0f, sigma0f, delay, duration, seed, out and those of :func:`run_cases`."""
    return _run("p3", args, kw)


def run_p4(args: argparse.Namespace | None = None, **kw: Any) -> dict[str, Any]:
    """P4 (closed loop, random steps). Without options: the thesis cases h = 5, 35."""
    return _run("p4", args, kw)


def run_p5(args: argparse.Namespace | None = None, **kw: Any) -> dict[str, Any]:
    """P5 (wrong initial values). Without options: the four thesis cases + the delay study;
    ``sweep=True``: :func:`sweep_cases` (loads 150-250 MPa, h 5-35, wrong initial values
    +-20 MPa, +-15 W/(m^2 K); ``h`` / ``sigma`` restrict it to one value)."""
    return _run("p5", args, kw)


RUNNERS = {"p3": run_p3, "p4": run_p4, "p5": run_p5}
HELP = {
    "p3": "open-loop estimator test: 1 V pulse train after 60 s, h = 5, 15, 35",
    "p4": "closed-loop estimator test: fixed PID on random steps 1..3 %, h = 5, 35",
    "p5": "wrong initial values: fixed PID on a square 1..3 %, four cases + delay study",
}


def _add_case_options(parser: argparse.ArgumentParser, name: str) -> None:
    g = parser.add_argument_group(f"{name} options (without them: the thesis cases)")
    g.add_argument("--h", type=float, default=None,
                   help="plant convection coefficient [W/(m^2 K)]")
    g.add_argument("--sigma", type=float, default=None, help="plant load [MPa]")
    g.add_argument("--h0f", type=float, default=None, help="estimator initial h [W/(m^2 K)]")
    g.add_argument("--sigma0f", type=float, default=None, help="estimator initial sigma [MPa]")
    g.add_argument("--delay", type=float, default=None,
                   help="pulse start (p3) or conditioning delay (p4, p5) [s]")
    g.add_argument("--duration", type=float, default=None, help="run length [s]")
    add_plant_params_argument(g)
    g.add_argument("--underweighting", type=float, default=None, metavar="BETA",
                   help="the estimator's measurement underweighting beta (default: "
                        "sma_ekf's, 3; 0 = the plain EKF update of the thesis)")
    if name == "p5":
        g.add_argument("--sweep", action="store_true",
                       help="loads 150/200/250 MPa x h 5/15/35 x wrong initial values "
                            "+-20 MPa, +-15 W/(m^2 K) (36 runs)")
    batch.add_batch_arguments(parser)


def add_plant_params_argument(parser: Any) -> None:
    """``--plant-params FILE`` (issue 14): the plant's overrides, see
    :func:`load_plant_overrides`."""
    parser.add_argument("--plant-params", type=str, default=None, metavar="FILE",
                        help="YAML of plant parameter overrides (MODEL.md names, e.g. "
                             "eps_L: 0.0383); the estimator keeps its own (--params)")


def add_arguments_p3(parser: argparse.ArgumentParser) -> None:
    """Options of p3 for ``python -m sma_controller.experiment`` (which adds --out,
    --seed, --params, --no-plots itself)."""
    _add_case_options(parser, "p3")


def add_arguments_p4(parser: argparse.ArgumentParser) -> None:
    """Options of p4 (see :func:`add_arguments_p3`)."""
    _add_case_options(parser, "p4")


def add_arguments_p5(parser: argparse.ArgumentParser) -> None:
    """Options of p5 (see :func:`add_arguments_p3`), plus --sweep."""
    _add_case_options(parser, "p5")


def add_subcommands(subparsers: Any) -> None:
    """Register p3, p4, p5 with all their options on an argparse ``subparsers`` object
    (this module's own command line); each sets ``func(namespace)``."""
    for name in ("p3", "p4", "p5"):
        sp = subparsers.add_parser(name, help=HELP[name], description=HELP[name])
        _add_case_options(sp, name)
        sp.add_argument("--seed", type=int, default=None, help="noise / reference seed")
        sp.add_argument("--out", type=str, default=None, help="output directory")
        sp.add_argument("--no-plots", action="store_true", help="metrics only")
        sp.set_defaults(func=_cli(name))


def _cli(name: str):
    def run(ns: argparse.Namespace) -> dict[str, Any]:
        opts = {k: getattr(ns, k) for k in _CASE_OPTIONS}
        extra = {}
        if ns.plant_params:
            extra["plant_params"] = load_plant_overrides(ns.plant_params)
        extra.update(_estimator_options(ns))
        return RUNNERS[name](out=ns.out, plots=not ns.no_plots,
                             sweep=getattr(ns, "sweep", False), jobs=ns.jobs, dask=ns.dask,
                             **opts, **extra)
    return run


def main(argv: list[str] | None = None) -> int:
    """``python -m sma_controller.experiments.protocols_ekf p3|p4|p5 [options]`` (the same runs as
    ``python -m sma_controller.experiment``, with metrics.json written by run_cases)."""
    ap = argparse.ArgumentParser(prog="python -m sma_controller.experiments.protocols_ekf",
                                 description="Estimator protocols P3-P5 (MODEL.md 10)")
    sub = ap.add_subparsers(dest="protocol", required=True)
    add_subcommands(sub)
    ns = ap.parse_args(argv)
    doc = ns.func(ns)
    return 1 if doc.get("failed_cases") else 0


__all__ = ["CaseSpec", "P0_CORRECT", "P0_WRONG", "THESIS_FIGURES", "add_arguments_p3",
           "add_arguments_p4", "add_arguments_p5", "add_subcommands", "case_dicts",
           "case_metrics", "compare_with_thesis", "load_plant_overrides", "nis_statistics",
           "p3_cases", "p4_cases", "p5_cases", "plot_case", "pulse_schedule", "replace",
           "run_case", "run_cases", "run_one", "run_p3", "run_p4", "run_p5", "sweep_cases"]

if __name__ == "__main__":
    raise SystemExit(main())
