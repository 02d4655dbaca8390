"""The fit: parameter coordinates and bounds, residuals, shape guess, the least-squares fit
and its result. (Part of the ``sma_plant.identify`` package.)
"""

from __future__ import annotations

import inspect
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from sma_plant.model import (
    Parameters,
)

from sma_plant.identify.curves import Curve
from sma_plant.identify.simulate import simulate_curve

# --------------------------------------------------------------------------------------
# Fitting

#: Parameters fitted by default (MODEL.md section 2 names): the issue's list plus Theta.
#: Theta (the thermoelastic term -Theta (T1 - T1_i) / D of eq. 2.9) is fitted too because a
#: real wire's transformation tails give every branch a slope outside the cosine laws; with
#: Theta held at the thesis value the fit would make D_A and D_M unphysically small
#: (~6 GPa on the Flexinol curves) to produce that slope through Theta / D instead.
DEFAULT_FIT = ("A_S", "A_F", "M_S", "M_F", "C_A", "C_M", "eps_L", "D_A", "D_M",
               "sigma_S_cr", "sigma_F_cr", "Theta")

#: The issue's list without Theta (``--fit`` with these names reproduces it).
TRANSFORMATION_FIT = DEFAULT_FIT[:-1]

#: Default bounds: wide for the transformation temperatures and slopes (thesis NiTiCu and
#: Flexinol NiTi, whose A_F is near 90-100 degC at 100-200 MPa, both fit well inside);
#: moduli in the range of NiTi-based alloys (constant-stress curves with unknown offsets
#: see the moduli only weakly: through 1/D_M - 1/D_A times the stress and Theta / D).
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "A_S": (0.0, 140.0), "A_F": (0.0, 160.0),
    "M_F": (-30.0, 120.0), "M_S": (-30.0, 140.0),
    "C_A": (2.0, 25.0), "C_M": (2.0, 25.0),
    "eps_L": (0.005, 0.1),
    "D_A": (20000.0, 100000.0), "D_M": (5000.0, 60000.0),
    "sigma_S_cr": (0.0, 200.0), "sigma_F_cr": (1.0, 400.0),
    "Theta": (-10.0, 20.0), "chi": (0.0, 1.0),
}

#: Ordered pairs (lower, upper): fitted as the lower one and a positive width, so that the
#: fitted values are ordered by construction (austenite is the stiffer phase: D_M < D_A).
_PAIRS = (("A_S", "A_F"), ("M_F", "M_S"), ("sigma_S_cr", "sigma_F_cr"), ("D_M", "D_A"))
_MIN_WIDTH = {"A_F": 0.2, "M_S": 0.2, "sigma_F_cr": 1.0, "D_A": 100.0}


