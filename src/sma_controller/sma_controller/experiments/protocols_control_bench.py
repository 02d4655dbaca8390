"""Control benchmark (issue 15): the variable PID, the fixed PID of thesis 6.2 and the ideal
policy against the physical limits, over loads, convections, references, seeds and wires
(no rclpy).

    python -m sma_controller.experiment control-bench --out out/cb            # full grid
    python -m sma_controller.experiment control-bench --quick --out out/cbq   # small grid
    python -m sma_controller.experiment control-bench --wires --out out/cbw   # perturbed wires
    python -m sma_controller.experiment control-bench --summarize --out out/cb  # cache only

**Limits** (:mod:`sma_controller.control.ideal`), per reference step from the controller's own
plant state at the step (a deep copy): the bang-bang time (V_SAT or 0 V until the true
strain reaches r within 1e-4) and the energy of the ideal policy (as fast as bang-bang,
then the coldest hold that keeps the phase at the true load; overshoot allowance up to
9e-4). Every controller is reported as ratios to them: transition / bang-bang, energy /
ideal (per case: the steps after the first, i.e. whole periods of the square wave from a
periodic state, and all steps), and in absolute terms: overshoot, steady error after
settling (mean |eps - r| over the rest of the step), settling time against twice the
bang-bang time (settling band :data:`~sma_controller.experiments.protocols_control.SETTLING_BAND`,
0.1 % strain), peak true T1 against T_MAX, voltage range.

**Grid.** Loads 150 / 200 / 250 MPa, h 5 / 20 / 35 W/(m^2 K), the square reference 1..3 %
(each period starts at 3 %) and random steps uniform in 1..3 %, report seeds
:data:`REPORT_SEEDS` (1-10: measurement noise and the random reference; the tuning used
seeds :data:`TUNING_SEEDS` only). :data:`N_STEPS` steps per run after a conditioning delay
of :data:`DELAY` s at 0 V (the estimator starts from the correct sigma and h, P0 as P3/P4;
P6's 120 s is the thesis protocol, 30 s is enough with correct initial values and keeps
the grid affordable). Step lengths (:func:`step_length`): 100 s at h = 5, 35 s at
h = 20, 25 s at h = 35: the slowest full move at 0 V (an elongation 1 -> 3 %, measured
60 s at h = 5 and 150 MPa, 13 s at h = 20, 7 s at h = 35) fits more than 1.6 times with the
hold after it, so every step is a full transition. The first step starts from the rest
state (5.55 % strain at 200 MPa: a long contraction).

**Wires** (``--wires``): the plant runs a perturbed wire while the controller and the
estimator keep the nominal parameters (thesis Table 4). Without ``--plant-params`` the
set :data:`PERTURBED_WIRES` (documented below); ``--plant-params FILE``: a YAML mapping of
wire name -> {parameter: value} overrides (or one mapping of overrides, one wire).
Issue 14's robustness benchmark (Monte Carlo wire draws) was not on main when this was
written; its draws can be passed the same way.

**Cases and runs.** :func:`cases` returns JSON-able dicts; :func:`run_one` runs one (a
controller on one condition) and returns a JSON-able result; the loop over the cases is
the single line in :func:`run_bench`, so a parallel map (``sma_controller.experiments.batch``) can
take
its place. ``--cache DIR`` (default ``OUT/cache``) keeps one JSON file per case, so a run
can be stopped and resumed, and ``--summarize`` builds the table from the cache alone. A
cached result of the variable PID carries the fingerprint of its tuning
(:func:`tuning_fingerprint`) and is run again when the tuning has changed since; every
cached result also carries the fingerprint of the code that made it
(:func:`code_fingerprint`: the plant model, the estimator, the controllers and this
benchmark), so that a result made before a change of the model or the estimator (e.g.
its default underweighting) is not mixed with newer ones.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from sma_plant.model import DEFAULT_MEMORY, Parameters

from sma_controller.experiments import batch
from sma_controller.experiments import protocols_control as pc

LOADS = (150.0, 200.0, 250.0)  # [MPa]
CONVECTIONS = (5.0, 20.0, 35.0)  # [W/(m^2 K)]
REFERENCES = ("square", "random")
REPORT_SEEDS = tuple(range(1, 11))
TUNING_SEEDS = tuple(range(101, 111))
DELAY = 30.0  # [s]
N_STEPS = 4
CONTROLLERS = ("variable", "fixed", "ideal")
#: "variable": the variable PID with the default tuning (protocols_control.DEFAULT_TUNING,
#: "trim_contract_hold" since session 10); "limits": with ``--tuning limits`` (the defaults
#: before, protocols_control.LIMITS)
#: "thesis": the variable PID with ``--tuning thesis`` (thesis 9.1, MODEL.md 9)
#: "recovery": the variable PID with ``--tuning recovery`` (protocols_control.RECOVERY)
#: "adaptive": the variable PID with the "limits" tuning (the default when it was measured,
#: README) reading the estimator with the transformation-temperature corrections
#: :data:`ADAPTIVE_CORRECTIONS` (issue 14; strain only)
#: "trim": the variable PID with ``--tuning trim`` (protocols_control.TRIM)
#: "trim_only": the variable PID with ``--tuning trim_only`` (protocols_control.TRIM_ONLY)
#: "trim_contract": the variable PID with ``--tuning trim_contract``
#: (protocols_control.TRIM_CONTRACT); "trim_contract_hold": ``--tuning trim_contract_hold``
#: (protocols_control.TRIM_CONTRACT_HOLD); "trim_window": ``--tuning trim_window``
#: (protocols_control.TRIM_WINDOW)
ALL_CONTROLLERS = ("variable", "fixed", "ideal", "limits", "thesis", "p6", "recovery", "trim",
                   "trim_only", "trim_contract", "trim_contract_hold", "trim_window", "adaptive")
ADAPTIVE_CORRECTIONS = ("dT_A", "dT_M")
QUICK = {"loads": (200.0,), "convections": (5.0, 35.0), "references": REFERENCES,
         "seeds": (1,), "controllers": ("variable", "fixed", "ideal", "thesis")}

#: perturbed wires (plant only; the controller and the estimator keep thesis Table 4):
#: transformation temperatures 2 degC warmer / colder (batch-to-batch spread of NiTiCu),
#: Clausius-Clapeyron slopes 10 % steeper, resistivities 5 % higher with a 5 % smaller
#: recoverable strain
PERTURBED_WIRES: dict[str, dict[str, float]] = {
    "warm2": {"M_F": 34.08, "M_S": 49.0, "A_S": 51.4, "A_F": 58.6},
    "cold2": {"M_F": 30.08, "M_S": 45.0, "A_S": 47.4, "A_F": 54.6},
    "slopes+10": {"C_A": 8.14, "C_M": 7.37},
    "rho+5_epsL-5": {"rho_A": 1.05e-6, "rho_M": 0.84e-6, "eps_L": 0.03755},
}
WIRE_GRID = {"loads": (200.0,), "convections": CONVECTIONS, "references": REFERENCES,
             "seeds": (1, 2, 3)}

#: targets of issue 15 (variable PID)
TRANSITION_MAX = 1.2
ENERGY_MEDIAN_MAX = 1.10
ENERGY_CASE_MAX = 1.25
ENERGY_MEDIAN_MAX_WIRES = 1.25
OVERSHOOT_MAX = 1e-3
SETTLED_FRACTION_MIN = 0.95
LATE_MAX_S = 10.0


def step_length(h: float) -> float:
    """Step length [s] at convection ``h`` (module docstring): 100 s at h <= 5, 35 s at
    h = 20, 25 s at h >= 35, linear in 1/h in between (the cooling time scales with the
    thermal resistance to the ambient)."""
    if h <= 5.0:
        return 100.0
    if h >= 35.0:
        return 25.0
    if h <= 20.0:
        w = (1.0 / h - 1.0 / 20.0) / (1.0 / 5.0 - 1.0 / 20.0)
        return 35.0 + w * (100.0 - 35.0)
    w = (1.0 / h - 1.0 / 35.0) / (1.0 / 20.0 - 1.0 / 35.0)
    return 25.0 + w * 10.0


def make_reference(kind: str, h: float, seed: int, delay: float = DELAY):
    """The case's reference: square 1..3 % with half-periods of :func:`step_length`, or
    random steps of that length (seed ``seed``)."""
    from sma_controller.control.reference import RandomSteps, Square

    L = step_length(h)
    if kind == "square":
        return Square(period=2.0 * L, time_high=L, low=pc.LOW, high=pc.HIGH, delay=delay)
    if kind == "random":
        return RandomSteps(step_length=L, low=pc.LOW, high=pc.HIGH, delay=delay, seed=seed)
    raise ValueError(f"reference: square or random, got {kind!r}")


def cases(loads=LOADS, convections=CONVECTIONS, references=REFERENCES,
          seeds=REPORT_SEEDS, controllers=CONTROLLERS,
          wires: dict[str, dict[str, float]] | None = None,
          n_steps: int = N_STEPS, delay: float = DELAY,
          memory: str = DEFAULT_MEMORY) -> list[dict[str, Any]]:
    """The grid as JSON-able case dicts, seeds outermost (a partial run covers every
    condition with the first seeds). ``wires``: name -> plant parameter overrides (None:
    the nominal wire only)."""
    out = []
    wire_items = list((wires or {"nominal": {}}).items())
    for seed in seeds:
        for wire, over in wire_items:
            for sigma in loads:
                for h in convections:
                    for ref in references:
                        for c in controllers:
                            out.append({"controller": c, "reference": ref,
                                        "sigma": float(sigma), "h": float(h),
                                        "seed": int(seed), "wire": wire,
                                        "plant_overrides": dict(over),
                                        "n_steps": int(n_steps), "delay": float(delay),
                                        "memory": str(memory)})
    return out


def case_key(case: dict[str, Any]) -> str:
    """A file-name key of ``case`` (stable hash of its JSON)."""
    text = json.dumps(case, sort_keys=True)
    h = hashlib.sha1(text.encode()).hexdigest()[:10]
    return (f"{case['controller']}_{case['reference']}_s{case['sigma']:g}_h{case['h']:g}_"
            f"seed{case['seed']}_{case['wire']}_{h}")


def _kind_and_tuning(controller: str) -> tuple[str, str]:
    if controller in pc.TUNINGS:  # the variable PID with that --tuning (thesis, p6, ...)
        return "variable", controller
    if controller == "adaptive":
        return "variable", "limits"
    return controller, pc.DEFAULT_TUNING


def tuning_fingerprint(controller: str) -> str | None:
    """A short hash of the variable PID's gains, options and zone selector arguments of
    ``controller`` ("variable", "adaptive" or a tuning of ``protocols_control.TUNINGS``;
    None for the others): a cached result made with other values (the library defaults
    changed since) is not reused."""
    kind, tuning = _kind_and_tuning(controller)
    if kind != "variable":
        return None
    kw = pc.tuning_kwargs(tuning)
    doc = {"gains": kw["gains"].to_dict(), "options": kw["options"].to_dict(),
           "zone_selector": kw["zone_selector"]}
    return hashlib.sha1(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:10]


#: the packages and modules whose source determines a control-bench result
_CODE_MODULES = ("sma_plant.model", "sma_ekf.filter", "sma_controller.control",
                 "sma_controller.experiments.protocols_control",
                 "sma_controller.experiments.protocols_control_bench",
                 "sma_controller.experiments.loop")
_CODE_FP: str | None = None


def code_fingerprint() -> str:
    """A short hash of the Python source of :data:`_CODE_MODULES` (every ``.py`` file of a
    package, in path order), computed once per process: a cached result made by other
    code is not reused."""
    global _CODE_FP
    if _CODE_FP is None:
        import importlib

        sha = hashlib.sha1()
        for name in _CODE_MODULES:
            mod = importlib.import_module(name)
            root = Path(mod.__file__).resolve()
            files = sorted(root.parent.rglob("*.py")) if root.name == "__init__.py" else [root]
            for path in files:
                if "__pycache__" in path.parts:
                    continue
                sha.update(str(path.relative_to(root.parent.parent)).encode())
                sha.update(path.read_bytes())
        _CODE_FP = sha.hexdigest()[:10]
    return _CODE_FP


def cached(case: dict[str, Any]) -> dict[str, Any] | None:
    """The cached result of ``case`` (its ``cache`` directory), or None when there is none
    or it was made with another tuning (:func:`tuning_fingerprint`) or other code
    (:func:`code_fingerprint`)."""
    cache = case.get("cache")
    if not cache:
        return None
    f = Path(cache) / f"{case_key({k: v for k, v in case.items() if k != 'cache'})}.json"
    if not f.exists():
        return None
    res = json.loads(f.read_text())
    if res.get("tuning_fingerprint") != tuning_fingerprint(case["controller"]):
        return None
    if res.get("code_fingerprint") != code_fingerprint():
        return None
    return res


def run_one(case: dict[str, Any]) -> dict[str, Any]:
    """One controller on one condition (a case of :func:`cases`); a JSON-able result: the
    case, per step the ratios to the limits and the absolute figures, per run the energy
    ratios and the limits checks. If the case has a ``cache`` directory and a result for
    it is there (:func:`cached`: made with the same tuning), that result is returned
    (and a new one is written there)."""
    cache = case.get("cache")
    key = case_key({k: v for k, v in case.items() if k != "cache"})
    hit = cached(case)
    if hit is not None:
        return hit
    t0 = time.perf_counter()
    p = Parameters.thesis()
    over = case.get("plant_overrides") or {}
    plant_p = Parameters.from_dict(over, base=p) if over else None
    kind, tuning = _kind_and_tuning(case["controller"])
    kw = pc.tuning_kwargs(tuning) if kind == "variable" else {}
    ref = make_reference(case["reference"], case["h"], case["seed"], case["delay"])
    duration = case["delay"] + case["n_steps"] * step_length(case["h"])
    # the ideal policy's own run is its own limit (the same policy from the same states,
    # tested in test_ideal): its per-step limits are not recomputed
    run = pc.run_controller(kind, ref, case["h"], duration, p, case["seed"],
                            sigma=case["sigma"], ideal=kind != "ideal",
                            estimator="ekf" if kind == "variable" else "truth",
                            plant_params=plant_p,
                            memory=case.get("memory", DEFAULT_MEMORY), record="metrics",
                            adapt=(ADAPTIVE_CORRECTIONS if case["controller"] == "adaptive"
                                   else ()), **kw)
    m = pc.controller_metrics(run, case["delay"], p, kw.get("gains"))
    if kind == "ideal":
        for s in m["steps"]:
            s.update(ideal_energy_J=s["energy_J"], energy_ratio=1.0, beats_ideal=False,
                     ideal_overshoot_delta=None)
    steps = [{k: s.get(k) for k in (
        "t_start_s", "reference", "strain_start", "direction", "bang_bang_s",
        "transition_s", "transition_ratio", "settling_time_s", "settling_late_s",
        "overshoot", "steady_error", "energy_J", "ideal_energy_J", "energy_ratio",
        "ideal_overshoot_delta", "beats_ideal")} for s in m["steps"]]
    e_all = sum(s["energy_J"] for s in steps)
    i_all = sum(s["ideal_energy_J"] for s in steps)
    e_per = sum(s["energy_J"] for s in steps[1:])
    i_per = sum(s["ideal_energy_J"] for s in steps[1:])
    res = {"case": {k: v for k, v in case.items() if k != "cache"}, "key": key,
           "tuning": tuning if kind == "variable" else None,
           "tuning_fingerprint": tuning_fingerprint(case["controller"]),
           "code_fingerprint": code_fingerprint(),
           "steps": steps, "energy_J": e_all, "ideal_energy_J": i_all,
           "energy_ratio_all": e_all / i_all if i_all > 0 else None,
           "energy_ratio_periodic": e_per / i_per if i_per > 0 else None,
           "peak_T1": m["peak_T1"], "est_T1_max": m["est_T1_max"], "t_max": m["t_max"],
           "voltage_min": m["voltage_min"], "voltage_max": m["voltage_max"],
           "beats_ideal_steps": m["beats_ideal_steps"],
           "wall_time_s": time.perf_counter() - t0}
    if cache:
        Path(cache).mkdir(parents=True, exist_ok=True)
        (Path(cache) / f"{key}.json").write_text(json.dumps(_jsonable(res)) + "\n")
    return _jsonable(res)


def _jsonable(x: Any) -> Any:
    from sma_controller.experiments.runner import jsonable

    return jsonable(x)


# --------------------------------------------------------------------------------------
# Summary


def _q(values: list[float], q: float) -> float | None:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.quantile(v, q)) if v else None


def summarize(results: list[dict[str, Any]], v_sat: float = 1.0) -> dict[str, Any]:
    """Per controller and condition (wire, load, h, reference) and per controller overall:
    the ratio distributions, the absolute figures and the verdict on each target."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in results:
        if r.get("failed"):  # an error record of sma_controller.experiments.batch
            continue
        c = r["case"]
        groups.setdefault((c["controller"], c["wire"], c["sigma"], c["h"], c["reference"]),
                          []).append(r)
        groups.setdefault((c["controller"], c["wire"], "all", "all", "all"), []).append(r)
    rows = []
    for (ctl, wire, sigma, h, ref), rs in sorted(groups.items(), key=lambda kv: str(kv[0])):
        steps = [s for r in rs for s in r["steps"]]
        tr = [s["transition_ratio"] for s in steps]
        unreached = sum(s["transition_s"] is None for s in steps)
        e_per = [r["energy_ratio_periodic"] for r in rs]
        e_all = [r["energy_ratio_all"] for r in rs]
        late = [s["settling_late_s"] for s in steps]
        in_time = sum(x is not None and x <= 1e-9 for x in late)
        unsettled = sum(s["settling_time_s"] is None for s in steps)
        late_max = max((x for x in late if x is not None), default=None)
        over = max((s["overshoot"] for s in steps), default=0.0)
        sse = [s["steady_error"] for s in steps if s["steady_error"] is not None]
        t1 = max(r["peak_T1"] for r in rs)
        vmin = min(r["voltage_min"] for r in rs)
        vmax = max(r["voltage_max"] for r in rs)
        n = len(steps)
        wires = all(r["case"]["wire"] != "nominal" for r in rs)
        e_med_max = ENERGY_MEDIAN_MAX_WIRES if wires else ENERGY_MEDIAN_MAX
        e_case_max = ENERGY_MEDIAN_MAX_WIRES if wires else ENERGY_CASE_MAX
        row = {
            "controller": ctl, "wire": wire, "sigma": sigma, "h": h, "reference": ref,
            "runs": len(rs), "steps": n,
            "transition_ratio": {"median": _q(tr, 0.5), "p95": _q(tr, 0.95),
                                 "max": _q(tr, 1.0), "unreached": unreached},
            "energy_ratio_periodic": {"median": _q(e_per, 0.5), "max": _q(e_per, 1.0),
                                      "min": _q(e_per, 0.0)},
            "energy_ratio_all": {"median": _q(e_all, 0.5), "max": _q(e_all, 1.0)},
            "settled_in_2bb_fraction": in_time / n if n else None,
            "unsettled_steps": unsettled, "settling_late_max_s": late_max,
            "overshoot_max": over,
            "steady_error_max": max(sse) if sse else None,
            "steady_error_median": _q(sse, 0.5),
            "peak_T1": t1, "voltage_min": vmin, "voltage_max": vmax,
            "beats_ideal_steps": sum(r["beats_ideal_steps"] for r in rs),
        }
        trm = row["transition_ratio"]["max"]
        em, ex = row["energy_ratio_periodic"]["median"], row["energy_ratio_periodic"]["max"]
        row["targets"] = {
            "transition": trm is not None and trm <= TRANSITION_MAX and unreached == 0,
            "energy_median": em is not None and em <= e_med_max,
            "energy_max": ex is not None and ex <= e_case_max,
            "overshoot": over <= OVERSHOOT_MAX,
            "settled_in_time": (row["settled_in_2bb_fraction"] or 0.0) >= SETTLED_FRACTION_MIN,
            "never_10s_late": unsettled == 0 and (late_max is None or late_max <= LATE_MAX_S),
            "T1_below_t_max": t1 <= rs[0]["t_max"],
            "voltage_in_range": vmin >= 0.0 and vmax <= v_sat,
        }
        rows.append(row)
    return {"rows": rows,
            "thresholds": {"transition_max": TRANSITION_MAX,
                           "energy_median_max": ENERGY_MEDIAN_MAX,
                           "energy_case_max": ENERGY_CASE_MAX,
                           "energy_max_wires": ENERGY_MEDIAN_MAX_WIRES,
                           "overshoot_max": OVERSHOOT_MAX,
                           "settled_fraction_min": SETTLED_FRACTION_MIN,
                           "late_max_s": LATE_MAX_S, "settling_band": pc.SETTLING_BAND,
                           "settling_bb_factor": pc.SETTLING_BB_FACTOR}}


