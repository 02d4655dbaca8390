"""Parameter identification from measured strain-temperature curves (no rclpy).

The thesis tuned its model by hand until simulated strain recovery curves at constant
load matched measured ones (thesis 5.4.2, figure 32, Table 4). This module automates it:

* :func:`read_curve` reads one measured curve (one heating and the cooling back at a
  dead load): the flexinol format (header ``Temperature Strain Stress``, whitespace
  separated) or CSV (header ``temperature,strain,stress``, optionally ``time``).
* :class:`KineticsStepper` runs the plant's transformation kinetics quasi-statically at a
  prescribed wire temperature T1 and stress: the zone from :func:`sma_plant.model.plant_zone`,
  the zone-entry memory as in ``Actuator._substep`` (MODEL.md section 6), the fractions
  from :func:`sma_plant.model.fractions` and the strain from :func:`sma_plant.model.strain`.
  No equation is copied here; the thermal model plays no part (quasi-static = infinitely
  slow heating, so T1 is the measured temperature). Memory rule (MODEL.md 6, issue 12):
  the stepper renews the anchor at every zone change (the zone-entry rule). On the paths
  the identification simulates (monotone branches, each zone entered once per branch and
  re-entered only after another law has transformed: a heating after a cooling) the
  return-point rule renews every anchor at the same steps and every law only advances,
  so both rules give the same strains (``test_identify`` checks the stepper against a slow
  ``Actuator`` cycle on both rules); the identification therefore has no memory option.
* :func:`simulate_curve` simulates a curve's heating and cooling branches at its stress,
  :func:`synthesize_curves` generates noisy curves from known parameters (for tests).
* :func:`fit` identifies A_S, A_F, M_S, M_F, C_A, C_M, eps_L, D_A, D_M, sigma_S_cr,
  sigma_F_cr and Theta (any subset, or chi, via ``names``) with
  ``scipy.optimize.least_squares`` (bounded, robust loss, multi-start), and
  :func:`write_outputs` writes ``params.yaml`` (a ROS 2 parameter file that
  ``Parameters.from_yaml`` and ``plant_node`` load), ``fit.json`` and ``overlay.png``
  (thesis figure 32 style).

Command line::

    python -m sma_plant.identify CURVES... --out DIR [--fit NAMES] [--fix NAME=VALUE]
        [--bound NAME=LO:HI] [--base thesis|dsc|FILE.yaml] [--start cycled|rest]
        [--max-points N] [--starts N] [--max-nfev N] [--loss soft_l1] [--f-scale 1e-3]

Parameters not fitted keep the ``--base`` values (thesis Table 4 by default: the thermal,
electrical and geometric fields are not seen by strain-temperature curves).

Choices (MODEL.md leaves them to the implementer; written down here):

* Stress of a curve: the median of the logged stress [MPa] (robust to the logging noise
  of the dead-load cell; the load is nominally constant).
* Strain is measured from the hot (fully austenitic) length, so the model's absolute
  strain is unknown up to a constant per curve: a per-curve offset c is eliminated
  analytically by least squares, c = mean(measured - simulated) over the points used
  (variable projection). The robust loss then acts on the offset-corrected residuals.
* Branches: a curve is split at its (first) maximum temperature into the heating branch
  (up to and including the maximum) and the cooling branch (after it). Each branch is
  simulated along a monotone path through its sorted temperatures, so that measurement
  noise on the temperature cannot make the kinetics leave and re-enter a zone (a re-entry
  restarts the cosine law from the new entry point, MODEL.md section 5, which a real
  slow heating does not do).
* Zone entries are placed exactly on the zone boundaries (the temperatures of
  ``Parameters.austenite_window`` / ``martensite_window``, M_S, M_F are inserted into the
  path, a hair inside the new zone). This is the limit of ``Actuator`` at infinitely slow
  heating, and it makes the simulated strain a continuous (C1 inside a regime) function of
  the transformation temperatures, so that finite-difference Jacobians are meaningful.
* Start state: ``start="cycled"`` (default) starts from the model's rest state
  (MODEL.md section 6) at the curve's lowest heating temperature, runs one unrecorded
  heating and cooling cycle over the curve's temperature range and then the measured
  heating and cooling: a trained wire measured under a dead load starts its heating
  from the state its previous cooling at that load left. ``start="rest"`` starts the
  measured heating directly from the rest state.
* Fitted set: the issue's list plus Theta (see :data:`DEFAULT_FIT`). Constant-stress
  curves with per-curve offsets see the moduli only through (1/D_M - 1/D_A) sigma and
  Theta / D, so D_A and D_M are bounded to NiTi-like ranges; parameters that end on a
  bound are listed in ``fit.json`` (``at_bound``) and warned about. On the five Flexinol
  curves D_M ends on its upper bound and sigma_S_cr on 0: hold them (``--fix``) at
  tensile-test values if you have them.

Units: MODEL.md section 1 (degC, MPa, MPa/degC, strain as a fraction).
"""

