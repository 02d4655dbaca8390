"""Speed-up of the experiment runner's ``--jobs``, measured in one command (no rclpy).

    python -m sma_controller.bench_batch -- p5 --sweep --no-plots
    python -m sma_controller.bench_batch --jobs 1 2 --repeat 2 -- p5 --sweep --sigma 200 --h 15

runs ``python -m sma_controller.experiment <the arguments> --jobs N --out DIR/jN_rK`` for
every N of ``--jobs`` in turn (1, 2, 1, 2, ... with ``--repeat``), each in a fresh
process, and prints each run's wall time, the CPU time its cases took in their workers
and their ratio (how many cores were busy on average: the runner's last progress line),
the speed-up wall(first N) / wall(N) pair by pair (the runs of one
repetition are back to back, so that a drift of the machine's load hits both), and whether
every run wrote the same metrics (metrics.json ``metrics`` and ``seeds``; P6's
``wall_time_s`` entries are left out). Figures are printed, never judged: on a shared
machine quote the ratios and say how loaded it was (the load average is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def _without_wall_times(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _without_wall_times(v) for k, v in value.items() if k != "wall_time_s"}
    if isinstance(value, list):
        return [_without_wall_times(v) for v in value]
    return value


_SUMMARY = re.compile(r"elapsed ([0-9.]+) s, CPU time of the cases ([0-9.]+) s")


def _fmt(v: float | None, spec: str) -> str:
    return "?" if v is None else format(v, spec)


def run_once(argv: list[str], jobs: int, out: Path) -> dict[str, Any]:
    """One runner process with ``--jobs jobs --out out``: wall and CPU time, exit status,
    the metrics it wrote."""
    cmd = [sys.executable, "-m", "sma_controller.experiment", *argv, "--jobs", str(jobs),
           "--out", str(out)]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    m = _SUMMARY.findall(proc.stderr)
    cpu = float(m[-1][1]) if m else None
    cores = cpu / float(m[-1][0]) if m and float(m[-1][0]) > 0 else None
    doc = {}
    if (out / "metrics.json").is_file():
        doc = json.loads((out / "metrics.json").read_text())
    return {"jobs": jobs, "wall_s": wall, "cases_cpu_s": cpu, "cores_busy": cores,
            "returncode": proc.returncode,
            "stderr_tail": proc.stderr[-2000:] if proc.returncode else "",
            "cases": len((doc.get("metrics") or {}).get("cases") or []),
            "result": _without_wall_times({"metrics": doc.get("metrics"),
                                           "seeds": doc.get("seeds")})}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python -m sma_controller.bench_batch",
                                 description="speed-up of the runner's --jobs in one run")
    ap.add_argument("--jobs", type=int, nargs="+", default=[1, 2],
                    help="--jobs values, the first is the baseline (default: 1 2)")
    ap.add_argument("--repeat", type=int, default=1, help="repetitions of the sequence")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep the runs' output directories here (default: a temporary one)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    if "--" not in argv:
        if any(a in ("-h", "--help") for a in argv):
            ap.print_help()
            print("\n" + (__doc__ or ""))
            return 0
        print(__doc__, file=sys.stderr)
        return 2
    i = argv.index("--")
    args = ap.parse_args(argv[:i])
    runner = argv[i + 1:]
    if not runner or any(a in ("--jobs", "--out") for a in runner):
        ap.error("give the runner's protocol and options after --, without --jobs/--out")
    tmp = None
    if args.keep is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_batch_")
        base = Path(tmp.name)
    else:
        base = args.keep
    load = os.getloadavg()
    print(f"bench_batch: python -m sma_controller.experiment {' '.join(runner)}; --jobs "
          f"{' '.join(map(str, args.jobs))} x {args.repeat}; {os.cpu_count()} cores, load "
          f"average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the start", flush=True)
    runs = []
    try:
        for r in range(args.repeat):
            for j in args.jobs:
                run = run_once(runner, j, base / f"j{j}_r{r}")
                run["repeat"] = r
                runs.append(run)
                print(f"  repeat {r} --jobs {j}: wall {run['wall_s']:.1f} s, CPU time of the "
                      f"cases {_fmt(run['cases_cpu_s'], '.1f')} s (cores busy on average "
                      f"{_fmt(run['cores_busy'], '.2f')}), {run['cases']} case(s), exit "
                      f"{run['returncode']}", flush=True)
                if run["returncode"]:
                    print(run["stderr_tail"], file=sys.stderr)
    finally:
        if tmp is not None:
            tmp.cleanup()
    same = all(run["result"] == runs[0]["result"] for run in runs)
    j0 = args.jobs[0]
    speedups: dict[str, list[float]] = {}
    for j in args.jobs[1:]:
        speedups[str(j)] = [
            next(x for x in runs if x["repeat"] == r and x["jobs"] == j0)["wall_s"]
            / next(x for x in runs if x["repeat"] == r and x["jobs"] == j)["wall_s"]
            for r in range(args.repeat)]
        print(f"speed-up --jobs {j} vs --jobs {j0} (wall time ratio, pair by pair): "
              + ", ".join(f"{v:.2f}" for v in speedups[str(j)])
              + f"; median {statistics.median(speedups[str(j)]):.2f}")
    load = os.getloadavg()
    print(f"identical metrics in every run: {'yes' if same else 'NO'}; load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the end")
    if args.json is not None:
        args.json.write_text(json.dumps({
            "runner": runner, "jobs": args.jobs, "repeat": args.repeat,
            "cores": os.cpu_count(), "speedups": speedups, "identical_metrics": same,
            "runs": [{k: v for k, v in run.items() if k != "result"} for run in runs]},
            indent=2) + "\n")
    ok = same and all(run["returncode"] == 0 for run in runs)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