def _f(x: Any, spec: str = ".3f") -> str:
    return "-" if x is None else format(x, spec)


def table(summary: dict[str, Any], overall_only: bool = False) -> str:
    """The summary as a Markdown table (one row per controller and condition)."""
    head = ("| controller | wire | load MPa | h | reference | runs/steps | transition/bb "
            "median/max | energy/ideal per period median/max | settled in 2 bb | late max s "
            "| overshoot max | steady err median/max | T1 max | targets failed |")
    lines = [head, "|" + "---|" * 14]
    for r in summary["rows"]:
        if overall_only and r["sigma"] != "all":
            continue
        tr, ep = r["transition_ratio"], r["energy_ratio_periodic"]
        failed = [k for k, ok in r["targets"].items() if not ok]
        lines.append(
            f"| {r['controller']} | {r['wire']} | {r['sigma']} | {r['h']} | {r['reference']} "
            f"| {r['runs']}/{r['steps']} | {_f(tr['median'])} / {_f(tr['max'])}"
            + (f" ({tr['unreached']} unreached)" if tr["unreached"] else "")
            + f" | {_f(ep['median'])} / {_f(ep['max'])} "
            f"| {_f(100 * r['settled_in_2bb_fraction'], '.0f')} %"
            + (f" ({r['unsettled_steps']} unsettled)" if r["unsettled_steps"] else "")
            + f" | {_f(r['settling_late_max_s'], '.1f')} | {_f(r['overshoot_max'], '.5f')} "
            f"| {_f(r['steady_error_median'], '.1e')} / {_f(r['steady_error_max'], '.1e')} "
            f"| {_f(r['peak_T1'], '.1f')} | {', '.join(failed) or 'none'} |")
    return "\n".join(lines)


