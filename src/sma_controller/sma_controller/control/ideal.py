"""The physical limits of a strain step (no rclpy): the bang-bang time and the energy of an
ideal policy with perfect knowledge of the true state and parameters.

Issue 15 (MODEL.md sections 3, 5, 6, 9). A controller of the measured strain can be
compared with what the plant allows: per reference step, from the same plant and starting
state (the plant is deep-copied at the tick of the step), these are

* **time**: the bang-bang policy (V_SAT to contract, 0 V to elongate, until the true
  strain reaches the reference): no controller can reach it sooner
  (``protocols_control.bang_bang_time``);
* **energy**: :class:`IdealPolicy`, which reaches the reference as fast as bang-bang
  (the same voltage until the first crossing) and then holds it at the lowest wire
  temperature that keeps the phase, with the MODEL.md section 5 windows at the true
  load:

  - after a **contraction** the strain holds while T1 stays between the start of the
    stress-induced martensite, T_cool(sigma) = M_S + (sigma - sigma_S_cr)/C_M
    (``Parameters.martensite_window``, 71.4 degC at 200 MPa), and the temperature
    reached (hysteresis): 0 V until T1 has fallen to T_cool + ``margin``, then T1 held
    there;
  - after an **elongation** (0 V until the strain reaches r, inside the martensite band)
    any further cooling forms martensite: T1 held at the temperature of the crossing.

  The hold is a one-tick dead-beat law on the true state: the power that brings T1 to
  its target at the end of the tick, P = Q_12 + m1 c1 (T* - T1)/t_s (Q_12 the heat flow
  into the coating, MODEL.md 3), V = sqrt(P R_el) clamped to [0, V_SAT].

  **Overshoot allowance.** A contraction may go on past r by delta and come back to r by
  cooling on the martensite branch, where the wire is then held colder than T_cool
  (thesis 9.1, zone a: "a little overshoot ... a small excess of austenite"); the
  variable PID does that (``VariablePidOptions.contraction_overshoot``). So that no
  controller inside the overshoot target can beat the limit by that trick, the ideal
  policy tries delta in ``overshoot_candidates`` (0 .. 9e-4, inside the 1e-3 target) by
  simulating a copy of the plant to the end of the step, and keeps the cheapest; the
  first crossing of r, hence the transition time, is the bang-bang one for every delta.

A controller that uses less energy than the ideal policy over a step (from the same state)
by more than :data:`BEAT_TOLERANCE` is a bug in one of them: :func:`beats_ideal`.

:class:`TruthEstimator` gives a closed loop (``sma_controller.experiments.loop.ClosedLoop``) the
true
state as its "estimate" (zero covariance): the ideal policy's perfect knowledge, and a
cheaper loop for controllers that never read the estimate (the fixed PID of thesis 6.2 acts
on the measured strain only; with it the traces are bitwise those with the EKF, tested).

Units: MODEL.md section 1 (degC, MPa, strain fraction, V, W, J, s).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
from sma_plant.model import Actuator, heat_flows

#: [degC] the hold after a contraction sits this far above T_cool(sigma): numerical margin
#: of the dead-beat law (its one-tick error is far below it)
HOLD_MARGIN = 0.02
#: [strain fraction] contraction overshoots tried (module docstring); 9e-4 keeps the
#: overshoot inside the 1e-3 target of issue 15 with one tick to spare. Measured on the
#: square 1..3 % (150/200/250 MPa, h 5/20/35, 100 s steps), the step energy falls
#: monotonically with delta over 0, 3e-4, 6e-4, 9e-4 (by 2-5 J of 20-150 J), so the
#: two ends suffice: the cheapest is always the largest allowed
OVERSHOOT_CANDIDATES = (0.0, 9e-4)
#: relative energy below the ideal policy's that counts as beating it (module docstring):
#: the ideal ends each step at r within one tick of strain; a controller may hold up to the
#: settling band off r, on the colder side, which is worth well under 1 % of a step
BEAT_TOLERANCE = 0.01
#: [strain fraction] the overshoot target of issue 15 (0.1 % strain): the ideal policy is a
#: lower bound for controllers that stay within it; one that overshoots further can hold
#: colder (on the martensite branch after a larger excess of austenite, or past r after an
#: elongation) and legitimately spend less, so :func:`beats_ideal` does not apply to it
OVERSHOOT_MAX = 1e-3
_NO_COV = np.zeros((9, 9))
_NO_COV.setflags(write=False)


class TruthEstimate:
    """The plant's true state in the form of ``sma_ekf.filter.Estimate`` (the fields the
    zone selector, the controllers and ``loop.TraceRecorder`` read): zero covariance, no
    innovation."""

    __slots__ = ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h", "zone",
                 "prediction_zone", "covariance", "innovation", "innovation_variance",
                 "nis", "stale", "tick")

    def __init__(self, s: Any) -> None:
        self.T1, self.T2, self.xi_s, self.xi_t, self.xi = s.T1, s.T2, s.xi_s, s.xi_t, s.xi
        self.strain, self.r_el, self.sigma, self.h = s.strain, s.r_el, s.sigma, s.h
        z = int(s.zone)
        # plant zones 1, 2 -> estimator zones a, b; 3 and 5''' -> c; others none (MODEL.md 8)
        self.zone = {1: 1, 2: 2, 3: 3, 7: 3}.get(z, 0)
        self.prediction_zone = self.zone
        self.covariance = _NO_COV
        self.innovation = 0.0
        self.innovation_variance = 0.0
        self.nis = 0.0
        self.stale = False
        self.tick = int(s.tick)


class TruthEstimator:
    """An "estimator" that returns the plant's true state (:class:`TruthEstimate`) on
    every ``step(voltage, strain_measured, zone)``: perfect knowledge."""

    def __init__(self, plant: Actuator) -> None:
        self.plant = plant
        self.dt = float(plant.params.t_s)

    def step(self, voltage: float, strain_measured: float,
             zone: int | None = None) -> TruthEstimate:
        return TruthEstimate(self.plant.state)


def hold_voltage(plant: Actuator, target: float, dt: float | None = None) -> float:
    """Dead-beat hold [V]: the voltage that brings T1 to ``target`` [degC] at the end of the
    next tick of ``dt`` [s] without transformation (module docstring), in [0, V_SAT]."""
    p = plant.params
    dt = p.t_s if dt is None else dt
    s = plant.state
    q12 = heat_flows(p, 0.0, s.T1, s.T2, s.r_el, plant.h, plant.t_inf, plant.coated)[1]
    power = q12 + p.m1c1 * (target - s.T1) / dt
    if power <= 0.0:
        return 0.0
    return min(p.V_SAT, math.sqrt(power * s.r_el))


class IdealPolicy:
    """The ideal policy of the module docstring as a loop controller
    (``command(t, reference, strain, zone, estimate)``); it reads the true state of
    ``plant`` (the loop's measured strain and estimate are ignored).

    ``reference``: the loop's ``sma_controller.control.reference.Reference`` (a new step is a
    change of ``step_index``; its end, for the overshoot search, is found by scanning
    the reference ahead, at most ``horizon`` [s]). ``overshoot`` None: search
    ``overshoot_candidates`` per contraction (module docstring); a number: that delta
    always (no search). ``margin`` [degC]: the hold above T_cool.
    """

    def __init__(self, plant: Actuator, reference: Any, overshoot: float | None = None,
                 overshoot_candidates: tuple[float, ...] = OVERSHOOT_CANDIDATES,
                 margin: float = HOLD_MARGIN, horizon: float = 600.0) -> None:
        self.plant = plant
        self.reference = reference
        self.overshoot = overshoot
        self.overshoot_candidates = tuple(float(c) for c in overshoot_candidates)
        self.margin = float(margin)
        self.horizon = float(horizon)
        self.dt = float(plant.params.t_s)
        self._index: int | None = None
        self.phase = "idle"
        self.delta = 0.0
        self.target_T1 = math.nan
        self.r = math.nan
        self.direction = 0.0
        #: per step: (t, reference, delta chosen, energies of the candidates [J])
        self.choices: list[dict[str, Any]] = []

    # ---- the policy on one tick ---------------------------------------------------------
    def start_step(self, r: float, t_end: float | None = None, t: float = 0.0) -> None:
        """A new reference ``r`` from the plant's present state (``t_end`` [s]: the end of
        the step, for the overshoot search; None: no search, delta = 0 unless fixed)."""
        s = self.plant.state
        self.r = float(r)
        self.direction = 1.0 if r >= s.strain else -1.0
        delta = 0.0 if self.overshoot is None else float(self.overshoot)
        costs = None
        if self.direction < 0 and self.overshoot is None and t_end is not None:
            costs = {d: self._cost(d, t_end - t) for d in self.overshoot_candidates}
            delta = min(costs, key=lambda d: (costs[d], d))
        self.delta = delta if self.direction < 0 else 0.0
        self.choices.append({"t": t, "reference": self.r, "delta": self.delta,
                             "candidates_J": costs})
        self.phase = "reach"
        self.target_T1 = math.nan
        if self._reached(s.strain):
            self._start_hold(s)

    def _reached(self, eps: float) -> bool:
        """The reach phase is over: contraction at r - delta, elongation at r."""
        if self.direction < 0:
            return eps <= self.r - self.delta
        return eps >= self.r

    def _start_hold(self, s: Any) -> None:
        p = self.plant.params
        if self.direction < 0 and self.delta > 0.0 and self.phase == "reach":
            self.phase = "return"
            return
        t_cool = p.martensite_window(self.plant.sigma)[0]
        if s.T1 > t_cool + self.margin:
            self.target_T1 = t_cool + self.margin  # austenite side: cool to the floor
        else:
            self.target_T1 = float(s.T1)  # inside the martensite band: stay where it is
        self.phase = "hold"

    def voltage(self) -> float:
        """The voltage [V] of this tick from the plant's true state."""
        s = self.plant.state
        p = self.plant.params
        if self.phase == "reach":
            if self._reached(s.strain):
                self._start_hold(s)
            else:
                return p.V_SAT if self.direction < 0 else 0.0
        if self.phase == "return":
            if s.strain >= self.r:
                self._start_hold(s)
            else:
                return 0.0
        if self.phase == "hold":
            return hold_voltage(self.plant, self.target_T1, self.dt)
        return 0.0

    def command(self, t: float, reference: float, strain: float, zone: int,
                estimate: Any) -> float:
        """Loop controller interface (``sma_controller.experiments.loop.Controller``)."""
        ref = self.reference
        idx = ref.step_index(t) if ref is not None else 1
        if idx != self._index:
            self._index = idx
            self.start_step(reference, self._step_end(t), t)
        return self.voltage()

    # ---- lookahead --------------------------------------------------------------------
    def _step_end(self, t: float) -> float | None:
        ref = self.reference
        if ref is None:
            return None
        idx = ref.step_index(t)
        n = int(self.horizon / self.dt)
        # coarse scan (0.5 s), then the tick of the change
        coarse = max(1, int(round(0.5 / self.dt)))
        k = coarse
        while k <= n and ref.step_index(t + k * self.dt) == idx:
            k += coarse
        k0 = max(1, k - coarse + 1)
        for j in range(k0, min(k, n) + 1):
            if ref.step_index(t + j * self.dt) != idx:
                return t + j * self.dt
        return t + n * self.dt

    def _cost(self, delta: float, duration: float) -> float:
        """Electrical energy [J] of this step with overshoot ``delta`` on a copy."""
        return _simulate(self.plant, self.r, duration, delta, self.margin)["energy_J"]


