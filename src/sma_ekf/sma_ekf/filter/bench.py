"""Benchmark of one estimator step: ``python -m sma_ekf.bench [--seconds S] [--repeat N]``.

Prints the median (and mean, 90th percentile, per-zone medians) of the wall time of
:meth:`sma_ekf.filter.estimator.StateEstimator.step`, measured call by call on a recorded open-loop
cycle (rest, 1 V heating through zone a, cooling through zone b) of the plant at 200 MPa,
h = 15. The measurements are recorded first, so only the estimator is timed. Target
(issue 4): median < 100 us. Prints figures, asserts nothing.

``--memory both`` (default) times the estimator on the return-point rule (MODEL.md 6, 8,
the default) and on the thesis's zone-entry rule, runs interleaved, on the same recorded
cycle (of the default plant), and prints the ratio of their medians (issue 12 target: at
most 1.10).
``--compare`` (issue 14) times, in the same run and on the same recording (with the
self-sensing resistance of :class:`sma_plant.model.self_sensing.ResistanceSensor`), today's
strain-only ``StateEstimator`` and the ``sma_ekf.filter.adaptive.AdaptiveEstimator`` variants
(strain + dT; strain + dT_A, dT_M; + c2; + c2 and P_in; resistance fused; + dT; + eps_L;
+ eps_L and dT; + eps_L and rho), alternating the runs, and prints each median and its
ratio to the strain-only one (target of issue 14: <= 1.5).
"""

from __future__ import annotations

import argparse
import statistics
import time

from sma_plant.model import MEMORY_RULES, MEMORY_ZONE_ENTRY, Actuator, Parameters

from sma_ekf.filter.zones import EST_ZONE_NONE
from sma_ekf.filter.estimator import StateEstimator


def record(seconds: float, params: Parameters,
           resistance: bool = False) -> list[tuple[float, ...]]:
    """(voltage(k-1), strain(k)) pairs of an open-loop cycle: 5 s rest, 13 s at 1 V, cool;
    with ``resistance``: (voltage, strain, R_m, var) with the self-sensing sample."""
    from sma_plant.model.self_sensing import ResistanceSensor

    plant = Actuator(params, sigma=200.0, h=15.0, noise=True, noise_seed=1)
    sensor = ResistanceSensor(seed=2)
    out = []
    v_prev = 0.0
    for k in range(int(round(seconds / params.t_s))):
        s = plant.state
        if resistance:
            out.append((v_prev, s.strain_measured) + sensor.measure(v_prev, s.r_el))
        else:
            out.append((v_prev, s.strain_measured))
        t = k * params.t_s
        v_prev = 1.0 if 5.0 <= t < 18.0 else 0.0
        plant.step(v_prev)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sma_ekf.bench", description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated time [s]")
    ap.add_argument("--repeat", type=int, default=3, help="runs (the best median counts)")
    ap.add_argument("--filterpy-update", action="store_true",
                    help="time filterpy's general update instead of the scalar one")
    ap.add_argument("--memory", choices=(*MEMORY_RULES, "both"), default="both",
                    help="memory rule (MODEL.md 6); both: every rule, interleaved, and each "
                         "one's ratio to zone_entry")
    ap.add_argument("--compare", action="store_true",
                    help="strain-only vs the issue-14 variants in one run, with ratios")
    ns = ap.parse_args(argv)
    p = Parameters.thesis()
    if ns.compare:
        return compare(ns.seconds, ns.repeat, p)
    data = record(ns.seconds, p)
    rules = MEMORY_RULES if ns.memory == "both" else (ns.memory,)
    bests: dict[str, tuple] = {}
    for _ in range(max(1, ns.repeat)):
        for rule in rules:
            est = StateEstimator(p, use_filterpy_update=ns.filterpy_update, memory=rule)
            times = []
            zones = []
            clock = time.perf_counter
            for v, y in data:
                t0 = clock()
                e = est.step(v, y)
                times.append(clock() - t0)
                zones.append(e.prediction_zone)
            med = statistics.median(times)
            if rule not in bests or med < bests[rule][0]:
                bests[rule] = (med, times, zones)
    for rule in rules:
        print(f"memory = {rule}:")
        _report(ns, *bests[rule])
    for other in (r for r in rules if MEMORY_ZONE_ENTRY in rules and r != MEMORY_ZONE_ENTRY):
        r_med = bests[other][0] / bests[MEMORY_ZONE_ENTRY][0]
        r_mean = (statistics.mean(bests[other][1])
                  / statistics.mean(bests[MEMORY_ZONE_ENTRY][1]))
        print(f"{other} / {MEMORY_ZONE_ENTRY} step time: median {r_med:.3f}, mean "
              f"{r_mean:.3f} (issue 12 target: <= 1.10; same run, best of {ns.repeat} each)")
    return 0


