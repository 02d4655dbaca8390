"""The ``memory`` protocol: why the default transformation memory differs from the thesis.

    python -m sma_controller.experiment memory --out DIR [--seconds 300] [--sigmas 150 200 250]

MODEL.md section 6 (revised, issue 12). For every memory rule (``return_point``, the
default, the thesis's ``zone_entry``, and ``return_point_crossing``, issue 14) it runs, on
the no-noise plant at h = 15:

* the dither table, MODEL.md 6 (a): at each load (150, 200, 250 MPa) and in the middle of
  each window (austenite while heating, stress-induced martensite while cooling after a
  full austenite), ``seconds`` of a constant voltage, of V^2 alternated tick by tick by
  +-10 % and +-50 %, and of a 20 Hz PWM, all of the same mean V^2
  (:func:`sma_plant.model.dither.mid_window_v2`); strain and xi at the end, and the deviation
  from the constant input against its tolerance (2e-4, PWM 5e-4);
* the minor-loop closure, MODEL.md 6 (b): heat (cool) into the window to xi = 0.5,
  reverse for 0.5 s, go on; the strain 3 K past the previous extreme against the
  uninterrupted branch at the same temperature (tolerance 1e-5).

It prints both tables, writes ``memory_dither.png`` and ``memory_loop.png`` and returns
the cases and their results (metrics.json). The work is a list of JSON-able case dicts
(:func:`cases`) and a module-level :func:`run_one` (one case -> one result dict), looped
run by :func:`sma_controller.experiments.batch.run_cases` (``--jobs N``, ``--dask ADDRESS``); a case
that fails is listed in ``failed_cases`` with its arguments and left out of the tables.
"""

from __future__ import annotations

import argparse
from typing import Any

from sma_plant.model.dither import INPUTS, WINDOWS, dither_run, minor_loop
from sma_plant.model import MEMORY_RETURN_POINT, MEMORY_RULES

from sma_controller.experiments import batch

SIGMAS = (150.0, 200.0, 250.0)
H = 15.0
SECONDS = 300.0
LOOP_TOLERANCE = 1e-5


def cases(sigmas: tuple[float, ...] = SIGMAS, seconds: float = SECONDS,
          h: float = H) -> list[dict[str, Any]]:
    """The protocol's work as JSON-able dicts: ``kind`` ``dither`` (sigma [MPa], window,
    input, memory, seconds, h) and ``loop`` (branch, memory, sigma, h)."""
    out: list[dict[str, Any]] = []
    for memory in MEMORY_RULES:
        for sigma in sigmas:
            for window in WINDOWS:
                for kind in INPUTS:
                    out.append({"kind": "dither", "memory": memory, "sigma": float(sigma),
                                "window": window, "input": kind, "seconds": float(seconds),
                                "h": float(h)})
        for branch in ("heating", "cooling"):
            out.append({"kind": "loop", "memory": memory, "branch": branch, "sigma": 200.0,
                        "h": float(h)})
    return out


def run_one(case: dict[str, Any]) -> dict[str, Any]:
    """Run one case of :func:`cases`; returns the case and its figures (JSON-able)."""
    if case["kind"] == "dither":
        r = dither_run(case["sigma"], case["window"], case["input"], case["memory"],
                       case["seconds"], case["h"])
    elif case["kind"] == "loop":
        r = minor_loop(case["branch"], case["memory"], case["sigma"], case["h"])
    else:
        raise ValueError(f"unknown case kind {case['kind']!r}")
    return {"case": dict(case), **r}