from __future__ import annotations

import argparse
import csv
import inspect
import json
import math
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from sma_plant.model import (
    ZONE_NONE,
    Memory,
    Parameters,
    fractions,
    plant_zone,
    rest_fractions,
    rest_strain,
    strain,
)

# --------------------------------------------------------------------------------------
# Measured curves


@dataclass
class Curve:
    """One measured curve: a heating and the cooling back at a (nominally) constant load.

    ``temperature`` [degC], ``strain`` [fraction, from the hot length], ``stress_log``
    [MPa] as logged, ``time`` [s] or None; ``stress`` [MPa] is the median of the log.
    """

    name: str
    temperature: np.ndarray
    strain: np.ndarray
    stress_log: np.ndarray
    time: np.ndarray | None = None
    stress: float = field(init=False)

    def __post_init__(self) -> None:
        self.temperature = np.asarray(self.temperature, dtype=float)
        self.strain = np.asarray(self.strain, dtype=float)
        self.stress_log = np.asarray(self.stress_log, dtype=float)
        n = self.temperature.size
        if n < 4:
            raise ValueError(f"{self.name}: a curve needs at least 4 points, got {n}")
        if self.strain.size != n or self.stress_log.size != n:
            raise ValueError(f"{self.name}: columns of different lengths")
        for label, arr in (("temperature", self.temperature), ("strain", self.strain),
                           ("stress", self.stress_log)):
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{self.name}: non-finite {label} values")
        if np.max(np.abs(self.strain)) >= 0.2:
            raise ValueError(
                f"{self.name}: strain must be a fraction (0.04 = 4 %), max |strain| = "
                f"{np.max(np.abs(self.strain)):.3g}; was it logged in percent?")
        self.stress = float(np.median(self.stress_log))

    @property
    def i_max(self) -> int:
        """Index of the (first) maximum temperature: the end of the heating branch."""
        return int(np.argmax(self.temperature))

    @property
    def heating(self) -> np.ndarray:
        """Boolean mask of the heating branch (up to and including the maximum)."""
        m = np.zeros(self.temperature.size, dtype=bool)
        m[: self.i_max + 1] = True
        return m

    def subsample(self, max_points: int | None) -> Curve:
        """At most ``max_points`` evenly spaced points, always keeping both ends and the
        maximum temperature (so that the branches keep their ranges)."""
        n = self.temperature.size
        if max_points is None or max_points >= n:
            return self
        if max_points < 4:
            raise ValueError("max_points must be >= 4")
        idx = np.unique(np.concatenate([
            np.round(np.linspace(0, n - 1, max_points)).astype(int), [self.i_max]]))
        return Curve(self.name, self.temperature[idx], self.strain[idx], self.stress_log[idx],
                     None if self.time is None else self.time[idx])


_ALIASES = {
    "temperature": "temperature", "temp": "temperature", "t1": "temperature",
    "strain": "strain", "eps": "strain",
    "stress": "stress", "sigma": "stress",
    "time": "time", "t": "time",
}