def plot(results: list[dict[str, Any]], out: Path, name: str = "control_bench.png") -> str:
    """Ratio distributions per condition: transition / bang-bang per step, energy / ideal
    per run (periodic part), settling / bang-bang per step; one box per controller."""
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    ctls = list(dict.fromkeys(r["case"]["controller"] for r in results))
    conds = sorted({(r["case"]["wire"], r["case"]["sigma"], r["case"]["h"],
                     r["case"]["reference"]) for r in results})
    colors = {"variable": "tab:red", "fixed": "tab:blue", "ideal": "tab:green",
              "thesis": "tab:orange", "p6": "tab:purple", "recovery": "tab:brown",
              "trim": "tab:olive", "trim_only": "tab:pink",
              "trim_contract": "tab:gray", "trim_contract_hold": "black",
              "trim_window": "tab:blue",
              "adaptive": "tab:cyan", "limits": "darkred"}
    fig, axs = plt.subplots(3, 1, figsize=(max(10, 0.9 * len(conds) * len(ctls) / 2), 11),
                            sharex=True)
    width = 0.8 / max(1, len(ctls))
    for j, c in enumerate(ctls):
        tr, en, st = [], [], []
        for cond in conds:
            rs = [r for r in results if r["case"]["controller"] == c
                  and (r["case"]["wire"], r["case"]["sigma"], r["case"]["h"],
                       r["case"]["reference"]) == cond]
            steps = [s for r in rs for s in r["steps"]]
            tr.append([s["transition_ratio"] for s in steps if s["transition_ratio"]]
                      or [math.nan])
            en.append([r["energy_ratio_periodic"] for r in rs
                       if r["energy_ratio_periodic"]] or [math.nan])
            st.append([(s["settling_time_s"] if s["settling_time_s"] is not None else
                        float("inf")) / s["bang_bang_s"] for s in steps
                       if s["bang_bang_s"]] or [math.nan])
        pos = np.arange(len(conds)) + (j - (len(ctls) - 1) / 2) * width
        for ax, data in zip(axs, (tr, en, st)):
            data = [np.clip(np.asarray(d, float), 0, 6) for d in data]
            bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                            showfliers=True, flierprops={"markersize": 3})
            for b in bp["boxes"]:
                b.set_facecolor(colors.get(c, "0.6"))
                b.set_alpha(0.6)
        axs[0].plot([], [], color=colors.get(c, "0.6"), lw=6, alpha=0.6, label=c)
    axs[0].axhline(TRANSITION_MAX, color="k", ls="--", lw=0.8)
    axs[0].set_ylabel("transition / bang-bang")
    axs[1].axhline(ENERGY_MEDIAN_MAX, color="k", ls="--", lw=0.8)
    axs[1].axhline(ENERGY_CASE_MAX, color="k", ls=":", lw=0.8)
    axs[1].axhline(1.0, color="tab:green", lw=0.6)
    axs[1].set_ylabel("energy / ideal (per period)")
    axs[2].axhline(pc.SETTLING_BB_FACTOR, color="k", ls="--", lw=0.8)
    axs[2].set_ylabel("settling / bang-bang (clipped at 6)")
    axs[2].set_xticks(range(len(conds)),
                      [f"{w if w != 'nominal' else ''}\n{s:g} MPa\nh {h:g}\n{ref}"
                       for w, s, h, ref in conds], fontsize=7)
    for ax in axs:
        ax.grid(True, alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8, ncol=len(ctls))
    fig.suptitle("control benchmark: ratios to the physical limits per condition "
                 f"(band {pc.SETTLING_BAND:g})")
    fig.tight_layout()
    f = out / name
    fig.savefig(f, dpi=80)
    plt.close(fig)
    return f.name


