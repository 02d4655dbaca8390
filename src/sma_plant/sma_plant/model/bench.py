"""Benchmark of the simulated plant: real-time factor of ``Actuator.step`` at 200 Hz.

    python -m sma_plant.bench [--seconds 300] [--repeat 3] [--cpu 0] [--memory RULE|both]

Runs a P1-like cycle (MODEL.md section 10: 0.8 V for the first third, then cooling, at
200 MPa and h = 15) in steps of 5 ms, so heating, both transformations and cooling all
count, and times every call of ``Actuator.step`` (noise on, as in the plant node). Prints
the median and mean microseconds per step, the real-time factor (5 ms / mean step time)
and its ratio to the target of 500x (issue 3). It pins itself to one core when the OS
allows. It prints figures and never asserts a time: speed is measured, not tested.

``--memory both`` (default) times the return-point rule (the default of MODEL.md 6) and
the thesis's zone-entry rule in the same run, their cycles interleaved, and prints the
ratio of their mean step times (issue 12: at most 1.10); ``--memory return_point`` or
``--memory zone_entry`` times one rule.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time

from sma_plant.model.kinetics import DEFAULT_MEMORY, MEMORY_RULES, MEMORY_ZONE_ENTRY, ZONE_NAMES
from sma_plant.model.actuator import Actuator
from sma_plant.model.parameters import Parameters

TARGET_RTF = 500.0
DT = 0.005


def _pin(cpu: int | None) -> str:
    if not hasattr(os, "sched_setaffinity"):
        return "not pinned (no sched_setaffinity)"
    try:
        allowed = sorted(os.sched_getaffinity(0))
        core = allowed[0] if cpu is None else cpu
        os.sched_setaffinity(0, {core})
        return f"pinned to core {core}"
    except OSError as exc:  # pragma: no cover - depends on the machine
        return f"not pinned ({exc})"


def run_cycle(seconds: float, voltage: float = 0.8, sigma: float = 200.0, h: float = 15.0,
              seed: int = 1, memory: str = DEFAULT_MEMORY
              ) -> tuple[list[int], dict[int, int], float]:
    """One cycle: ``voltage`` for seconds/3, then 0 V, on the memory rule ``memory``.
    Returns the per-step times [ns], the steps spent per zone and the total wall time [s]."""
    act = Actuator(Parameters.thesis(), sigma=sigma, h=h, noise=True, noise_seed=seed,
                   memory=memory)
    n = max(1, round(seconds / DT))
    n_heat = n // 3
    times = [0] * n
    zones: dict[int, int] = {}
    clock = time.perf_counter_ns
    step = act.step
    t_start = clock()
    for k in range(n):
        v = voltage if k < n_heat else 0.0
        t0 = clock()
        s = step(v, DT)
        times[k] = clock() - t0
        zones[s.zone] = zones.get(s.zone, 0) + 1
    wall = (clock() - t_start) * 1e-9
    return times, zones, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sma_plant.bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=300.0,
                    help="simulated seconds of the cycle (heating for the first third)")
    ap.add_argument("--repeat", type=int, default=3, help="cycles; the best one counts")
    ap.add_argument("--cpu", type=int, default=None, help="core to pin to (default: first)")
    ap.add_argument("--voltage", type=float, default=0.8)
    ap.add_argument("--memory", choices=(*MEMORY_RULES, "both"), default="both",
                    help="memory rule (MODEL.md 6); both: every rule, interleaved, and each "
                         "one's ratio to zone_entry")
    args = ap.parse_args(argv)
    if args.seconds <= 0 or args.repeat < 1:
        ap.error("--seconds must be > 0 and --repeat >= 1")

    pin = _pin(args.cpu)
    print(f"sma_plant.model.bench: Actuator.step at {1 / DT:.0f} Hz, P1-like cycle "
          f"({args.voltage} V for {args.seconds / 3:.1f} s, then 0 V; 200 MPa, h = 15)")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"python {platform.python_version()} on {platform.machine()}, {pin}, "
          f"{os.cpu_count()} cores, load average {load:.2f} (others' load inflates the mean)")
    rules = MEMORY_RULES if args.memory == "both" else (args.memory,)
    best: dict[str, tuple] = {}
    for r in range(args.repeat):
        for rule in rules:
            times, zones, wall = run_cycle(args.seconds, voltage=args.voltage, memory=rule)
            mean_us = statistics.fmean(times) * 1e-3
            median_us = statistics.median(times) * 1e-3
            rtf = DT / (mean_us * 1e-6)
            print(f"  run {r + 1} {rule}: {len(times)} steps, median {median_us:.2f} us, "
                  f"mean {mean_us:.2f} us per step, wall {wall:.2f} s, real-time factor "
                  f"{rtf:.0f}x")
            if rule not in best or mean_us < best[rule][1]:
                srt = sorted(times)
                p99 = srt[int(0.99 * (len(srt) - 1))] * 1e-3
                trimmed = statistics.fmean(srt[: max(1, int(0.99 * len(srt)))]) * 1e-3
                best[rule] = (median_us, mean_us, rtf, zones, wall, p99, trimmed)
    for rule in rules:
        median_us, mean_us, rtf, zones, wall, p99, trimmed = best[rule]
        print(f"memory = {rule}:")
        print("  steps per zone: " + ", ".join(
            f"{ZONE_NAMES.get(z, z)}: {c}" for z, c in sorted(zones.items())))
        print(f"  median {median_us:.2f} us/step, mean {mean_us:.2f} us/step "
              f"(99th percentile {p99:.2f} us, mean of the fastest 99 % {trimmed:.2f} us)")
        print(f"  real-time factor {rtf:.0f}x (mean; {DT / (median_us * 1e-6):.0f}x on the "
              f"median; wall-clock {args.seconds / wall:.0f}x with the timer overhead)")
        print(f"  target {TARGET_RTF:.0f}x: ratio {rtf / TARGET_RTF:.2f} "
              f"({'meets' if rtf >= TARGET_RTF else 'below'} target)")
    for other in (r for r in rules if MEMORY_ZONE_ENTRY in rules and r != MEMORY_ZONE_ENTRY):
        ratio_mean = best[other][1] / best[MEMORY_ZONE_ENTRY][1]
        ratio_med = best[other][0] / best[MEMORY_ZONE_ENTRY][0]
        print(f"{other} / {MEMORY_ZONE_ENTRY} step time: mean {ratio_mean:.3f}, median "
              f"{ratio_med:.3f} (issue 12 target: <= 1.10; same run, best of "
              f"{args.repeat} each)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
