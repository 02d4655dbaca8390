"""Dither and minor-loop experiments on the plant (MODEL.md section 6 (a), (b); issue 12).

No rclpy. The inputs of the memory tests (``test_model_memory``) and of the runner's
``memory`` protocol (``sma_controller.experiments.protocols_memory``), written once:

* :func:`mid_window_v2`: the mean V^2 that holds the wire in the middle of a
  transformation window, computed from the lumped steady state (not guessed);
* :func:`dither_voltage`: constant, tick-by-tick alternation of V^2 by +-10 % / +-50 %,
  20 Hz PWM of the same mean;
* :func:`dither_run`: strain, xi, T1 after ``seconds`` of one input;
* :func:`minor_loop`: heat into a window, reverse for a moment, go on, and compare with
  the uninterrupted branch at the same temperature (the return-point closure).

Units: MODEL.md section 1 (V, V^2, degC, MPa, s; strain as a fraction).
"""

from __future__ import annotations

import math

import numpy as np

from sma_plant.model.kinetics import DEFAULT_MEMORY, Memory
from sma_plant.model.actuator import Actuator
from sma_plant.model.parameters import Parameters
from sma_plant.model.constitutive import resistance, rest_fractions, rest_strain, strain
from sma_plant.model.thermal import steady_temperatures

DT = 0.005
#: the inputs of MODEL.md 6 (a) and their strain tolerances against the constant input
INPUTS = {"const": 0.0, "dither10": 2e-4, "dither50": 2e-4, "pwm20": 5e-4}
WINDOWS = ("austenite", "martensite")


def mid_window_v2(p: Parameters, sigma: float, window: str, h: float) -> tuple[float, float]:
    """(mean V^2 [V^2], T1 [degC]) that hold the wire in the middle of the austenite
    (``window='austenite'``, heating) or stress-induced martensite (``'martensite'``,
    cooling) window at ``sigma`` [MPa]: the steady power of the lumped model for that T1
    (:func:`steady_temperatures`: the thermal resistances in series) times R_el at the
    fractions of the window's middle (xi = 0.5 on the major loop's cosine law)."""
    lo, hi = p.austenite_window(sigma) if window == "austenite" else p.martensite_window(sigma)
    T1 = 0.5 * (lo + hi)
    r_total = steady_temperatures(p, 1.0, h, p.T_inf)[0] - p.T_inf  # [K/W]
    if window == "austenite":  # heating from the martensitic rest state
        xs0, xt0 = rest_fractions(p, sigma)
        xs, xt = 0.5 * xs0, 0.5 * xt0
        ref = Memory.at(p, p.T_inf, sigma, xs0, xt0, rest_strain(p, sigma, xs0, xt0))
    elif window == "martensite":  # cooling from full austenite: half detwinned martensite
        xs, xt = 0.5, 0.0
        ref = Memory.at(p, p.T_inf, sigma, 1.0, 0.0, rest_strain(p, sigma, 1.0, 0.0))
    else:
        raise ValueError(f"window: austenite or martensite, got {window!r}")
    eps = strain(p, sigma, T1, xs, xt, ref)
    return (T1 - p.T_inf) / r_total * resistance(p, eps, xs + xt), T1


def dither_voltage(kind: str, v2: float, k: int) -> float:
    """Voltage [V] of tick k for an input of mean V^2 ``v2``: ``const``; ``dither10`` /
    ``dither50``: V^2 alternated tick by tick by +-10 % / +-50 %; ``pwm20``: a 20 Hz PWM
    (period 10 ticks of 5 ms: 5 on at 2 v2, 5 off)."""
    if kind == "const":
        return math.sqrt(v2)
    if kind == "dither10":
        return math.sqrt(v2 * (1.1 if k % 2 else 0.9))
    if kind == "dither50":
        return math.sqrt(v2 * (1.5 if k % 2 else 0.5))
    if kind == "pwm20":
        return math.sqrt(2.0 * v2) if k % 10 < 5 else 0.0
    raise ValueError(f"input: one of {', '.join(INPUTS)}, got {kind!r}")


def heat_to_austenite(act: Actuator) -> None:
    """1 V until fully austenitic and 5 K above the finish (start of a cooling test)."""
    finish = act.params.austenite_window(act.sigma)[1]
    while act.state.xi > 0.0 or act.state.T1 < finish + 5.0:
        act.step(1.0, DT)