# --------------------------------------------------------------------------------------
# The protocol


def load_wires(path: str | None) -> dict[str, dict[str, float]]:
    """``--plant-params``: YAML name -> overrides, or one mapping of overrides (name
    "custom"); None: :data:`PERTURBED_WIRES`. Unknown parameter names are refused."""
    if not path:
        return dict(PERTURBED_WIRES)
    import yaml

    doc = yaml.safe_load(Path(path).read_text())
    if not isinstance(doc, dict) or not doc:
        raise SystemExit(f"--plant-params {path}: expected a YAML mapping")
    if all(isinstance(v, dict) for v in doc.values()):
        wires = {str(k): {str(a): float(b) for a, b in v.items()} for k, v in doc.items()}
    else:
        wires = {"custom": {str(a): float(b) for a, b in doc.items()}}
    names = set(Parameters.field_names())
    for w, over in wires.items():
        bad = sorted(set(over) - names)
        if bad:
            raise SystemExit(f"--plant-params {path}: wire {w}: unknown parameter(s) {bad}")
        Parameters.from_dict(over, base=Parameters.thesis())  # validated
    return wires


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


def _ints(text: str) -> tuple[int, ...]:
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if "-" in part:
            a, b = part.split("-")
            out.extend(range(int(a), int(b) + 1))
        elif part:
            out.append(int(part))
    return tuple(out)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("control-bench")
    g.add_argument("--quick", action="store_true",
                   help="small grid: 200 MPa, h 5 and 35, both references, seed 1, "
                        "variable, fixed, ideal and the thesis preset")
    g.add_argument("--wires", action="store_true",
                   help="perturbed wires (PERTURBED_WIRES or --plant-params) on 200 MPa, "
                        "h 5/20/35, both references, seeds 1-3")
    g.add_argument("--plant-params", default=None,
                   help="YAML of plant parameter overrides: name -> {param: value}, or "
                        "one mapping (implies --wires)")
    g.add_argument("--loads", type=_floats, default=None, help="MPa, comma-separated")
    g.add_argument("--convections", type=_floats, default=None,
                   help="W/(m^2 K), comma-separated")
    g.add_argument("--references", default=None, help="square,random")
    g.add_argument("--seeds", type=_ints, default=None, help="e.g. 1-10 or 101,102")
    g.add_argument("--controllers", default=None,
                   help="comma-separated subset of " + ",".join(ALL_CONTROLLERS)
                        + " (thesis: the variable PID with --tuning thesis; p6: the "
                          "P6 tuning of issue 5)")
    g.add_argument("--steps", type=int, default=N_STEPS, help="steps per run")
    g.add_argument("--bench-delay", type=float, default=DELAY,
                   help="conditioning delay at 0 V [s]")
    g.add_argument("--cache", type=Path, default=None,
                   help="per-case result cache (default OUT/cache); resumable")
    g.add_argument("--summarize", action="store_true",
                   help="no runs: summarise the cached results of the grid")
    batch.add_batch_arguments(parser)


