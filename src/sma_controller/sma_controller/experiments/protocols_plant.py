"""Protocols P1 and P2 of MODEL.md section 10 (thesis 5.4.1 and 5.4.4): the plant alone.

Run through the experiment runner::

    python -m sma_controller.experiment p1 --out results/p1
    python -m sma_controller.experiment p2 --out results/p2

Definitions used in the metrics (units of MODEL.md section 1; strain as a fraction):

* transformation *onset* / *completion*: T1 at the first sample where xi has left its
  initial value (xi < 1 - 1e-9 on heating, xi > 1e-9 on cooling) / where it reached the
  end value (xi <= 1e-9 on heating, xi >= 1 - 1e-9 on cooling); these are compared with
  the windows of MODEL.md sections 2 and 5 (``expected``);
* transformation *start* / *finish* (the practical ones): T1 at the first sample where
  xi crosses 0.99 / 0.01 on heating, and 0.01 / 0.99 on cooling;
* P2 *heating time*: from switching the voltage on until T1 >= A_F + sigma/C_A + margin
  (margin 4 degC, thesis 5.4.4), when the voltage is switched off;
* P2 *cooling time*: from switching off until the (true) strain is back to 95 % of the
  recovered strain: eps >= eps_min + 0.95 (eps_rest - eps_min), eps_rest the strain of the
  initial rest state, eps_min the smallest strain of the run;
* energies [J] from the plant's ledger (electrical = integral of V^2/R_el).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np

from sma_plant.model import DEFAULT_MEMORY, Actuator, Parameters

DT = 0.005  # the plant's sample time [s] (MODEL.md section 2)

FIELDS = ("t", "voltage", "T1", "T2", "xi_s", "xi_t", "xi", "strain", "strain_measured",
          "power", "zone", "r_el")


class Recorder:
    """Samples of an Actuator run as numpy arrays (one row per 5 ms step)."""

    def __init__(self, act: Actuator) -> None:
        self.act = act
        self.rows: list[tuple[float, ...]] = []
        self._add(act.state)

    def _add(self, s) -> None:
        self.rows.append(tuple(float(getattr(s, f)) for f in FIELDS))

    def step(self, voltage: float):
        s = self.act.step(voltage, DT)
        self._add(s)
        return s

    def arrays(self) -> dict[str, np.ndarray]:
        a = np.asarray(self.rows)
        return {f: a[:, i] for i, f in enumerate(FIELDS)}


def _first(mask: np.ndarray, start: int = 0) -> int | None:
    idx = np.flatnonzero(mask[start:])
    return int(idx[0]) + start if idx.size else None


def _event(d: dict[str, np.ndarray], i: int | None) -> dict[str, float] | None:
    if i is None:
        return None
    return {"T1": float(d["T1"][i]), "t": round(float(d["t"][i]), 6)}


def expected_windows(p: Parameters, sigma: float) -> dict[str, Any]:
    """Where MODEL.md puts the transformations at load ``sigma`` [degC]."""
    a_start, a_finish = p.austenite_window(sigma)
    if sigma >= p.sigma_F_cr:
        m = (p.M_S + (sigma - p.sigma_S_cr) / p.C_M, p.M_S + (sigma - p.sigma_F_cr) / p.C_M)
        law = "zone 2 (stress-induced martensite)"
    elif sigma > p.sigma_S_cr:
        m = (p.M_S + (sigma - p.sigma_S_cr) / p.C_M, p.M_F)
        law = "zone 2 down to M_S, then 5''' (thermal martensite) to M_F"
    else:
        m = (p.M_S, p.M_F)
        law = "zone 3 (thermal martensite)"
    return {"heating_onset_T1": a_start, "heating_completion_T1": a_finish,
            "cooling_onset_T1": m[0], "cooling_completion_T1": m[1], "cooling_law": law}


# ---- P1 -----------------------------------------------------------------------------------


def add_arguments_p1(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("P1 (thesis 5.4.1)")
    g.add_argument("--sigma", type=float, default=200.0, help="load [MPa]")
    g.add_argument("--h", type=float, default=15.0, help="convection [W/(m^2 K)]")
    g.add_argument("--voltage", type=float, default=0.8, help="step voltage [V]")
    g.add_argument("--heat-time", type=float, default=100.0, help="step duration [s]")
    g.add_argument("--duration", type=float, default=300.0,
                   help="total simulated time [s] (heating + cooling)")
    g.add_argument("--naked", action="store_true", help="wire without the coating")
    g.add_argument("--no-noise", action="store_true", help="no measurement noise")


def _memory(args) -> str:
    """The runner's ``--memory`` rule (MODEL.md 6); the default when called without it."""
    return getattr(args, "memory", DEFAULT_MEMORY)