def enter_austenite_window(act: Actuator, volts: float = 0.8) -> None:
    """``volts`` until 5 % of the martensite has transformed."""
    while act.state.xi > 0.95:
        act.step(volts, DT)


def dither_run(sigma: float, window: str, kind: str, memory: str = DEFAULT_MEMORY,
               seconds: float = 300.0, h: float = 15.0,
               params: Parameters | None = None) -> dict[str, float]:
    """The no-noise plant at ``sigma`` [MPa], ``h``: for the martensite window first
    heated to full austenite (1 V), then ``seconds`` of the input ``kind`` at the window's
    mean V^2. Returns strain, xi, T1 at the end, the mean V^2 and the plant's zone
    changes during the input."""
    p = params or Parameters.thesis()
    v2, t_mid = mid_window_v2(p, sigma, window, h)
    act = Actuator(p, sigma=sigma, h=h, noise=False, memory=memory)
    if window == "martensite":
        heat_to_austenite(act)
    changes = 0
    z = act.zone
    for k in range(int(round(seconds / DT))):
        s = act.step(dither_voltage(kind, v2, k), DT)
        changes += s.zone != z
        z = s.zone
    s = act.state
    return {"strain": s.strain, "xi": s.xi, "T1": s.T1, "v2_mean": v2, "T1_mid": t_mid,
            "zone_changes": changes}


def _branch(act: Actuator, drive: float, pause: tuple[float, float] | None,
            pause_drive: float, seconds: float):
    T, E, X = [], [], []
    extreme = []
    for k in range(int(round(seconds / DT))):
        t = k * DT
        paused = pause is not None and pause[0] <= t < pause[1]
        s = act.step(pause_drive if paused else drive, DT)
        if pause is not None and t < pause[0]:
            extreme.append(s.T1)
        if pause is None or t >= pause[1]:
            T.append(s.T1)
            E.append(s.strain)
            X.append(s.xi)
    return np.array(T), np.array(E), np.array(X), extreme


def minor_loop(branch: str, memory: str = DEFAULT_MEMORY, sigma: float = 200.0,
               h: float = 15.0, pause_s: float = 0.5, past: float = 3.0,
               params: Parameters | None = None) -> dict[str, float]:
    """MODEL.md 6 (b). ``branch='heating'``: 0.8 V from rest until xi = 0.5, ``pause_s``
    at 0 V (the wire cools a few kelvin, not into the martensite window), 0.8 V again;
    ``'cooling'``: from full austenite at 0 V until xi = 0.5, ``pause_s`` at 0.6 V, 0 V
    again. Returns the reversal [K], the largest change of xi before the wire is back at
    its previous extreme temperature, and ``miss``: |strain - the uninterrupted branch's
    strain at the same T1| ``past`` kelvin beyond the previous extreme."""
    p = params or Parameters.thesis()
    heating = branch == "heating"
    if branch not in ("heating", "cooling"):
        raise ValueError(f"branch: heating or cooling, got {branch!r}")
    drive, pause_drive = (0.8, 0.0) if heating else (0.0, 0.6)

    def start() -> Actuator:
        a = Actuator(p, sigma=sigma, h=h, noise=False, memory=memory)
        if not heating:
            heat_to_austenite(a)
        return a

    act = start()
    k = 0
    while (act.state.xi > 0.5) if heating else (act.state.xi < 0.5):
        act.step(drive, DT)
        k += 1
    t0 = k * DT
    seconds = t0 + (30.0 if heating else 40.0)
    T_ref, E_ref, _, _ = _branch(start(), drive, None, pause_drive, seconds)
    T, E, X, before = _branch(start(), drive, (t0, t0 + pause_s), pause_drive, seconds)
    sign = 1.0 if heating else -1.0
    t_ext = max(before) if heating else min(before)
    reversal = sign * (t_ext - T[0])
    back = int(np.argmax(sign * T > sign * t_ext))
    beyond = int(np.argmax(sign * T > sign * t_ext + past))
    mono = np.maximum.accumulate(sign * T_ref)
    eps_ref = float(np.interp(sign * T[beyond], mono, E_ref))
    return {"reversal_K": float(reversal), "T1_extreme": float(t_ext),
            "xi_change_until_back": float(np.ptp(X[:back])) if back > 0 else 0.0,
            "T1_compared": float(T[beyond]), "strain": float(E[beyond]),
            "strain_uninterrupted": eps_ref, "miss": abs(float(E[beyond]) - eps_ref)}