def bench_cases(args) -> list[dict[str, Any]]:
    """The case list of the command line (module docstring)."""
    wires = None
    grid: dict[str, Any] = {"loads": LOADS, "convections": CONVECTIONS,
                            "references": REFERENCES, "seeds": REPORT_SEEDS,
                            "controllers": CONTROLLERS}
    if args.quick:
        grid.update(QUICK)
    if args.wires or args.plant_params:
        wires = load_wires(args.plant_params)
        grid.update(WIRE_GRID)
    if args.loads:
        grid["loads"] = args.loads
    if args.convections:
        grid["convections"] = args.convections
    if args.references:
        grid["references"] = tuple(x.strip() for x in args.references.split(","))
    if args.seeds:
        grid["seeds"] = args.seeds
    if args.controllers:
        grid["controllers"] = tuple(x.strip() for x in args.controllers.split(","))
    bad = [c for c in grid["controllers"] if c not in ALL_CONTROLLERS]
    if bad:
        raise SystemExit(f"control-bench: unknown controller(s) {bad}")
    cs = cases(grid["loads"], grid["convections"], grid["references"], grid["seeds"],
               grid["controllers"], wires, args.steps, args.bench_delay,
               getattr(args, "memory", DEFAULT_MEMORY))
    cache = str(args.cache or (args.out / "cache"))
    for c in cs:
        c["cache"] = cache
    return cs