def dither_table(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (memory, sigma, window, input): strain, xi, deviation from the
    constant input, its tolerance and whether it holds."""
    const = {(r["case"]["memory"], r["case"]["sigma"], r["case"]["window"]): r["strain"]
             for r in results if r["case"]["kind"] == "dither"
             and r["case"]["input"] == "const"}
    rows = []
    for r in results:
        c = r["case"]
        if c["kind"] != "dither":
            continue
        base = const.get((c["memory"], c["sigma"], c["window"]))
        if base is None:  # the constant input's case failed (failed_cases)
            continue
        dev = abs(r["strain"] - base)
        tol = INPUTS[c["input"]]
        rows.append({"memory": c["memory"], "sigma": c["sigma"], "window": c["window"],
                     "input": c["input"], "strain": r["strain"], "xi": r["xi"],
                     "T1": r["T1"], "zone_changes": r["zone_changes"], "deviation": dev,
                     "tolerance": tol, "within": dev <= tol})
    return rows


def loop_table(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = []
    for r in results:
        c = r["case"]
        if c["kind"] == "loop":
            rows.append({"memory": c["memory"], "branch": c["branch"],
                         "reversal_K": r["reversal_K"],
                         "xi_change_until_back": r["xi_change_until_back"],
                         "miss": r["miss"], "within": r["miss"] <= LOOP_TOLERANCE})
    return rows


def print_tables(dither: list[dict[str, Any]], loop: list[dict[str, Any]]) -> None:
    print("dither table (MODEL.md 6 (a)): strain [%] and xi after the input; deviation from "
          "the constant input [strain] vs tolerance")
    print(f"{'memory':13s} {'sigma':>5s} {'window':10s} {'input':8s} {'strain %':>9s} "
          f"{'xi':>6s} {'zone chg':>8s} {'deviation':>10s} {'tol':>7s} ok")
    for r in dither:
        print(f"{r['memory']:13s} {r['sigma']:5.0f} {r['window']:10s} {r['input']:8s} "
              f"{100 * r['strain']:9.4f} {r['xi']:6.3f} {r['zone_changes']:8d} "
              f"{r['deviation']:10.2e} {r['tolerance']:7.1e} "
              f"{'yes' if r['within'] or r['input'] == 'const' else 'NO'}")
    print("minor-loop closure (MODEL.md 6 (b)): strain 3 K past the previous extreme vs the "
          f"uninterrupted branch (tolerance {LOOP_TOLERANCE:g})")
    for r in loop:
        print(f"{r['memory']:13s} {r['branch']:8s} reversal {r['reversal_K']:5.2f} K, xi "
              f"change until back {r['xi_change_until_back']:.1e}, miss {r['miss']:.2e} "
              f"{'yes' if r['within'] else 'NO'}")


def plot(dither: list[dict[str, Any]], loop: list[dict[str, Any]], out) -> list[str]:
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    files = []
    fig, axes = plt.subplots(1, len(MEMORY_RULES), figsize=(6 * len(MEMORY_RULES), 4.5),
                             sharey=True)
    for ax, memory in zip(axes, MEMORY_RULES):
        labels, devs = [], []
        for r in dither:
            if r["memory"] == memory and r["input"] != "const":
                labels.append(f"{r['sigma']:.0f} {r['window'][:4]} {r['input']}")
                devs.append(max(r["deviation"], 1e-9))
        ax.barh(range(len(devs)), devs,
                color=["tab:green" if d <= INPUTS[lab.split()[-1]] else "tab:red"
                       for d, lab in zip(devs, labels)])
        ax.axvline(2e-4, color="k", lw=0.8, ls="--")
        ax.axvline(5e-4, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_yticks(range(len(labels)), labels, fontsize=7)
        ax.set_title(f"memory = {memory}")
        ax.set_xlabel("|strain - strain of the constant input| after the input")
    fig.suptitle("Dither invariance (MODEL.md 6 (a)): tolerance 2e-4 (--), PWM 5e-4 (:)")
    fig.tight_layout()
    fig.savefig(out / "memory_dither.png", dpi=100)
    plt.close(fig)
    files.append("memory_dither.png")
    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = [f"{r['memory']}\n{r['branch']}" for r in loop]
    ax.bar(range(len(loop)), [max(r["miss"], 1e-12) for r in loop],
           color=["tab:green" if r["within"] else "tab:red" for r in loop])
    ax.axhline(LOOP_TOLERANCE, color="k", ls="--", lw=0.8)
    ax.set_yscale("log")
    ax.set_xticks(range(len(loop)), names, fontsize=8)
    ax.set_ylabel("strain miss 3 K past the extreme")
    ax.set_title("Minor-loop closure (MODEL.md 6 (b)), tolerance 1e-5")
    fig.tight_layout()
    fig.savefig(out / "memory_loop.png", dpi=100)
    plt.close(fig)
    files.append("memory_loop.png")
    return files


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("memory")
    g.add_argument("--seconds", type=float, default=SECONDS,
                   help="length of each dither input [s]")
    g.add_argument("--sigmas", type=float, nargs="+", default=list(SIGMAS),
                   help="loads [MPa]")
    batch.add_batch_arguments(parser)


def run(args) -> dict[str, Any]:
    """Both memory rules (the runner's ``--memory`` is not used: the protocol compares
    them)."""
    work = cases(tuple(args.sigmas), args.seconds)
    results = batch.run_cases(run_one, work, jobs=getattr(args, "jobs", 1),
                              dask=getattr(args, "dask", None), label="memory")
    failed = batch.failures(results)
    ok = [r for r in results if not batch.is_failure(r)]
    dither = dither_table(ok)
    loop = loop_table(ok)
    print_tables(dither, loop)
    summary = {}
    for memory in MEMORY_RULES:
        d = [r for r in dither if r["memory"] == memory and r["input"] != "const"]
        lp = [r for r in loop if r["memory"] == memory]
        summary[memory] = {
            "dither_all_within": all(r["within"] for r in d),
            "dither_max_deviation": max((r["deviation"] for r in d), default=None),
            "loop_all_within": all(r["within"] for r in lp),
            "loop_max_miss": max((r["miss"] for r in lp), default=None)}
    doc = {"cases": work, "results": results, "failed_cases": failed,
           "dither_table": dither, "loop_table": loop, "summary": summary,
           "default_is_dither_invariant": summary[MEMORY_RETURN_POINT]["dither_all_within"]}
    if args.plots:
        doc["figures"] = plot(dither, loop, args.out)
    return doc