def run_p1(args) -> dict[str, Any]:
    """P1 model cycle: a voltage step, then cooling; full austenite and back."""
    p: Parameters = args.parameters
    if args.duration < args.heat_time:
        raise SystemExit("--duration must be >= --heat-time")
    act = Actuator(p, sigma=args.sigma, h=args.h, coated=not args.naked,
                   t_inf=p.T_inf, noise=not args.no_noise, noise_seed=args.seed,
                   memory=_memory(args))
    rec = Recorder(act)
    n_heat, n = round(args.heat_time / DT), round(args.duration / DT)
    for k in range(n):
        rec.step(args.voltage if k < n_heat else 0.0)
    d = rec.arrays()
    xi = d["xi"]
    off = n_heat  # index of the sample where the voltage goes off
    heat = {
        "onset": _event(d, _first(xi < 1.0 - 1e-9)),
        "start_xi_0.99": _event(d, _first(xi < 0.99)),
        "finish_xi_0.01": _event(d, _first(xi < 0.01)),
        "completion": _event(d, _first(xi <= 1e-9)),
    }
    i_low = _first(xi <= 1e-9)
    c0 = max(off, i_low) if i_low is not None else off
    cool = {
        "onset": _event(d, _first(xi > 1e-9, c0)),
        "start_xi_0.01": _event(d, _first(xi > 0.01, c0)),
        "finish_xi_0.99": _event(d, _first(xi > 0.99, c0)),
        "completion": _event(d, _first(xi >= 1.0 - 1e-9, c0)),
    }
    e = act.energy
    stored = act.stored_heat()
    i1, i2 = int(np.argmax(d["T1"])), int(np.argmax(d["T2"]))
    metrics = {
        "peak_T1": {"value": float(d["T1"][i1]), "t": round(float(d["t"][i1]), 6)},
        "peak_T2": ({"value": float(d["T2"][i2]), "t": round(float(d["t"][i2]), 6)}
                    if act.coated else None),
        "strain": {"min": float(d["strain"].min()), "max": float(d["strain"].max()),
                   "initial": float(d["strain"][0]), "final": float(d["strain"][-1]),
                   "measured_min": float(d["strain_measured"].min()),
                   "measured_max": float(d["strain_measured"].max())},
        "heating": heat,
        "cooling": cool,
        "expected": expected_windows(p, args.sigma),
        "full_austenite_reached": bool(xi.min() <= 1e-9),
        "back_to_full_martensite": bool(xi[-1] >= 1.0 - 1e-9 and i_low is not None),
        "final": {"T1": float(d["T1"][-1]), "T2": float(d["T2"][-1]), "xi": float(xi[-1])},
        "energy_J": {"electrical": e.electrical, "to_ambient": e.to_ambient,
                     "latent": e.latent, "stored_change": stored,
                     "balance_residual_rel": (e.electrical - (e.to_ambient + stored - e.latent))
                     / e.electrical if e.electrical > 0 else None},
        "definitions": "see sma_controller.experiments.protocols_plant module docstring",
        "thesis": {"numbers": None,
                   "note": "thesis 5.4.1 gives the protocol (0.8 V for 100 s) and a figure "
                           "against the real wire, no numbers"},
        "seeds": {"noise": args.seed if not args.no_noise else None},
    }
    if args.plots:
        _plot_p1(args, d, off, metrics)
    return metrics


