"""Simulated curves from a parameter set: the kinetics stepper, branch and curve
simulation, synthetic data. (Part of the ``sma_plant.identify`` package.)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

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

from sma_plant.identify.curves import Curve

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