class _Coordinates:
    """Map between physical parameter values and the optimiser's coordinates in [0, 1].

    Coordinate k is (q_k - lo_k) / (hi_k - lo_k) with q_k the parameter itself, except for
    the lower member of an ordered pair whose upper member is fitted too: its coordinate
    is its position s in [0, 1] inside [lo_lower, min(hi_lower, upper - min_width)], so
    that both members stay inside their own bounds and ordered for every coordinate
    vector. A pair member fitted alone has its bounds cut at the held partner's value.
    """

    def __init__(self, names: Sequence[str], bounds: dict[str, tuple[float, float]],
                 base: Parameters) -> None:
        self.names = tuple(names)
        self.base = base
        self.bounds: dict[str, tuple[float, float]] = {}
        self.lower_of: dict[str, tuple[str, float]] = {}  # lower -> (upper, min width)
        for n in self.names:
            if n not in bounds:
                raise ValueError(f"no bounds for fitted parameter {n!r}")
            b_lo, b_hi = (float(b) for b in bounds[n])
            if not b_lo < b_hi:
                raise ValueError(f"{n}: empty bounds {b_lo}..{b_hi}")
            self.bounds[n] = (b_lo, b_hi)
        for lower, upper in _PAIRS:
            w = _MIN_WIDTH[upper]
            has_l, has_u = lower in self.names, upper in self.names
            if has_l and has_u:
                l_lo, _ = self.bounds[lower]
                u_lo, u_hi = self.bounds[upper]
                u_lo = max(u_lo, l_lo + 1.001 * w)
                if not u_lo < u_hi:
                    raise ValueError(f"{upper}: bounds leave no room above {lower}")
                self.bounds[upper] = (u_lo, u_hi)
                self.lower_of[lower] = (upper, w)
            elif has_l:
                l_lo, l_hi = self.bounds[lower]
                l_hi = min(l_hi, getattr(base, upper) - w)
                if not l_lo < l_hi:
                    raise ValueError(f"{lower}: bounds leave no room below the held "
                                     f"{upper} = {getattr(base, upper)}")
                self.bounds[lower] = (l_lo, l_hi)
            elif has_u:
                u_lo, u_hi = self.bounds[upper]
                u_lo = max(u_lo, getattr(base, lower) + w)
                if not u_lo < u_hi:
                    raise ValueError(f"{upper}: bounds leave no room above the held "
                                     f"{lower} = {getattr(base, lower)}")
                self.bounds[upper] = (u_lo, u_hi)
        self.lo = np.array([self.bounds[n][0] for n in self.names])
        self.hi = np.array([self.bounds[n][1] for n in self.names])
        for n in self.lower_of:
            k = self.names.index(n)
            self.lo[k], self.hi[k] = 0.0, 1.0

    def _lower_range(self, lower: str, upper_value: float) -> tuple[float, float]:
        _, w = self.lower_of[lower]
        l_lo, l_hi = self.bounds[lower]
        return l_lo, min(l_hi, upper_value - w)

    def to_values(self, z: np.ndarray) -> dict[str, float]:
        q = self.lo + np.asarray(z, dtype=float) * (self.hi - self.lo)
        vals = {n: float(v) for n, v in zip(self.names, q, strict=True)}
        for lower, (upper, _) in self.lower_of.items():
            a, b = self._lower_range(lower, vals[upper])
            vals[lower] = a + vals[lower] * (b - a)
        return vals

    def to_z(self, values: dict[str, float]) -> np.ndarray:
        q = []
        for n in self.names:
            v = float(np.clip(values[n], *self.bounds[n]))
            if n in self.lower_of:
                upper = self.lower_of[n][0]
                a, b = self._lower_range(n, float(np.clip(values[upper], *self.bounds[upper])))
                v = (v - a) / (b - a)
            q.append(v)
        z = (np.array(q) - self.lo) / (self.hi - self.lo)
        return np.clip(z, 1e-6, 1.0 - 1e-6)

    def params(self, z: np.ndarray) -> Parameters:
        return Parameters.from_dict(self.to_values(z), self.base)

    def at_bound(self, values: dict[str, float], rel: float = 1e-3) -> list[str]:
        """Fitted parameters within ``rel`` of the width of their bounds from a bound."""
        out = []
        for n in self.names:
            lo, hi = self.bounds[n]
            if n in self.lower_of:
                upper, w = self.lower_of[n]
                hi = min(hi, values[upper] - w)
            tol = rel * (hi - lo)
            if values[n] - lo < tol or hi - values[n] < tol:
                out.append(n)
        return out


@dataclass
class CurveFit:
    """Per-curve result: name, stress [MPa], offset [fraction] and rms_strain [fraction]
    over all ``n_points`` points; ``n_fit`` points were used by the fit (subsampling)."""

    name: str
    stress: float
    offset: float
    rms_strain: float
    n_points: int
    n_fit: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"file": self.name, "stress": self.stress, "offset": self.offset,
                "rms_strain": self.rms_strain, "n_points": self.n_points,
                "n_fit": self.n_fit or self.n_points}


@dataclass
class FitResult:
    """Outcome of :func:`fit`. ``params`` holds the fitted values over ``base``."""

    params: Parameters
    names: tuple[str, ...]
    fitted: dict[str, float]
    initial: dict[str, float]
    bounds: dict[str, tuple[float, float]]
    at_bound: list[str]
    cost: float
    curves: list[CurveFit]
    nfev: int
    runtime_s: float
    message: str
    options: dict[str, Any]
    starts: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        return {
            "fitted": self.fitted,
            "initial": self.initial,
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "at_bound": self.at_bound,
            "cost": self.cost,
            "curves": [c.to_dict() for c in self.curves],
            "nfev": self.nfev,
            "runtime_s": self.runtime_s,
            "message": self.message,
            "options": self.options,
            "starts": self.starts,
            "parameters": self.params.to_dict(),
        }