def _plot_p1(args, d, off, metrics) -> None:
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    ex = metrics["expected"]
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(d["T1"][: off + 1], 100 * d["strain"][: off + 1], color="tab:red", label="heating")
    ax.plot(d["T1"][off:], 100 * d["strain"][off:], color="tab:blue", label="cooling")
    for key, ls in (("heating_onset_T1", ":"), ("heating_completion_T1", ":"),
                    ("cooling_onset_T1", "--"), ("cooling_completion_T1", "--")):
        ax.axvline(ex[key], color="grey", ls=ls, lw=0.8)
    ax.set_xlabel("wire temperature T1 [degC]")
    ax.set_ylabel("strain [%]")
    ax.set_title(f"P1 strain-temperature loop, {args.sigma:g} MPa, h = {args.h:g}, "
                 f"{args.voltage:g} V for {args.heat_time:g} s")
    ax.legend(title="dotted/dashed: MODEL.md windows", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out / "p1_strain_temperature.png", dpi=120)
    plt.close(fig)

    fig, axs = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    t = d["t"]
    axs[0].plot(t, d["T1"], label="T1 wire")
    if metrics["peak_T2"] is not None:
        axs[0].plot(t, d["T2"], label="T2 coating")
    axs[0].set_ylabel("temperature [degC]")
    axs[1].plot(t, 100 * d["strain_measured"], color="0.7", lw=0.5, label="measured")
    axs[1].plot(t, 100 * d["strain"], color="k", label="true")
    axs[1].set_ylabel("strain [%]")
    axs[2].plot(t, d["xi"], label="xi")
    axs[2].plot(t, d["xi_s"], ls="--", label="xi_s")
    axs[2].plot(t, d["xi_t"], ls=":", label="xi_t")
    axs[2].set_ylabel("martensite fraction")
    axs[3].plot(t, d["power"], color="tab:orange", label="power")
    axs[3].set_ylabel("electrical power [W]")
    axs[3].set_xlabel("time [s]")
    for a in axs:
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="best")
    fig.suptitle("P1 model cycle")
    fig.tight_layout()
    fig.savefig(args.out / "p1_time.png", dpi=120)
    plt.close(fig)


# ---- P2 -----------------------------------------------------------------------------------