def run_bench(cs: list[dict[str, Any]], jobs: int | None = 1,
              dask: str | None = None) -> list[dict[str, Any]]:
    """Every case through :func:`run_one` with :func:`sma_controller.experiments.batch.run_cases`
    (``jobs`` processes or the Dask scheduler ``dask``; the same results either way)."""
    return batch.run_cases(run_one, cs, jobs=jobs, dask=dask, label="control-bench")


def run(args) -> dict[str, Any]:
    """control-bench (module docstring)."""
    cs = bench_cases(args)
    if args.summarize:
        done = [r for r in (cached(c) for c in cs) if r is not None]
        results = done
        failed = []
        print(f"control-bench: {len(done)} of {len(cs)} cases in the cache", flush=True)
    else:
        print(f"control-bench: {len(cs)} cases", flush=True)
        done = run_bench(cs, getattr(args, "jobs", 1), getattr(args, "dask", None))
        failed = batch.failures(done)
        results = [r for r in done if not batch.is_failure(r)]
    summary = summarize(results, args.parameters.V_SAT)
    text = table(summary)
    (args.out / "summary.md").write_text(text + "\n")
    print(text, flush=True)
    doc = {"cases_total": len(cs), "cases_done": len(results), "summary": summary,
           "report_seeds": sorted({c["seed"] for c in cs}),
           "tuning_seeds": list(TUNING_SEEDS),
           "step_length_s": {str(h): step_length(h) for h in sorted({c["h"] for c in cs})},
           "results": results, "failed_cases": failed}
    if args.plots and results:
        doc["figure"] = plot(results, args.out)
    return doc
