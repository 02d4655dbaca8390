"""``python -m sma_plant.identify``: outputs, overlay plot and the CLI. (Part of the
``sma_plant.identify`` package.)
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sma_plant.model import (
    Parameters,
)

from sma_plant.identify.curves import Curve, read_curve
from sma_plant.identify.simulate import simulate_curve
from sma_plant.identify.fitting import DEFAULT_FIT, FitResult, fit

# --------------------------------------------------------------------------------------
# Outputs


def write_outputs(result: FitResult, curves: Sequence[Curve], out_dir: str | Path,
                  plot: bool = True) -> dict[str, Path]:
    """Write ``params.yaml`` (ROS 2 parameter file, ``model.<field>`` under
    ``ros__parameters``), ``fit.json`` and (if ``plot``) ``overlay.png`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"params": out / "params.yaml", "fit": out / "fit.json"}
    result.params.to_yaml(paths["params"])
    with open(paths["fit"], "w", encoding="utf-8") as fh:
        json.dump(result.to_dict(), fh, indent=2)
        fh.write("\n")
    if plot:
        paths["overlay"] = out / "overlay.png"
        plot_overlay(result.params, curves, paths["overlay"], result.options.get("start",
                                                                                  "cycled"))
    return paths


def plot_overlay(p: Parameters, curves: Sequence[Curve], path: str | Path,
                 start: str = "cycled") -> None:
    """Measured (solid) vs simulated (dashed) strain-temperature curves (thesis fig. 32)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 6))
    cmap = plt.get_cmap("tab10")
    order = sorted(curves, key=lambda c: c.stress)
    for k, c in enumerate(order):
        col = cmap(k % 10)
        sim = simulate_curve(p, c, start)
        off = float(np.mean(c.strain - sim))
        ax.plot(c.temperature, c.strain, "-", color=col, lw=1.2,
                label=f"{c.stress:.0f} MPa measured")
        ax.plot(c.temperature, sim + off, "--", color=col, lw=1.2,
                label=f"{c.stress:.0f} MPa model")
    ax.set_xlabel("wire temperature T1 [degC]")
    ax.set_ylabel("strain [-] (from the hot length)")
    ax.set_title("Strain recovery at constant stress: measured (solid) vs model (dashed)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# --------------------------------------------------------------------------------------
# Command line


def _parse_fix(items: Sequence[str]) -> dict[str, float]:
    out = {}
    for it in items:
        if "=" not in it:
            raise SystemExit(f"--fix expects NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        out[k.strip()] = float(v)
    return out


def _parse_bounds(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    out = {}
    for it in items:
        try:
            k, rng = it.split("=", 1)
            lo, hi = rng.split(":", 1)
            out[k.strip()] = (float(lo), float(hi))
        except ValueError:
            raise SystemExit(f"--bound expects NAME=LO:HI, got {it!r}") from None
    return out


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sma_plant.identify",
        description="Fit the SMA model's transformation parameters to measured "
                    "strain-temperature curves at constant stress.")
    ap.add_argument("curves", nargs="+", help="curve files (flexinol text or CSV)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--fit", default=",".join(DEFAULT_FIT),
                    help="comma-separated parameters to fit (default: %(default)s)")
    ap.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                    help="hold a parameter at a value (removed from --fit)")
    ap.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI",
                    help="override a bound")
    ap.add_argument("--base", default="thesis",
                    help="base parameter set (thesis, dsc) or a YAML file")
    ap.add_argument("--start", choices=("cycled", "rest"), default="cycled")
    ap.add_argument("--loss", default="soft_l1")
    ap.add_argument("--f-scale", type=float, default=1e-3)
    ap.add_argument("--max-points", type=int, default=None,
                    help="subsample every curve to at most this many points")
    ap.add_argument("--max-nfev", type=int, default=400)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--explore-nfev", type=int, default=40)
    ap.add_argument("--no-plot", action="store_true")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)

    base = (Parameters.from_yaml(args.base) if Path(args.base).is_file()
            else Parameters.named(args.base))
    fixed = _parse_fix(args.fix)
    if fixed:
        base = Parameters.from_dict(fixed, base)
    names = [n.strip() for n in args.fit.split(",") if n.strip() and n.strip() not in fixed]
    curves = [read_curve(f) for f in args.curves]
    progress = None if args.quiet else sys.stderr
    if progress:
        for c in curves:
            progress.write(f"{c.name}: {c.temperature.size} points, stress {c.stress:.2f} MPa, "
                           f"T {c.temperature.min():.1f}..{c.temperature.max():.1f} degC\n")
    res = fit(curves, names, base=base, bounds=_parse_bounds(args.bound), loss=args.loss,
              f_scale=args.f_scale, max_points=args.max_points, max_nfev=args.max_nfev,
              n_starts=args.starts, explore_nfev=args.explore_nfev, start=args.start,
              progress=progress)
    paths = write_outputs(res, curves, args.out, plot=not args.no_plot)
    print(f"fitted in {res.runtime_s:.1f} s, {res.nfev} evaluations, cost {res.cost:.6g}")
    for n in res.names:
        print(f"  {n:>11s} = {res.fitted[n]:.6g}   (initial {res.initial[n]:.6g})")
    for c in res.curves:
        print(f"  {c.name}: stress {c.stress:.1f} MPa, rms strain {c.rms_strain:.5f}, "
              f"offset {c.offset:+.5f}")
    for k, v in paths.items():
        print(f"  wrote {k}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