def add_arguments_p2(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("P2 (thesis 5.4.4)")
    g.add_argument("--sigma", type=float, default=200.0, help="load [MPa]")
    g.add_argument("--h-values", type=float, nargs="+", default=[20.0, 5.0],
                   help="convection coefficients [W/(m^2 K)]")
    g.add_argument("--voltage", type=float, default=1.0,
                   help="heating voltage [V] (the thesis does not state it: V_SAT)")
    g.add_argument("--margin", type=float, default=4.0,
                   help="target T1 = A_F + sigma/C_A + margin [degC]")
    g.add_argument("--recovery", type=float, default=0.95,
                   help="strain recovery fraction that ends the cooling time")
    g.add_argument("--max-heat", type=float, default=600.0, help="heating limit [s]")
    g.add_argument("--max-cool", type=float, default=3000.0, help="cooling limit [s]")
    g.add_argument("--tail", type=float, default=10.0,
                   help="simulated time kept after the recovery, for the plots [s]")
    g.add_argument("--early", type=float, default=2.0,
                   help="window for the initial cooling rate [s]")
    g.add_argument("--no-noise", action="store_true", help="no measurement noise")


def _p2_case(args, p: Parameters, h: float, coated: bool, seed: int) -> tuple[dict, dict]:
    act = Actuator(p, sigma=args.sigma, h=h, coated=coated, t_inf=p.T_inf,
                   noise=not args.no_noise, noise_seed=seed, memory=_memory(args))
    rec = Recorder(act)
    target = p.A_F + args.sigma / p.C_A + args.margin
    eps_rest = act.state.strain
    n_max = round(args.max_heat / DT)
    k = 0
    while act.state.T1 < target and k < n_max:
        rec.step(args.voltage)
        k += 1
    reached = act.state.T1 >= target
    n_heat = k
    e_heat = act.energy.electrical
    t_off = act.state.t
    T1_off, T2_off = act.state.T1, act.state.T2
    # cool until 95 % strain recovery (then a tail for the plots)
    eps_min = min(r[FIELDS.index("strain")] for r in rec.rows)
    t_rec = None
    n_cool = round(args.max_cool / DT)
    n_tail = round(args.tail / DT)
    j, tail_left = 0, None
    while j < n_cool:
        s = rec.step(0.0)
        j += 1
        eps_min = min(eps_min, s.strain)
        if t_rec is None and s.strain >= eps_min + args.recovery * (eps_rest - eps_min):
            t_rec = s.t - t_off
            tail_left = n_tail
        if tail_left is not None:
            if tail_left <= 0:
                break
            tail_left -= 1
    d = rec.arrays()
    after = d["t"] >= t_off - 1e-9
    early = after & (d["t"] <= t_off + args.early + 1e-9)
    i_e = np.flatnonzero(early)[-1]
    out = {
        "wire": "coated" if coated else "naked",
        "h": h,
        "target_T1": target,
        "target_reached": bool(reached),
        "heating_time_s": round(t_off, 6) if reached else None,
        "cooling_time_s": round(t_rec, 6) if t_rec is not None else None,
        "electrical_energy_J": e_heat,
        "mean_heating_power_W": e_heat / t_off if t_off > 0 else None,
        "peak_T1": float(d["T1"].max()),
        "peak_T2": float(d["T2"].max()) if coated else None,
        "T2_at_switch_off": T2_off if coated else None,
        "T1_at_switch_off": T1_off,
        "initial_cooling_rate_K_per_s": float((d["T1"][i_e] - T1_off) / (d["t"][i_e] - t_off))
        if d["t"][i_e] > t_off else None,
        "eps_rest": eps_rest,
        "eps_min": float(d["strain"].min()),
        "recovery_threshold_strain": float(d["strain"].min()
                                           + args.recovery * (eps_rest - d["strain"].min())),
        "steps": {"heating": n_heat, "cooling": j},
        "noise_seed": seed if not args.no_noise else None,
    }
    return out, d


def _ratio(a, b):
    return a / b if a is not None and b not in (None, 0) else None


def run_p2(args) -> dict[str, Any]:
    """P2 coating effect: naked vs coated wire heated to A_F(sigma) + 4 degC, then cooled."""
    p: Parameters = args.parameters
    cases: dict[str, dict[str, Any]] = {}
    traces: dict[str, dict[str, Any]] = {}
    seeds = {}
    for i, h in enumerate(args.h_values):
        key = f"h{h:g}"
        cases[key], traces[key] = {}, {}
        for j, coated in enumerate((False, True)):
            seed = args.seed + 2 * i + j
            wire = "coated" if coated else "naked"
            seeds[f"{key}_{wire}"] = seed if not args.no_noise else None
            cases[key][wire], traces[key][wire] = _p2_case(args, p, h, coated, seed)
        n, c = cases[key]["naked"], cases[key]["coated"]
        cases[key]["coated_vs_naked"] = {
            "heating_time_ratio": _ratio(c["heating_time_s"], n["heating_time_s"]),
            "cooling_time_ratio": _ratio(c["cooling_time_s"], n["cooling_time_s"]),
            "energy_ratio": _ratio(c["electrical_energy_J"], n["electrical_energy_J"]),
            "initial_cooling_rate_ratio": _ratio(c["initial_cooling_rate_K_per_s"],
                                                 n["initial_cooling_rate_K_per_s"]),
        }
    claims = {}
    for key, cs in cases.items():
        n, c = cs["naked"], cs["coated"]
        claims[key] = {
            "coating_slows_heating": _gt(c["heating_time_s"], n["heating_time_s"]),
            "coating_needs_more_electrical_energy": _gt(c["electrical_energy_J"],
                                                         n["electrical_energy_J"]),
            "coating_speeds_initial_cooling": _gt(-_none0(c["initial_cooling_rate_K_per_s"]),
                                                  -_none0(n["initial_cooling_rate_K_per_s"])),
        }
    if len(args.h_values) > 1:
        lo = min(args.h_values)
        claims[f"h{lo:g}_cools_slowest"] = all(
            _gt(cases[f"h{lo:g}"][w]["cooling_time_s"], cases[f"h{h:g}"][w]["cooling_time_s"])
            for w in ("naked", "coated") for h in args.h_values if h != lo)
    metrics = {
        "sigma": args.sigma,
        "voltage": args.voltage,
        "target_T1": p.A_F + args.sigma / p.C_A + args.margin,
        "cases": cases,
        "thesis": {
            "numbers": None,
            "source": "thesis 5.4.4, figures 33-38: no numbers in the text",
            "claims": ["the coating slows the heating", "the coated wire needs more "
                       "electrical power", "the coating greatly helps the initial part of "
                       "the cooling (cool silicone)", "with h = 5 the system cools slowly"],
            "claims_hold_here": claims,
        },
        "definitions": "see sma_controller.experiments.protocols_plant module docstring",
        "seeds": seeds,
    }
    if args.plots:
        _plot_p2(args, traces, cases)
    return metrics


def _none0(v):
    return 0.0 if v is None else v


def _gt(a, b) -> bool | None:
    if a is None or b is None or (isinstance(a, float) and math.isnan(a)):
        return None
    return bool(a > b)


def _plot_p2(args, traces, cases) -> None:
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    for key, tr in traces.items():
        n, c = tr["naked"], tr["coated"]
        fig, axs = plt.subplots(4, 1, figsize=(8, 11), sharex=True)
        axs[0].plot(n["t"], n["T1"], color="tab:blue", label="naked wire T1")
        axs[0].plot(c["t"], c["T1"], color="tab:red", label="coated wire T1")
        axs[0].axhline(cases[key]["naked"]["target_T1"], color="grey", ls=":", lw=0.8,
                       label="A_F(sigma) + 4")
        axs[0].set_ylabel("T1 [degC]")
        axs[1].plot(c["t"], c["T1"], color="tab:blue", label="coated: wire T1")
        axs[1].plot(c["t"], c["T2"], color="tab:red", label="coated: silicone T2")
        axs[1].set_ylabel("temperature [degC]")
        axs[2].plot(n["t"], n["power"], color="tab:blue", label="naked")
        axs[2].plot(c["t"], c["power"], color="tab:red", label="coated")
        axs[2].set_ylabel("electrical power [W]")
        axs[3].plot(n["t"], 100 * n["strain"], color="tab:blue", label="naked")
        axs[3].plot(c["t"], 100 * c["strain"], color="tab:red", label="coated")
        axs[3].set_ylabel("strain [%]")
        axs[3].set_xlabel("time [s]")
        for a in axs:
            a.grid(alpha=0.3)
            a.legend(fontsize=8, loc="best")
        h = cases[key]["naked"]["h"]
        fig.suptitle(f"P2 coating effect, h = {h:g} W/(m^2 K), {args.sigma:g} MPa, "
                     f"{args.voltage:g} V until T1 = A_F(sigma) + {args.margin:g}")
        fig.tight_layout()
        fig.savefig(args.out / f"p2_{key}.png", dpi=120)
        plt.close(fig)
