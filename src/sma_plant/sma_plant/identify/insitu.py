"""In-situ calibration of a wire from its own run (issue 14; no rclpy): a batch
maximum-a-posteriori fit of the load sigma, the convection h and the wire's parameter
spreads to a recorded window of (applied voltage, measured strain). (Part of the
``sma_plant.identify`` package.)

The identification from curves (:mod:`sma_plant.identify.fitting`) leaves every parameter
known only to the spreads of :data:`~sma_plant.identify.spreads.SPREADS`; the estimator
(``sma_ekf.filter``) on such a wire keeps the error of the parameters it does not
estimate (an eps_L error becomes a sigma error of D_M d_eps_L). Here the wire's own
closed-loop run is the data:

* the model of the data is the plant itself, noise free, driven by the recorded applied
  voltages (:func:`replay`; in closed loop the voltages are known functions of past
  measurements, so the likelihood of the strain given the voltages is the plant's);
* the residual is MODEL.md 7's coloured noise, whitened exactly
  (:func:`sma_plant.model.whiten`): chi^2 = sum w_k^2 / var(w) over the window;
* the unknowns theta (:attr:`Problem.names`) are sigma and h with Gaussian priors (mean
  and standard deviation given, e.g. the estimator's initial values and variances) and
  any subset of SPREADS with their 1-sigma as priors, all in normalised coordinates z
  (prior N(0, 1)); the MAP cost is chi^2 + |z|^2;
* the fit is Levenberg-Marquardt (Marquardt's diagonal scaling) on the Gauss-Newton
  normal equations with the sensitivities by central differences of the replay (step
  ``step`` of each prior standard deviation), bounds on z (|z| <= ``z_bound``, h >=
  ``h_min``) by projection with the components pressing on an active bound frozen;
* the posterior standard deviations are the Laplace ones, (S^T S / var + I)^-1 at the
  optimum.

The cost surface is not convex (the hysteresis makes the strain only piecewise smooth,
and sigma, eps_L, the transformation temperatures and the thermal parameters trade off
along valleys): :func:`calibrate` takes a ``strategy`` against them (module-level
:data:`STRATEGIES`): ``plain`` (one start at the prior mean), ``staged`` (sigma and h
first, the rest at their prior means, then everything from there), ``multistart``
(``starts`` draws from the prior, truncated at 2 sigma, plus the prior mean, a few
iterations each, the best continued to convergence).

Cost: one replay is one plant step per sample (about 10 us each on an unloaded core:
0.3 s for 140 s of data); an iteration with m unknowns costs 2 m replays for the
sensitivities plus one per trial step (``mapper``: e.g. a process pool's ``map`` to run
the sensitivities in parallel). The model is not vectorised over parameter sets: it is
one scalar implementation (zones, memory, step splitting) that the plant, the estimator
and this fit share.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sma_plant.identify.spreads import SPREADS, wire
from sma_plant.model import (DEFAULT_MEMORY, NOISE_CUTOFF_HZ, NOISE_VARIANCE, Actuator,
                             Parameters, check_memory, whiten)

#: the strategies of :func:`calibrate`
STRATEGIES = ("plain", "staged", "multistart")
#: the unknowns by default: sigma, h and every spread
DEFAULT_UNKNOWNS: tuple[str, ...] = ("sigma", "h", *SPREADS)


def replay(voltages: np.ndarray, params: Parameters, sigma: float, h: float,
           dt: float = 0.005, memory: str = DEFAULT_MEMORY) -> tuple[np.ndarray, np.ndarray]:
    """(strain [fraction], T1 [degC]) of a noise-free plant ``params`` (ambient its
    T_inf) at load ``sigma`` [MPa] and convection ``h`` driven by ``voltages`` [V]
    (``voltages[k]`` held over plant step k), with the memory rule ``memory`` (MODEL.md
    6: the data's plant's)."""
    plant = Actuator(params, sigma=sigma, h=h, noise=False, t_inf=params.T_inf,
                     memory=memory)
    n = len(voltages)
    y, t1 = np.empty(n), np.empty(n)
    for k in range(n):
        s = plant.step(float(voltages[k]), dt)
        y[k], t1[k] = s.strain, s.T1
    return y, t1


def parse_unknowns(text: str) -> list[str]:
    """The calibration's unknowns from a comma-separated list of sigma, h and names of
    SPREADS ("all": :data:`DEFAULT_UNKNOWNS`); ValueError naming the unknown ones."""
    names = [n.strip() for n in str(text).split(",") if n.strip()]
    if names == ["all"]:
        return list(DEFAULT_UNKNOWNS)
    bad = [n for n in names if n not in DEFAULT_UNKNOWNS]
    if bad or not names:
        raise ValueError(f"calibration unknowns: {bad or text!r} not in "
                         f"{list(DEFAULT_UNKNOWNS)}")
    return names


class Problem:
    """The MAP problem of the module docstring on one window of data.

    ``voltages`` [V] (applied over each plant step) and ``strain`` (measured, fraction)
    of the same length; ``base``: the wire the spreads are relative to (the
    identification's); ``sigma_prior``, ``h_prior``: (mean, standard deviation) [MPa],
    [W/(m^2 K)]; ``names``: the unknowns ("sigma", "h" and names of SPREADS; those not
    listed stay at ``base``, sigma and h at their prior means); ``memory``: the memory
    rule of the model (MODEL.md 6; :func:`replay`)."""

    def __init__(self, voltages: Sequence[float], strain: Sequence[float],
                 base: Parameters, sigma_prior: tuple[float, float],
                 h_prior: tuple[float, float], names: Iterable[str] = DEFAULT_UNKNOWNS,
                 dt: float = 0.005, noise_variance: float = NOISE_VARIANCE,
                 cutoff_hz: float = NOISE_CUTOFF_HZ, z_bound: float = 4.0,
                 h_min: float = 0.5, memory: str = DEFAULT_MEMORY) -> None:
        self.voltages = np.asarray(voltages, dtype=float)
        self.strain = np.asarray(strain, dtype=float)
        if self.voltages.shape != self.strain.shape or self.voltages.ndim != 1:
            raise ValueError("voltages and strain: 1-d arrays of the same length, got "
                             f"{self.voltages.shape} and {self.strain.shape}")
        self.names = list(names)
        unknown = [n for n in self.names if n not in ("sigma", "h") and n not in SPREADS]
        if unknown:
            raise ValueError(f"unknowns: {unknown} are neither sigma, h nor in SPREADS")
        self.base = base
        self.sigma_prior = (float(sigma_prior[0]), float(sigma_prior[1]))
        self.h_prior = (float(h_prior[0]), float(h_prior[1]))
        self.dt = float(dt)
        self.memory = check_memory(memory)
        self.noise_variance = float(noise_variance)
        self.cutoff_hz = float(cutoff_hz)
        m = len(self.names)
        self.lower = np.full(m, -float(z_bound))
        self.upper = np.full(m, float(z_bound))
        if "h" in self.names:
            i = self.names.index("h")
            self.lower[i] = max(self.lower[i], (h_min - self.h_prior[0]) / self.h_prior[1])
        self._scale = 1.0 / math.sqrt(self.noise_variance)
        self.replays = 0

    # ---- coordinates ------------------------------------------------------------
    def point(self, z: Sequence[float]) -> tuple[Parameters, float, float]:
        """(wire, sigma [MPa], h [W/(m^2 K)]) of the normalised unknowns ``z``."""
        zz = dict(zip(self.names, np.asarray(z, dtype=float)))
        sigma = self.sigma_prior[0] + zz.pop("sigma", 0.0) * self.sigma_prior[1]
        h = self.h_prior[0] + zz.pop("h", 0.0) * self.h_prior[1]
        return wire(self.base, zz), float(sigma), float(h)

    def z_of(self, params: Parameters | None = None, sigma: float | None = None,
             h: float | None = None) -> np.ndarray:
        """The normalised coordinates of a wire / load / h (e.g. the truth)."""
        from sma_plant.identify.spreads import offsets

        off = offsets(self.base, params) if params is not None else {}
        z = []
        for n in self.names:
            if n == "sigma":
                z.append(0.0 if sigma is None else
                         (sigma - self.sigma_prior[0]) / self.sigma_prior[1])
            elif n == "h":
                z.append(0.0 if h is None else (h - self.h_prior[0]) / self.h_prior[1])
            else:
                z.append(off.get(n, 0.0))
        return np.asarray(z)

    # ---- model and cost ---------------------------------------------------------
    def simulate(self, z: Sequence[float]) -> np.ndarray:
        """The noise-free strain of ``z`` over the window."""
        p, sigma, h = self.point(z)
        self.replays += 1
        return replay(self.voltages, p, sigma, h, self.dt, self.memory)[0]

    def residual(self, y: np.ndarray) -> np.ndarray:
        """The whitened, normalised data residual of a simulated strain ``y`` (N(0, 1)
        white at the truth)."""
        return whiten(self.strain - y, self.cutoff_hz, self.dt) * self._scale

    def cost_of(self, z: np.ndarray, y: np.ndarray) -> float:
        """chi^2 + |z|^2 of ``z`` with its simulated strain ``y``."""
        r = self.residual(y)
        return float(r @ r + np.asarray(z) @ np.asarray(z))

    def cost(self, z: Sequence[float]) -> float:
        """The MAP cost chi^2 + |z|^2 (inf where the replay fails)."""
        z = np.asarray(z, dtype=float)
        try:
            return self.cost_of(z, self.simulate(z))
        except (ValueError, ArithmeticError):
            return math.inf

    def sensitivities(self, z: Sequence[float], step: float = 0.05,
                      mapper: Callable = map) -> np.ndarray:
        """The whitened, normalised sensitivities S (samples x unknowns) of the strain
        at ``z`` by central differences of +- ``step`` (prior standard deviations; the
        pair shifted inside the bounds where ``z`` lies within ``step`` of one)."""
        z = np.asarray(z, dtype=float)
        pts, widths = [], []
        for j in range(len(self.names)):
            lo, hi = z[j] - step, z[j] + step
            if lo < self.lower[j]:
                lo, hi = self.lower[j], self.lower[j] + 2.0 * step
            elif hi > self.upper[j]:
                lo, hi = self.upper[j] - 2.0 * step, self.upper[j]
            for v in (hi, lo):
                zz = z.copy()
                zz[j] = v
                pts.append(zz)
            widths.append(hi - lo)
        ys = list(mapper(self.simulate, pts))
        self.replays += len(pts) if mapper is not map else 0
        d = np.column_stack([(ys[2 * j] - ys[2 * j + 1]) / widths[j]
                             for j in range(len(self.names))])
        return whiten(d, self.cutoff_hz, self.dt) * self._scale


@dataclass
class Fit:
    """The result of :func:`levenberg_marquardt` / :func:`calibrate`.

    ``z``: the normalised unknowns at the optimum (``names``); ``params``, ``sigma``,
    ``h``: the calibrated wire, load [MPa] and convection; ``std``: Laplace posterior
    standard deviations per unknown (their units; "rel" spreads as a fraction);
    ``z_std``: the same in prior standard deviations; ``cost`` (chi^2 + |z|^2),
    ``chi2`` (data part), ``samples``, ``cost_start``; ``iterations``, ``replays``,
    ``seconds``; ``history``: per accepted iteration (cost, lambda); ``strategy`` and
    per start its final cost (``starts``)."""

    names: list[str]
    z: np.ndarray
    params: Parameters
    sigma: float
    h: float
    cost: float
    chi2: float
    samples: int
    cost_start: float
    iterations: int = 0
    replays: int = 0
    seconds: float = 0.0
    std: dict[str, float] = field(default_factory=dict)
    z_std: dict[str, float] = field(default_factory=dict)
    history: list[tuple[float, float]] = field(default_factory=list)
    strategy: str = "plain"
    starts: list[float] = field(default_factory=list)
    converged: bool = False

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (the wire as the overrides of the fitted spreads)."""
        return {"names": list(self.names), "z": [float(v) for v in self.z],
                "sigma": self.sigma, "h": self.h, "cost": self.cost, "chi2": self.chi2,
                "samples": self.samples, "cost_start": self.cost_start,
                "iterations": self.iterations, "replays": self.replays,
                "seconds": self.seconds, "std": dict(self.std), "z_std": dict(self.z_std),
                "strategy": self.strategy, "starts": list(self.starts),
                "converged": self.converged}


def _prior_std(problem: Problem, name: str) -> float:
    if name == "sigma":
        return problem.sigma_prior[1]
    if name == "h":
        return problem.h_prior[1]
    return float(SPREADS[name][2])


def levenberg_marquardt(problem: Problem, z0: Sequence[float] | None = None,
                        max_iter: int = 20, step: float = 0.05, lam: float = 1e-2,
                        atol: float = 0.5, free: Sequence[bool] | None = None,
                        mapper: Callable = map,
                        log: Callable[[str], None] | None = None) -> Fit:
    """Minimise ``problem``'s MAP cost from ``z0`` (default the prior mean) by the
    Levenberg-Marquardt iteration of the module docstring; ``free``: a mask of the
    unknowns that move (the others stay at ``z0``). Stops when an accepted step lowers
    the cost by less than ``atol`` (converged: the cost is a chi^2, so a decrease below
    about 1 is statistically nothing; a relative tolerance would stop far from the
    optimum on long windows, 1e-4 of 56000 samples is 5.6), after ``max_iter``
    sensitivity evaluations, or when no step is accepted (lambda > 1e8)."""
    t0 = time.perf_counter()
    r0 = problem.replays
    m = len(problem.names)
    z = np.zeros(m) if z0 is None else np.clip(np.asarray(z0, float), problem.lower,
                                               problem.upper)
    mask = np.ones(m, bool) if free is None else np.asarray(free, bool)
    y = problem.simulate(z)
    cost = problem.cost_of(z, y)
    cost_start = cost
    hist: list[tuple[float, float]] = []
    it = 0
    converged = False
    S = None
    while it < max_iter:
        it += 1
        S = problem.sensitivities(z, step, mapper)
        r = problem.residual(y)
        A = S.T @ S
        g = S.T @ r - z  # half the negative gradient of the cost
        # components pressing on an active bound (or not free) do not move
        act = (~mask) | ((z <= problem.lower) & (g < 0)) | ((z >= problem.upper) & (g > 0))
        idx = np.flatnonzero(~act)
        if idx.size == 0:
            converged = True
            break
        Af = A[np.ix_(idx, idx)] + np.eye(idx.size)
        gf = g[idx]
        accepted = False
        while lam <= 1e8:
            dz = np.zeros(m)
            dz[idx] = np.linalg.solve(Af + lam * np.diag(np.diag(Af)), gf)
            zn = np.clip(z + dz, problem.lower, problem.upper)
            try:
                yn = problem.simulate(zn)
                cn = problem.cost_of(zn, yn)
            except (ValueError, ArithmeticError):
                cn = math.inf
            if cn < cost:
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
        gain = cost - cn
        z, y, cost = zn, yn, cn
        lam = max(lam / 10.0, 1e-4)
        hist.append((cost, lam))
        if log is not None:
            p, s, h = problem.point(z)
            log(f"  iter {it}: cost {cost:.6g} lambda {lam:g} sigma {s:.3f} h {h:.3f} | "
                + " ".join(f"{n}={v:+.2f}" for n, v in zip(problem.names, z)))
        if gain < atol:
            converged = True
            break
    # Laplace posterior at the optimum (last sensitivities: at z or one step before)
    if S is None:
        S = problem.sensitivities(z, step, mapper)
    r = problem.residual(y)
    try:
        C = np.linalg.inv(S.T @ S + np.eye(m))
        zstd = np.sqrt(np.maximum(np.diag(C), 0.0))
    except np.linalg.LinAlgError:
        zstd = np.full(m, math.nan)
    p, s, h = problem.point(z)
    return Fit(names=list(problem.names), z=z, params=p, sigma=s, h=h, cost=cost,
               chi2=float(r @ r), samples=int(r.size), cost_start=cost_start,
               iterations=it, replays=problem.replays - r0,
               seconds=time.perf_counter() - t0,
               std={n: float(zs * _prior_std(problem, n))
                    for n, zs in zip(problem.names, zstd)},
               z_std={n: float(v) for n, v in zip(problem.names, zstd)},
               history=hist, converged=converged)


def calibrate(voltages: Sequence[float], strain: Sequence[float], base: Parameters,
              sigma_prior: tuple[float, float], h_prior: tuple[float, float],
              names: Iterable[str] = DEFAULT_UNKNOWNS, strategy: str = "staged",
              starts: int = 3, start_iter: int = 3, max_iter: int = 20,
              seed: int = 0, step: float = 0.05, mapper: Callable = map,
              log: Callable[[str], None] | None = None,
              z0: Sequence[float] | None = None, **problem_kw: Any) -> Fit:
    """The in-situ calibration of the module docstring on one window of (applied
    voltage [V], measured strain) samples, with ``strategy`` (:data:`STRATEGIES`):
    ``plain`` (from ``z0``, default the prior mean: e.g. a previous calibration's ``z``
    to extend its window), ``staged`` or ``multistart`` (``starts`` prior draws of seed
    ``seed`` plus the prior mean, ``start_iter`` iterations each, the best continued to
    ``max_iter``). ``problem_kw``: more :class:`Problem` arguments (dt, noise model,
    bounds)."""
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy: one of {STRATEGIES}, got {strategy!r}")
    t0 = time.perf_counter()
    prob = Problem(voltages, strain, base, sigma_prior, h_prior, names, **problem_kw)
    m = len(prob.names)
    kw = {"step": step, "mapper": mapper, "log": log}
    start_costs: list[float] = []
    if strategy == "plain":
        fit = levenberg_marquardt(prob, z0, max_iter, **kw)
    elif strategy == "staged":
        first = np.array([n in ("sigma", "h") for n in prob.names])
        if log is not None:
            log(" stage 1: sigma, h")
        f1 = levenberg_marquardt(prob, None, max_iter, free=first, **kw)
        start_costs.append(f1.cost)
        if log is not None:
            log(" stage 2: every unknown")
        fit = levenberg_marquardt(prob, f1.z, max_iter, **kw)
        fit.cost_start = f1.cost_start
        fit.iterations += f1.iterations
    else:
        rng = np.random.default_rng(seed)
        zs = [np.zeros(m)]
        for _ in range(int(starts)):
            z = np.clip(rng.standard_normal(m), -2.0, 2.0)
            for j, n in enumerate(prob.names):
                if n in ("sigma", "h"):
                    z[j] = 0.0  # the load and h start where the estimator starts
            zs.append(z)
        fits = []
        for i, z in enumerate(zs):
            if log is not None:
                log(f" start {i}")
            fits.append(levenberg_marquardt(prob, z, start_iter, **kw))
            start_costs.append(fits[-1].cost)
        best = min(fits, key=lambda f: f.cost)
        if log is not None:
            log(" best start continued")
        fit = levenberg_marquardt(prob, best.z, max_iter, **kw)
        fit.cost_start = fits[0].cost_start
        fit.iterations += sum(f.iterations for f in fits)
    fit.strategy = strategy
    fit.starts = start_costs
    fit.replays = prob.replays
    fit.seconds = time.perf_counter() - t0
    return fit


# --------------------------------------------------------------------------------------
# Recorded data: the window a calibration is fitted to


class CalibrationDataError(ValueError):
    """Recorded samples that cannot be calibrated on; the message says why."""


@dataclass
class WindowData:
    """The samples of one calibration window (:func:`window_data`): ``voltages`` [V]
    (``voltages[i]`` held over the plant step that gave ``strain[i]``), ``strain``
    (measured, fraction), the window's ``first_tick`` and ``samples``; ``filled``: the
    gaps filled, (first missing tick, length) each."""

    voltages: np.ndarray
    strain: np.ndarray
    first_tick: int
    samples: int
    filled: list[tuple[int, int]] = field(default_factory=list)


def _gaps(ticks: np.ndarray) -> list[tuple[int, int]]:
    """(first missing tick, length) of every gap in sorted unique ``ticks``."""
    d = np.diff(ticks)
    return [(int(ticks[i]) + 1, int(d[i]) - 1) for i in np.flatnonzero(d > 1)]


def window_data(ticks: Sequence[int], voltages: Sequence[float], strain: Sequence[float],
                window: float, dt: float = 0.005, *,
                commands: dict[int, float] | None = None, fill_gaps: int = 0,
                min_window: float = 60.0, rest: float = 1.0) -> WindowData:
    """The window [first tick, first tick + ``window``) of recorded samples (tick index,
    applied voltage over the step that ended at that tick [V], measured strain), checked
    for :func:`calibrate`; :class:`CalibrationDataError` with the reason otherwise.

    The replay starts the wire at rest at the ambient and needs the voltage of every
    step, so the checks are:

    * ``window`` [s] at least ``min_window`` (a shorter window holds less than one
      heating and cooling of the coated wire: h and the thermal spreads are then the
      priors') and within the recorded span;
    * the first ``rest`` seconds at 0 V (the replay's initial state is the rest state:
      a recording that starts while the wire is heated cannot be replayed; 0 disables
      the check) and some heating in the window (at 0 V the strain sees only
      sigma / D_M + eps_L);
    * every sample in the window finite;
    * no tick missing (a sample lost by the recorder or, in real time, a late tick):
      refused, unless each gap is at most ``fill_gaps`` ticks long: then the voltage
      of a missing tick k is the command that answered tick k - 1 (``commands``: tick ->
      voltage [V], e.g. the recorded voltage_cmd; the plant holds it over [k - 1, k))
      or, without it, the previous sample's voltage held, and its strain is linearly
      interpolated between its neighbours (a few samples of a 5 ms tick: far below the
      window's information; recorded in ``filled``).

    Duplicated ticks (a lockstep re-send) keep their first sample; the samples need not
    be sorted."""
    t = np.asarray(ticks, dtype=np.int64)
    v = np.asarray(voltages, dtype=float)
    y = np.asarray(strain, dtype=float)
    if not (t.shape == v.shape == y.shape) or t.ndim != 1:
        raise CalibrationDataError(f"ticks, voltages and strain: 1-d arrays of one length, "
                                   f"got {t.shape}, {v.shape}, {y.shape}")
    if t.size == 0:
        raise CalibrationDataError("no samples")
    window = float(window)
    if not math.isfinite(window) or window < float(min_window):
        raise CalibrationDataError(
            f"window {window:g} s is too short: at least {min_window:g} s (a shorter "
            "window holds less than one heating and cooling of the coated wire)")
    order = np.argsort(t, kind="stable")
    t, v, y = t[order], v[order], y[order]
    t, first_idx = np.unique(t, return_index=True)  # first of duplicates (stable sort)
    v, y = v[first_idx], y[first_idx]
    n = int(round(window / dt))
    t0 = int(t[0])
    span = int(t[-1]) - t0 + 1
    if span < n:
        raise CalibrationDataError(
            f"window {window:g} s is longer than the recording: {span * dt:g} s of samples "
            f"from tick {t0}")
    # the window's gaps (a trailing one too: the next recorded tick lies beyond it)
    gaps = [(k, min(length, t0 + n - k)) for k, length in _gaps(t) if k < t0 + n]
    after = int(np.searchsorted(t, t0 + n))  # the first sample past the window
    inside = slice(0, after)
    bad = ~(np.isfinite(v[inside]) & np.isfinite(y[inside]))
    if bad.any():
        raise CalibrationDataError(
            f"{int(bad.sum())} non-finite sample(s) in the window (first at tick "
            f"{int(t[np.argmax(bad)])}): the replay needs a finite voltage and strain "
            "at every tick")
    too_long = [g for g in gaps if g[1] > int(fill_gaps)]
    if too_long:
        missing = sum(g[1] for g in gaps)
        raise CalibrationDataError(
            f"{missing} tick(s) missing in the window, {len(gaps)} gap(s) (first at tick "
            f"{too_long[0][0]}, {too_long[0][1]} long): the replay needs the voltage of "
            f"every tick (fill gaps of at most N ticks with fill_gaps=N / --fill-gaps N)")
    full = np.arange(t0, t0 + n)
    if gaps:
        nb = slice(0, min(after + 1, t.size))  # with the next sample, to interpolate to
        yf = np.interp(full, t[nb], y[nb])
        vf = np.full(n, np.nan)
        vf[t[inside] - t0] = v[inside]
        cmds = commands or {}
        for k0, length in gaps:
            for k in range(k0, k0 + length):
                vf[k - t0] = float(cmds.get(k - 1, vf[k - t0 - 1]))
        if not (np.isfinite(vf).all() and np.isfinite(yf).all()):
            raise CalibrationDataError("a filled sample is not finite (its command or the "
                                       "sample after the window)")
        v, y = vf, yf
    else:
        v, y = v[inside], y[inside]
    n_rest = int(round(float(rest) / dt))
    if n_rest > 0 and np.any(v[:n_rest] != 0.0):
        k = t0 + int(np.argmax(v[:n_rest] != 0.0))
        raise CalibrationDataError(
            f"the recording does not start at rest: voltage {v[k - t0]:g} V at tick {k}, "
            f"within the first {rest:g} s (the replay starts the wire at rest at the "
            "ambient; record from the plant's first tick, before any heating)")
    if not np.any(v > 0.0):
        raise CalibrationDataError(
            "no heating in the window (0 V throughout: the strain sees only sigma / D_M "
            "+ eps_L)")
    return WindowData(v, y, t0, n, gaps)


__all__ = ["CalibrationDataError", "DEFAULT_UNKNOWNS", "Fit", "Problem", "STRATEGIES",
           "WindowData", "calibrate", "levenberg_marquardt", "parse_unknowns", "replay",
           "window_data"]