def residuals(p: Parameters, curves: Sequence[Curve], start: str = "cycled"
              ) -> tuple[np.ndarray, list[float]]:
    """Offset-corrected strain residuals (simulated + offset - measured) of all curves,
    concatenated, and the per-curve offsets (least squares: mean(measured - simulated))."""
    parts, offsets = [], []
    for c in curves:
        sim = simulate_curve(p, c, start)
        off = float(np.mean(c.strain - sim))
        parts.append(sim + off - c.strain)
        offsets.append(off)
    return np.concatenate(parts), offsets


def evaluate(p: Parameters, curves: Sequence[Curve], start: str = "cycled"
             ) -> list[CurveFit]:
    """Per-curve offset and RMS strain residual [fraction] of ``p`` on ``curves``."""
    out = []
    for c in curves:
        sim = simulate_curve(p, c, start)
        off = float(np.mean(c.strain - sim))
        r = sim + off - c.strain
        out.append(CurveFit(c.name, c.stress, off, float(np.sqrt(np.mean(r * r))), r.size))
    return out


def _level_temperature(T: np.ndarray, f: np.ndarray, level: float, heating: bool) -> float:
    """Temperature where the normalised strain f (1 = martensite, 0 = austenite) crosses
    ``level`` on a branch, with f made monotone in T (running extreme)."""
    order = np.argsort(T)
    Ts, fs = T[order], f[order]
    if heating:  # f decreases with T
        fs = np.minimum.accumulate(fs)
        return float(np.interp(level, fs[::-1], Ts[::-1]))
    fs = np.maximum.accumulate(fs[::-1])[::-1]  # cooling branch, f decreasing with T too
    return float(np.interp(level, fs[::-1], Ts[::-1]))