def _report(ns, med, times, zones) -> None:
    us = [t * 1e6 for t in times]
    q = statistics.quantiles(us, n=10)
    print(f"sma_ekf.filter.bench: {len(us)} steps ({ns.seconds:g} s at 200 Hz), best of "
          f"{ns.repeat} runs, update: {'filterpy' if ns.filterpy_update else 'scalar'}")
    print(f"median step: {med * 1e6:.1f} us (target < 100 us)")
    print(f"mean {statistics.mean(us):.1f} us, p90 {q[-1]:.1f} us, max {max(us):.1f} us")
    by_zone: dict[int, list[float]] = {}
    for z, t in zip(zones, us):
        by_zone.setdefault(z, []).append(t)
    names = {EST_ZONE_NONE: "none", 1: "a", 2: "b", 3: "c"}
    for z in sorted(by_zone):
        print(f"  zone {names[z]:>4}: median {statistics.median(by_zone[z]):.1f} us "
              f"over {len(by_zone[z])} steps")


def compare(seconds: float, repeat: int, p: Parameters) -> int:
    """``--compare`` (module docstring)."""
    from sma_ekf.filter.adaptive import AdaptiveEstimator

    data = record(seconds, p, resistance=True)
    variants = {
        "strain only (StateEstimator)": lambda: StateEstimator(p),
        "fused R (AdaptiveEstimator, adapt=())": lambda: AdaptiveEstimator(p, adapt=()),
        "strain + dT (use_resistance=False)": lambda: AdaptiveEstimator(
            p, adapt=("dT",), use_resistance=False),
        "strain + dT_A, dT_M (use_resistance=False)": lambda: AdaptiveEstimator(
            p, adapt=("dT_A", "dT_M"), use_resistance=False),
        "strain + dT_A, dT_M, c2 (use_resistance=False)": lambda: AdaptiveEstimator(
            p, adapt=("dT_A", "dT_M", "c2"), use_resistance=False),
        "strain + dT_A, dT_M, c2, P_in (use_resistance=False)": lambda: AdaptiveEstimator(
            p, adapt=("dT_A", "dT_M", "c2", "P_in"), use_resistance=False),
        "fused R + dT": lambda: AdaptiveEstimator(p, adapt=("dT",)),
        "fused R + eps_L": lambda: AdaptiveEstimator(p, adapt=("eps_L",)),
        "fused R + eps_L + dT": lambda: AdaptiveEstimator(p, adapt=("eps_L", "dT")),
        "fused R + eps_L + rho": lambda: AdaptiveEstimator(p, adapt=("eps_L", "rho")),
    }
    best: dict[str, float] = {}
    clock = time.perf_counter
    for _ in range(max(1, repeat)):
        for name, make in variants.items():  # alternate: load changes hit all alike
            est = make()
            times = []
            strain_only = isinstance(est, StateEstimator) and not hasattr(est, "adapt")
            for v, y, r, var in data:
                t0 = clock()
                if strain_only:
                    est.step(v, y)
                else:
                    est.step(v, y, resistance=r, resistance_variance=var)
                times.append(clock() - t0)
            med = statistics.median(times)
            best[name] = min(best.get(name, med), med)
    n_r = sum(1 for d in data if d[2] == d[2])
    print(f"sma_ekf.filter.bench --compare: {len(data)} steps ({seconds:g} s at 200 Hz, "
          f"{n_r} with a resistance sample), best median of {repeat} alternating runs")
    base = best["strain only (StateEstimator)"]
    for name, med in best.items():
        print(f"  {name:40s} median {med * 1e6:7.1f} us  ratio {med / base:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