def read_curve(path: str | Path) -> Curve:
    """Read a curve file: flexinol format or CSV (see the module docstring).

    The header names the columns (case-insensitive; units in brackets or after an
    underscore, e.g. ``temperature_degC``, are ignored). Required: temperature [degC],
    strain [fraction], stress [MPa]; optional: time [s] (rows are then sorted by time).
    """
    path = Path(path)
    with open(path, encoding="utf-8") as fh:
        lines = [ln for ln in fh.read().splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise ValueError(f"{path}: empty file")
    header = lines[0]
    if "," in header or ";" in header:
        delim = "," if "," in header else ";"
        rows = list(csv.reader(lines, delimiter=delim))
    else:
        rows = [ln.split() for ln in lines]
    names = [_column_name(c) for c in rows[0]]
    cols: dict[str, int] = {}
    for i, n in enumerate(names):
        key = _ALIASES.get(n)
        if key is not None and key not in cols:
            cols[key] = i
    missing = [k for k in ("temperature", "strain", "stress") if k not in cols]
    if missing:
        raise ValueError(
            f"{path}: header {rows[0]!r} lacks column(s) {', '.join(missing)} "
            "(expected Temperature Strain Stress, optionally Time)")
    try:
        data = np.array([[float(r[cols[k]]) for k in cols] for r in rows[1:] if r],
                        dtype=float)
    except (ValueError, IndexError) as exc:
        raise ValueError(f"{path}: malformed data row ({exc})") from None
    if data.ndim != 2 or data.shape[0] == 0:
        raise ValueError(f"{path}: no data rows")
    col = {k: data[:, j] for j, k in enumerate(cols)}
    t = col.get("time")
    if t is not None:
        order = np.argsort(t, kind="stable")
        col = {k: v[order] for k, v in col.items()}
        t = col["time"]
    return Curve(path.name, col["temperature"], col["strain"], col["stress"], t)


def _column_name(raw: str) -> str:
    n = raw.strip().strip('"').lower()
    for sep in ("[", "(", "_", " "):
        n = n.split(sep)[0]
    return n


# --------------------------------------------------------------------------------------
# Quasi-static kinetics (candidate for sma_plant.model, see the module report)


class KineticsStepper:
    """Transformation kinetics at a prescribed wire temperature and stress (no thermal model).

    One :meth:`step` does what ``Actuator._substep`` does around its thermal integration:
    the zone is decided at the start of the step from ``plant_zone`` with the rates of the
    step (MODEL.md section 5), on a zone change the memory takes the state at the start of
    the step, the last state before the change (MODEL.md section 6), and the fractions at
    the end of the step come from ``fractions`` with that zone and memory. ``strain``
    gives eq. 2.9 with the current memory. Temperatures in degC, stresses in MPa.
    """

    __slots__ = ("p", "T1", "sigma", "xi_s", "xi_t", "memory", "zone")

    def __init__(self, p: Parameters, T1: float, sigma: float,
                 xi_s: float | None = None, xi_t: float | None = None) -> None:
        """Start at (T1, sigma) in the rest state of MODEL.md section 6 unless the
        fractions are given (then the strain reference is that of a rest state too)."""
        self.p = p
        self.T1 = float(T1)
        self.sigma = float(sigma)
        if xi_s is None or xi_t is None:
            xi_s, xi_t = rest_fractions(p, self.sigma)
        self.xi_s = float(xi_s)
        self.xi_t = float(xi_t)
        eps = rest_strain(p, self.sigma, self.xi_s, self.xi_t)
        self.memory = Memory.at(p, self.T1, self.sigma, self.xi_s, self.xi_t, eps)
        self.zone = ZONE_NONE

    def strain(self) -> float:
        """Strain [fraction] of the current state (eq. 2.9, MODEL.md section 4)."""
        return strain(self.p, self.sigma, self.T1, self.xi_s, self.xi_t, self.memory)

    def step(self, T1: float, sigma: float | None = None, dT1: float | None = None,
             dsigma: float | None = None) -> float:
        """Move to (T1, sigma) and return the new strain.

        ``dT1`` and ``dsigma`` are the rates used for the zone decision (only their signs
        matter); by default the differences of the step.
        """
        p = self.p
        sig_b = self.sigma if sigma is None else float(sigma)
        if dT1 is None:
            dT1 = T1 - self.T1
        if dsigma is None:
            dsigma = sig_b - self.sigma
        zone = plant_zone(p, self.T1, self.sigma, dT1, dsigma, self.xi_s, self.xi_t)
        if zone != self.zone:
            self.memory = Memory.at(p, self.T1, self.sigma, self.xi_s, self.xi_t,
                                    self.strain())
            self.zone = zone
        self.xi_s, self.xi_t = fractions(p, zone, T1, sig_b, self.memory)[:2]
        self.T1 = float(T1)
        self.sigma = sig_b
        return self.strain()

    def sweep(self, temperatures: np.ndarray, direction: float) -> np.ndarray:
        """Step through monotone ``temperatures`` at constant stress with the zone decided
        for the rate sign ``direction`` (+1 heating, -1 cooling); strains at each.

        Same result as ``step(T, None, direction, 0.0)`` for each T (tested), with the
        loop kept in locals because it is the inner loop of the identification.
        """
        # The loop of step() with locals (this is the identification's inner loop).
        p, sigma = self.p, self.sigma
        T1, xs, xt, mem, zone = self.T1, self.xi_s, self.xi_t, self.memory, self.zone
        eps = strain(p, sigma, T1, xs, xt, mem)
        out = []
        for T in np.asarray(temperatures, dtype=float).tolist():
            if T != T1:
                z = plant_zone(p, T1, sigma, direction, 0.0, xs, xt)
                if z != zone:
                    mem = Memory.at(p, T1, sigma, xs, xt, eps)
                    zone = z
                xs, xt = fractions(p, zone, T, sigma, mem)[:2]
                T1 = T
                eps = strain(p, sigma, T1, xs, xt, mem)
            out.append(eps)
        self.T1, self.xi_s, self.xi_t, self.memory, self.zone = T1, xs, xt, mem, zone
        return np.array(out)


# Distance [degC] inside a zone at which a boundary node is placed: far above rounding
# (1e-13 degC at 100 degC) and far below any resolution that matters.
_EDGE = 1e-7


def boundary_temperatures(p: Parameters, sigma: float) -> tuple[list[float], list[float]]:
    """Wire temperatures [degC] where a zone starts or ends at constant stress ``sigma``:
    (heating, cooling) lists, from ``Parameters.austenite_window`` /
    ``martensite_window``, M_S and M_F (MODEL.md section 5)."""
    return list(p.austenite_window(sigma)), [*p.martensite_window(sigma), p.M_S, p.M_F]


def _path(samples: np.ndarray, edges: Iterable[float], t_from: float, t_to: float,
          direction: float) -> tuple[np.ndarray, np.ndarray]:
    """Monotone path from t_from to t_to through the sample temperatures and the zone
    edges (each moved a hair in the direction of motion, i.e. inside the new zone).
    Returns (path, index of every sample in the path)."""
    lo, hi = min(t_from, t_to), max(t_from, t_to)
    e = np.array([x + direction * _EDGE for x in edges], dtype=float)
    e = e[(e > lo) & (e < hi)]
    nodes = np.unique(np.concatenate([samples, e, [t_from, t_to]]))
    if direction < 0:
        nodes = nodes[::-1]
        idx = nodes.size - 1 - np.searchsorted(nodes[::-1], samples)
    else:
        idx = np.searchsorted(nodes, samples)
    return nodes, idx


def simulate_branches(p: Parameters, sigma: float, heat_T: np.ndarray, cool_T: np.ndarray,
                      start: str = "cycled") -> tuple[np.ndarray, np.ndarray]:
    """Quasi-static strain [fraction] at the heating temperatures ``heat_T`` and cooling
    temperatures ``cool_T`` [degC] at constant ``sigma`` [MPa].

    The path: rest state at min(heat_T); for ``start="cycled"`` one unrecorded cycle up
    to the top temperature and back; then heating up to max(heat_T, cool_T) and cooling
    down to min(cool_T). See the module docstring for the choices.
    """
    if start not in ("cycled", "rest"):
        raise ValueError(f"start must be 'cycled' or 'rest', got {start!r}")
    heat_T = np.asarray(heat_T, dtype=float)
    cool_T = np.asarray(cool_T, dtype=float)
    t_lo = float(heat_T.min())
    t_top = float(max(heat_T.max(), cool_T.max() if cool_T.size else -math.inf))
    t_end = float(cool_T.min()) if cool_T.size else t_top
    up, down = boundary_temperatures(p, sigma)
    wire = KineticsStepper(p, t_lo, sigma)
    if start == "cycled":
        empty = np.empty(0)
        wire.sweep(_path(empty, up, t_lo, t_top, 1.0)[0], 1.0)
        wire.sweep(_path(empty, down, t_top, t_lo, -1.0)[0], -1.0)
    nodes, idx = _path(heat_T, up, t_lo, t_top, 1.0)
    eps_h = wire.sweep(nodes, 1.0)[idx]
    if cool_T.size:
        nodes, idx = _path(cool_T, down, t_top, t_end, -1.0)
        eps_c = wire.sweep(nodes, -1.0)[idx]
    else:
        eps_c = np.empty(0)
    return eps_h, eps_c


def simulate_curve(p: Parameters, curve: Curve, start: str = "cycled") -> np.ndarray:
    """Simulated strain [fraction, absolute] at every point of ``curve`` (its stress,
    its temperatures, split into branches at the maximum temperature)."""
    T = curve.temperature
    k = curve.i_max
    eps_h, eps_c = simulate_branches(p, curve.stress, T[: k + 1], T[k + 1:], start)
    return np.concatenate([eps_h, eps_c])


def synthesize_curves(params: Parameters, stresses: Sequence[float], noise_std: float = 1e-4,
                      seed: int | None = 0, n_points: int = 200,
                      t_low: float | None = None, t_high: float | None = None,
                      temperature_noise: float = 0.0, stress_noise: float = 1.0,
                      offset_std: float = 0.0, start: str = "cycled") -> list[Curve]:
    """Curves generated by the quasi-static model itself, as a test bench for :func:`fit`.

    Per stress [MPa]: a heating from ``t_low`` to ``t_high`` and the cooling back,
    ``n_points`` evenly spaced temperatures per branch [degC] (optionally with Gaussian
    temperature noise of std ``temperature_noise``); strain measured from the hot length
    (minus the model strain at ``t_high``) plus a random offset of std ``offset_std`` and
    white Gaussian noise of std ``noise_std`` [fraction]; the logged stress scatters with
    std ``stress_noise`` [MPa] around the true one. Defaults for the range: from
    M_F - 10 to A_F + max(stress)/C_A + 15 degC.
    """
    rng = np.random.default_rng(seed)
    if t_low is None:
        t_low = params.M_F - 10.0
    if t_high is None:
        t_high = params.austenite_window(max(stresses))[1] + 15.0
    out: list[Curve] = []
    for sigma in stresses:
        heat = np.linspace(t_low, t_high, n_points)
        cool = np.linspace(t_high, t_low, n_points)[1:]
        T = np.concatenate([heat, cool])
        if temperature_noise > 0.0:
            T = T + rng.normal(0.0, temperature_noise, T.size)
            T[n_points - 1] = t_high + 3.0 * temperature_noise  # keep the branch split
        k = int(np.argmax(T))
        eps_h, eps_c = simulate_branches(params, float(sigma), T[: k + 1], T[k + 1:], start)
        eps = np.concatenate([eps_h, eps_c])
        eps = eps - eps[k] + rng.normal(0.0, offset_std) + rng.normal(0.0, noise_std, eps.size)
        s_log = float(sigma) + rng.normal(0.0, stress_noise, eps.size)
        out.append(Curve(f"synthetic_{sigma:g}MPa", T, eps, s_log))
    return out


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