def shape_guess(curves: Sequence[Curve], base: Parameters | None = None) -> dict[str, float]:
    """Initial values from the curve shapes: the 10 % / 90 % transformation temperatures
    of every branch, converted to the start / finish of a cosine law (10 % of a cosine
    transformation is reached at 20.5 % of its span), then straight lines in the stress
    (Clausius-Clapeyron: start = A_S + sigma / C_A on heating, M_S + (sigma -
    sigma_S_cr) / C_M on cooling) fitted by least squares over the curves."""
    base = base or Parameters.thesis()
    r10 = math.acos(0.8) / math.pi  # cosine law: 10 % transformed at r10 of the span
    rows_h, rows_c, amp, sig = [], [], [], []
    for c in curves:
        T, e, k = c.temperature, c.strain, c.i_max
        e_hot = float(np.min(e))
        th, eh = T[: k + 1], e[: k + 1]
        tc, ec = T[k + 1:], e[k + 1:]
        e_cold_h = float(np.median(eh[: max(3, eh.size // 50)]))
        span_h = e_cold_h - e_hot
        if span_h <= 0 or tc.size < 4:
            continue
        fh = (eh - e_hot) / span_h
        t90 = _level_temperature(th, fh, 0.9, True)
        t10 = _level_temperature(th, fh, 0.1, True)
        e_cold_c = float(np.median(ec[-max(3, ec.size // 50):]))
        fc = (ec - e_hot) / max(e_cold_c - e_hot, 1e-9)
        c10 = _level_temperature(tc, fc, 0.1, False)
        c90 = _level_temperature(tc, fc, 0.9, False)
        w_h = (t10 - t90) / (1.0 - 2.0 * r10)
        w_c = (c10 - c90) / (1.0 - 2.0 * r10)
        rows_h.append((c.stress, t90 - r10 * w_h, t10 + r10 * w_h))
        rows_c.append((c.stress, c10 + r10 * w_c, c90 - r10 * w_c))
        amp.append(span_h)
        sig.append(c.stress)
    g = {k: getattr(base, k) for k in DEFAULT_FIT}
    if len(rows_h) >= 2 and np.ptp([r[0] for r in rows_h]) > 1.0:
        a_s, a_f, inv_ca = _two_lines(rows_h)
        m_hi, m_lo, inv_cm = _two_lines(rows_c)
        if inv_ca > 0:
            g["C_A"] = 1.0 / inv_ca
            g["A_S"], g["A_F"] = a_s, max(a_f, a_s + 1.0)
        if inv_cm > 0:
            c_m = 1.0 / inv_cm
            g["C_M"] = c_m
            # start line intercept = M_S - sigma_S_cr / C_M; keep the base sigma_S_cr
            s_s = min(base.sigma_S_cr, 0.5 * min(sig))
            g["sigma_S_cr"] = s_s
            g["M_S"] = m_hi + s_s / c_m
            # finish line intercept = M_S - sigma_F_cr / C_M
            g["sigma_F_cr"] = max((g["M_S"] - m_lo) * c_m, s_s + 5.0)
            t_end = min(r[2] for r in rows_c)
            g["M_F"] = min(t_end, g["M_S"] - 2.0)
    if amp:
        g["eps_L"] = float(np.clip(np.median(amp), 0.006, 0.09))
    return g


def _two_lines(rows: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    """Least squares for start_k = a + s_k b, finish_k = c + s_k b (common slope b):
    returns (a, c, b)."""
    A, y = [], []
    for s, t0, t1 in rows:
        A.append((1.0, 0.0, s))
        y.append(t0)
        A.append((0.0, 1.0, s))
        y.append(t1)
    sol = np.linalg.lstsq(np.array(A), np.array(y), rcond=None)[0]
    return float(sol[0]), float(sol[1]), float(sol[2])


def fit(curves: Sequence[Curve], names: Sequence[str] = DEFAULT_FIT,
        base: Parameters | None = None, bounds: dict[str, tuple[float, float]] | None = None,
        initial: dict[str, float] | None = None, loss: str = "soft_l1",
        f_scale: float = 1e-3, max_points: int | None = None, max_nfev: int = 400,
        n_starts: int = 4, explore_nfev: int = 40, start: str = "cycled",
        diff_step: float = 1e-6, seed: int = 0,
        progress: TextIO | Callable[[str], None] | str | None = "stderr") -> FitResult:
    """Identify ``names`` from the curves with ``scipy.optimize.least_squares``.

    Coordinates are scaled to [0, 1] within the bounds; the lower member of an ordered
    pair (A_S < A_F, M_F < M_S, sigma_S_cr < sigma_F_cr, D_M < D_A) is fitted as its
    position below the upper one, so the result is ordered by construction.
    Residuals: offset-corrected strains of :func:`residuals`, robust ``loss`` with
    ``f_scale`` [strain]; Jacobian by forward differences with relative step
    ``diff_step`` on the [0, 1] coordinates (the simulated strain is C1 in the
    parameters inside a zone sequence, see :func:`simulate_branches`).
    Global stage: ``n_starts`` starting points (the shape guess of :func:`shape_guess`,
    ``initial``/``base`` values and random perturbations of the shape guess) are each run
    for ``explore_nfev`` evaluations; the best is then polished for up to ``max_nfev``.
    ``max_points`` subsamples every curve (the reported residuals use all points).
    Progress (stage, iteration, cost, evaluations) goes to ``progress``: a stream, a
    callable taking a line, ``"stderr"`` (the default: ``sys.stderr`` at call time) or
    None (silent).
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    base = base or Parameters.thesis()
    names = tuple(names)
    unknown = sorted(set(names) - set(Parameters.field_names()))
    if unknown:
        raise ValueError(f"unknown parameter(s) to fit: {', '.join(unknown)}")
    bnds = dict(DEFAULT_BOUNDS)
    if bounds:
        bnds.update({k: (float(v[0]), float(v[1])) for k, v in bounds.items()})
    coords = _Coordinates(names, bnds, base)
    used = [c.subsample(max_points) for c in curves]
    say = _sayer(progress)

    n_eval = [0]

    def fun(z: np.ndarray) -> np.ndarray:
        n_eval[0] += 1
        try:
            p = coords.params(z)
        except ValueError:
            return np.full(sum(c.temperature.size for c in used), 1.0)
        r, _ = residuals(p, used, start)
        return r

    guess = shape_guess(curves, base)
    shape_vals = {**base.to_dict(), **guess}
    starts_vals: list[tuple[str, dict[str, float]]] = []
    if initial:
        starts_vals.append(("initial", {**base.to_dict(), **initial}))
    starts_vals += [("shape", shape_vals), ("base", base.to_dict())]
    rng = np.random.default_rng(seed)
    z_shape = coords.to_z(shape_vals)
    while len(starts_vals) < n_starts:
        z = np.clip(z_shape + rng.normal(0.0, 0.1, z_shape.size), 1e-6, 1 - 1e-6)
        starts_vals.append((f"random{len(starts_vals)}", coords.to_values(z)))
    starts_vals = starts_vals[: max(n_starts, 1)]

    opts: dict[str, Any] = dict(loss=loss, f_scale=f_scale, diff_step=diff_step,
                                bounds=(0.0, 1.0), x_scale=1.0, method="trf")
    stage = {"label": "", "iteration": 0, "t": 0.0}

    def callback(intermediate_result: Any) -> None:
        stage["iteration"] += 1
        now = time.perf_counter()
        if now - stage["t"] >= 0.5:
            stage["t"] = now
            say(f"  {stage['label']}: iteration {stage['iteration']}, "
                f"cost {float(intermediate_result.cost):.6g}, {n_eval[0]} evaluations")

    if "callback" in inspect.signature(least_squares).parameters:  # scipy >= 1.16
        opts["callback"] = callback

    def run(label: str, z0: np.ndarray, nfev: int) -> Any:
        stage.update(label=label, iteration=0, t=time.perf_counter())
        return least_squares(fun, z0, max_nfev=nfev, **opts)

    explored = []
    for label, vals in starts_vals:
        z0 = coords.to_z(vals)
        c0 = _robust_cost(fun(z0), loss, f_scale)
        if len(starts_vals) > 1:
            res = run(f"start {label}", z0, explore_nfev)
            z1, c1 = res.x, float(res.cost)
            say(f"start {label}: cost {c0:.6g} -> {c1:.6g} ({n_eval[0]} evaluations)")
        else:
            z1, c1 = z0, c0
        explored.append({"start": label, "initial": coords.to_values(z0),
                         "initial_cost": c0, "cost": c1, "_z": z1})
    explored.sort(key=lambda d: d["cost"])
    say(f"polishing from start {explored[0]['start']} (cost {explored[0]['cost']:.6g})")
    res = run("polish", explored[0]["_z"], max_nfev)
    say(f"polish: cost {float(res.cost):.6g} after {n_eval[0]} evaluations: {res.message}")
    p_fit = coords.params(res.x)
    fitted = {n: float(getattr(p_fit, n)) for n in names}
    per_curve = evaluate(p_fit, curves, start)
    for cf, u in zip(per_curve, used, strict=True):
        cf.n_fit = int(u.temperature.size)
    at_bound = coords.at_bound(fitted)
    if at_bound:
        say(f"warning: at a bound (not determined by the data within the bounds): "
            f"{', '.join(at_bound)}")
    init_vals = explored[0]["initial"]
    return FitResult(
        params=p_fit, names=names, fitted=fitted,
        initial={n: float(init_vals[n]) for n in names},
        bounds={n: coords.bounds[n] for n in names}, at_bound=at_bound,
        cost=float(res.cost), curves=per_curve,
        nfev=n_eval[0], runtime_s=time.perf_counter() - t0, message=str(res.message),
        options={"loss": loss, "f_scale": f_scale, "max_points": max_points,
                 "max_nfev": max_nfev, "n_starts": n_starts, "explore_nfev": explore_nfev,
                 "start": start, "diff_step": diff_step, "seed": seed},
        starts=[{k: v for k, v in d.items() if k != "_z"} for d in explored],
    )


def _robust_cost(r: np.ndarray, loss: str, f_scale: float) -> float:
    """0.5 sum f_scale^2 rho((r / f_scale)^2): the cost least_squares reports."""
    z = (r / f_scale) ** 2
    if loss == "linear":
        rho = z
    elif loss == "soft_l1":
        rho = 2.0 * (np.sqrt(1.0 + z) - 1.0)
    elif loss == "huber":
        rho = np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    elif loss == "cauchy":
        rho = np.log1p(z)
    elif loss == "arctan":
        rho = np.arctan(z)
    else:
        raise ValueError(f"unknown loss {loss!r}")
    return 0.5 * f_scale ** 2 * float(np.sum(rho))


def _sayer(progress: TextIO | Callable[[str], None] | str | None) -> Callable[[str], None]:
    if progress == "stderr":
        progress = sys.stderr
    if progress is None:
        return lambda msg: None
    if callable(progress) and not hasattr(progress, "write"):
        return progress  # type: ignore[return-value]

    def say(msg: str) -> None:
        progress.write(msg + "\n")  # type: ignore[union-attr]
        progress.flush()  # type: ignore[union-attr]
    return say