def _simulate(plant: Actuator, r: float, duration: float, delta: float,
              margin: float = HOLD_MARGIN) -> dict[str, Any]:
    """The ideal policy with a fixed overshoot ``delta`` over ``duration`` [s] on a copy of
    ``plant`` (see :func:`ideal_step`)."""
    sim = copy.deepcopy(plant)
    dt = sim.params.t_s
    pol = IdealPolicy(sim, None, overshoot=delta, margin=margin)
    pol.start_step(r)
    d = pol.direction
    e0 = sim.energy.electrical
    reach = 0.0 if d * (sim.state.strain - r) >= -1e-4 else None
    peak = sim.state.T1
    over = 0.0
    for k in range(1, int(round(duration / dt)) + 1):
        s = sim.step(pol.voltage(), dt)
        peak = max(peak, s.T1)
        over = max(over, d * (s.strain - r))
        if reach is None and d * (s.strain - r) >= -1e-4:
            reach = k * dt
    return {"energy_J": sim.energy.electrical - e0, "delta": pol.delta, "peak_T1": peak,
            "overshoot": over, "final_strain": sim.state.strain, "transition_s": reach}


def ideal_step(plant: Actuator, r: float, duration: float,
               overshoot: float | None = None,
               overshoot_candidates: tuple[float, ...] = OVERSHOOT_CANDIDATES,
               margin: float = HOLD_MARGIN) -> dict[str, Any]:
    """The ideal policy over one step of ``duration`` [s] to ``r`` from the plant's present
    state, on copies (the caller's plant is untouched): ``energy_J``, ``delta`` (the
    overshoot used), ``peak_T1`` [degC], ``overshoot`` [strain], ``final_strain``,
    ``transition_s`` (first tick with the strain within 1e-4 of r in the step's
    direction, as ``protocols_control.reach_time``; None if never). ``overshoot`` None:
    the cheapest of ``overshoot_candidates`` for a contraction (module docstring), 0 for
    an elongation; ``candidates_J`` the energy of each tried."""
    contraction = r < plant.state.strain
    if overshoot is not None or not contraction:
        out = _simulate(plant, r, duration, 0.0 if overshoot is None else overshoot, margin)
        out["candidates_J"] = None
        return out
    runs = {d: _simulate(plant, r, duration, d, margin) for d in overshoot_candidates}
    best = min(runs, key=lambda d: (runs[d]["energy_J"], d))
    out = dict(runs[best])
    out["candidates_J"] = {str(d): v["energy_J"] for d, v in runs.items()}
    return out


def beats_ideal(energy: float, ideal_energy: float, overshoot: float = 0.0,
                tolerance: float = BEAT_TOLERANCE) -> bool:
    """True when ``energy`` [J] is below the ideal policy's ``ideal_energy`` [J] (same
    step, same starting state) by more than ``tolerance`` (relative) while the step's
    ``overshoot`` [strain] was within :data:`OVERSHOOT_MAX`: a bug in one of them
    (module docstring)."""
    if overshoot > OVERSHOOT_MAX:
        return False
    return energy < ideal_energy * (1.0 - tolerance) - 1e-9
