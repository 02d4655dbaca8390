"""Protocol P6 of MODEL.md section 10 (thesis 9.2-9.3, figures 94-95): the variable and the
fixed PID on the same plant, estimator and reference (no rclpy).

Run through the experiment runner::

    python -m sma_controller.experiment p6 --out results/p6                 # both cases
    python -m sma_controller.experiment p6 --reference square --h 35 --out results/p6sq
    python -m sma_controller.experiment p6 --reference random --h 20 --seed 3 --out DIR
    python -m sma_controller.experiment p6 --tuning thesis --out DIR   # thesis 9.1, untuned
    python -m sma_controller.experiment p6 --sigma 250 --h 5 --controllers variable,ideal \
        --out DIR                                                     # another condition

**Limits** (issue 15, :mod:`sma_controller.control.ideal`). ``--controllers`` (default
``variable,fixed,ideal``) adds the ideal policy (perfect knowledge of the true state:
bang-bang until the first crossing of r, then the coldest hold that keeps the phase at the
true load) as a controller of its own, in the same form as the two PIDs; and every
controller's steps carry the limits from its own plant state at the step: ``bang_bang_s``
and ``ideal_energy_J`` (the ideal policy over the step's length from a copy of the plant),
with ``energy_ratio`` (step energy / ideal), ``beats_ideal`` (a controller within the
1e-3 overshoot target that spends more than 1 % less than the ideal: a bug in one of them),
``steady_error`` (mean |eps - r| after settling) and ``settling_late_s`` (settling time
minus twice the bang-bang time); per run ``ideal_energy_J``, ``energy_ratio_ideal``,
``beats_ideal_steps`` and ``settling_band``. The benchmark over loads, convections,
references, seeds and wires is ``experiment control-bench``
(:mod:`sma_controller.experiments.protocols_control_bench`). The variable PID's library defaults are
now the "trim_contract_hold" tuning (issue 15, since session 10; the "limits" tuning,
``VariablePidOptions.return_across_zones``, before it); the
measurements below are those of the "p6" tuning of issue 5 (``--tuning p6``), which is
kept as a named preset.

**The cases** (thesis 9.2). ``square``: 1 % .. 3 % strain, period 60 s, 20 s at 3 %
(:class:`~sma_controller.control.reference.Square` starts each period at the high value),
h = 35 W/(m^2 K). ``random``: steps uniform in 1 % .. 3 %, h = 20 W/(m^2 K); the thesis
gives no step length, figure 95 shows steps of about a minute: 60 s
(``--step-length``). Load 200 MPa. Initial delay (parameter conditioning at 0 V, thesis
8.3.5: "an initial delay of 120 s, which is the one we used for all the tests presented in
the following chapters"): 120 s (``--delay``). Durations: the delay + 5 square periods
(420 s) and the delay + 8 random steps (600 s) (``--duration``). Without
``--reference`` both cases run.

**The loop.** For each controller a fresh plant (:class:`~sma_plant.model.Actuator`,
measurement noise on, seeded with ``--seed``: both controllers see the same noise
sequence), a fresh estimator (:class:`~sma_ekf.filter.StateEstimator` with the correct
initial values sigma0 = 200 MPa, h0 = the case's h, and the initial variances
``P0_CORRECT`` of P3/P4), the same reference and a fresh
:class:`~sma_controller.control.zones.ZoneSelector`, composed by
:class:`~sma_controller.experiments.loop.ClosedLoop` (GRAPH.md tick order) with the controller of
``controller_node`` (:class:`~sma_controller.control.pid.SwitchedController`). The zone selector
and the variable PID run their library defaults, which are the P6 tuning ("Tuning"
below; the nodes' defaults and YAML files are the same), or with ``--tuning thesis``
thesis 9.1 / MODEL.md 9 (:func:`tuning_kwargs`); the tuning is recorded in metrics.json
under ``tuning``. The fixed PID is the thesis's reference (6.2) exactly. The zone
selector runs for both (its zones are recorded; the estimator picks its own zone,
:data:`sma_controller.experiments.loop.ESTIMATOR_ZONE_FROM_SELECTOR`); only the variable PID acts on
its zone.

**Step metrics** (per reference step, on the true strain eps; a step lasts until the next
one or the end of the run; y0 = eps at the step, r the new reference, d = sign(r - y0),
+1 elongation, -1 contraction):

* ``rise_time_s``: from 10 % to 90 % of the move r - y0 (first crossings); None if 90 %
  is never reached;
* ``settling_time_s``: from the step to the start of the final stay within
  ``SETTLING_BAND`` = 0.001 (0.1 % strain) of r, the stay lasting to the end of the step;
  None (not settled) if the last sample is outside;
* ``overshoot`` [strain]: max(0, max d (eps - r));
* ``transition_s``: time until eps first reaches r within ``REACH_TOLERANCE`` = 1e-4
  (d (eps - r) >= -1e-4; 1e-4 is about one standard deviation of the measurement noise,
  below which no controller of the measured strain can place the true strain); None if
  never during the step;
* ``bang_bang_s``: the same time for the plant alone from the same state: the plant is
  copied (``copy.deepcopy``) at the tick of the step, before the controller's first
  voltage for it, and driven at V_SAT (contraction, r < y0) or 0 V (elongation) until the
  same criterion holds (None if not within ``BANG_BANG_MAX_S``). It is the shortest
  possible transition: the supply cannot heat faster, and 0 V is the fastest cooling;
* ``transition_ratio`` = transition_s / bang_bang_s; ``energy_J`` during the step.

**Run metrics** (after the delay; before it the voltage is 0): ``iae`` = integral of
|r - eps| dt [strain s], ``energy_J`` (electrical, the plant's ledger), ``peak_T1``,
``peak_T2`` [degC] (truth), ``est_T1_max`` [degC], ``voltage_min``, ``voltage_max`` [V],
``mean_settling_s`` (an unsettled step counts with its full length, a lower bound, and is
counted in ``unsettled_steps``), ``overshoot_max``, ``transition_ratio_mean`` / ``_max``
(over the steps where r was reached; ``unreached_steps`` counts the others),
``plant_zone_changes`` (how often the plant's transformation zone changed: see "The
plant's re-entry effect" below). ``comparison``: variable / fixed ratios and the verdict on
each target of issue 5 (``targets``).

Tuning (the library defaults: the variable PID of thesis 9.1 as tuned for P6)
-----------------------------------------------------------------------------
Where the energy goes: at 200 MPa the austenite transformation runs over
T1 = 76.4..83.6 degC and the stress-induced martensite one over 71.4..56.4 degC. After a
contraction the strain holds as long as 71.4 < T1 < the temperature reached (hysteresis);
after an elongation it holds as long as T1 does not fall below the temperature where the
elongation was stopped. The cheapest hold is therefore the coldest safe one: just above
71.4 degC after a contraction, just above the stop temperature after an elongation; and
the fastest transitions are bang-bang (V_SAT to contract, 0 V to elongate), stopped
exactly at the reference. The defaults implement that with the thesis's zones; each
departure from thesis 9.1 / MODEL.md 9 is a parameter, and ``--tuning thesis``
(:meth:`VariablePidGains.thesis <sma_controller.control.pid.VariablePidGains.thesis>`,
:meth:`VariablePidOptions.thesis <sma_controller.control.pid.VariablePidOptions.thesis>`,
:data:`~sma_controller.control.zones.THESIS_ZONE_SELECTOR`) undoes them all:

* zone selector ``hold_after_cooling`` (the thesis's "a similar zone could be defined for
  the cooling direction"; MODEL.md: h only from a): zone h also when an elongation
  reaches the reference, held at ``hold_cooling_margin`` = 0.5 degC above the stop
  temperature, instead of zone b's PID that stops the elongation slowly (overshoot) and
  then holds on the austenite side at ~73 degC; ``error_deadband`` 5e-4 (MODEL.md: 0;
  5.7 standard deviations of the measurement noise): the noise of the measured error
  does not throw the hold out to zone b or d while the estimator's zone flickers at a
  held temperature inside the martensite band;
* zone a: ``a_kp`` -5000 (thesis -1000): saturated until 1e-4..2e-4 from its target
  (thesis: "arrive quickly at the reference"); the thesis gain falls below ~0.7 V, where
  the wire stops heating, ~4e-4 short and creeps in on the integral. With the default
  ``contraction_overshoot`` zone a is saturated up to the entry into h with either gain
  (P6 gives the same numbers with -1000), so the gain matters when the overshoot is off;
* zone h: ``hold_margin`` 0.5 degC (2 before the tuning, after the thesis's "M_S - 2") above
  the martensite start, for a hold entered from a (the estimated T1 is within 0.05 degC;
  each degC costs ~0.03 W at h = 35). With the default ``contraction_overshoot`` the
  hold after a contraction is on the martensite branch (below), where ``hold_margin``
  does not act, so it matters when the overshoot is off;
* :class:`~sma_controller.control.pid.VariablePidOptions`: ``error_source="estimate"`` (the
  variable PID acts on r - estimated strain, std 8e-6, ten times below the measurement
  noise); ``approach``: zone h finishes the move the zone selector's (noisy, early)
  entry cut short, at V_SAT or 0 V, to within ``approach_tolerance`` 2e-5 of r;
  ``contraction_overshoot`` 8e-4 (thesis 9.1, zone a: "a little overshoot ... a small
  excess of austenite"): a contraction goes on to r - 8e-4, then the wire cools at 0 V
  and elongates back to r on the martensite branch, where it is held ~1.5 degC colder
  than above the martensite start; the overshoot stays inside the 1e-3 settling band.
  Aiming zone a past r also guarantees the entry into h without relying on the
  measurement noise (with a noise-free plant and ``contraction_overshoot`` 0 the wire
  stayed in zone a, held at ~81 degC).

Measurements (variable PID, seed 1, the default durations; one departure at a time from
the defaults; energy [J], mean settling [s], max transition / bang-bang, steps that
never reached r within 1e-4 out of 10 square / 8 random steps)::

    variant                            square h = 35            random h = 20
    defaults (P6 tuning)               324.0  4.41  1.00  0     328.1  3.98  1.00  0
    a_kp -1000 or hold_margin 2        unchanged (see above)    unchanged
    error_source measured              324.6  4.41  1.00  3     328.4  3.97  1.00  0
    approach off                       330.8  4.48  1.00  1     335.3  4.12  1.00  1
    contraction_overshoot 0            330.9  4.49  1.00  0     335.2  4.12  1.00  0
      and a_kp -1000                   333.9  4.49  2.13  0     336.6  4.13  2.77  0
      and hold_margin 2                338.3  4.77  1.00  0     341.0  4.56  1.00  0
    contraction_overshoot 1e-3         323.1  4.48  1.00  0     326.7  4.07  1.00  0
    hold_after_cooling off             342.5 20.37  1.00  0     347.8  8.15  1.00  0
    error_deadband 0                   330.5  5.53  1.00  0     345.0  3.89  1.00  0
    --tuning thesis (all of them)      349.5  4.80  1.31  -     361.6  4.52  1.38  -
    fixed PID (thesis 6.2)             332.9 12.73  1.01  -     358.4 10.21  1.71  -

``contraction_overshoot`` 1e-3 saves ~1 J more but overshoots by 1.03e-3, out of the
settling band; with ``hold_after_cooling`` off 4 of the 10 square steps never settle
(overshoot 1.5e-3). The energy target of issue 5 (variable / fixed <= 0.8) is not met:
0.974 (square) and 0.915 (random) with the defaults, 1.050 and 1.009 with the thesis
tuning; the settling target is (0.347 and 0.390).

The plant's re-entry effect
---------------------------
Every change of plant zone stores a new entry memory (MODEL.md 6) and the cosine kinetics
of zone 2 restart with zero slope from it. A voltage that jitters (the fixed PID's
Kp = -200 times the measurement noise) while the wire cools slowly through 71.4..56.4 degC
flips the sign of dT1 (zone 2 <-> zone 0) every few ticks, so little martensite forms:
with the fixed PID the wire slides from 80 to ~62 degC at 1 % strain in the 40 s of the
low phase (over 600 zone changes in 30 s), which a single smooth cooling would turn into
~40 % martensite. This lowers the fixed PID's holding power; it is not physical (a real
wire transforms with temperature, whatever the dither) and the variable PID does not use
it. ``plant_zone_changes`` shows it. Diagnostic (``run_controller(..., noise=False)``,
seed 1, default durations): without measurement noise the fixed PID needs 349.0 J
instead of 332.9 J on the square and 370.0 J instead of 358.4 J on the random steps; the
variable PID 322.9 J instead of 324.1 J and 327.7 J instead of 328.0 J (its held
temperatures inside the martensite band also flip the plant zone, but it holds them
constant, so the effect changes nothing for it).
"""

from __future__ import annotations

import argparse
import copy
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
from sma_ekf.filter import StateEstimator
from sma_ekf.filter.adaptive import AdaptiveEstimator
from sma_plant.model import DEFAULT_MEMORY, Actuator, Parameters

from sma_controller.experiments import batch
from sma_controller.control.ideal import IdealPolicy, TruthEstimator, beats_ideal, ideal_step
from sma_controller.experiments.loop import ClosedLoop, TraceRecorder
from sma_controller.control.pid import (
    SwitchedController,
    VariablePid,
    VariablePidGains,
    VariablePidOptions,
)
from sma_controller.experiments.protocols_ekf import P0_CORRECT
from sma_controller.control.reference import RandomSteps, Reference, Square
from sma_controller.control.zones import THESIS_ZONE_SELECTOR, ZoneSelector

SIGMA = 200.0  # [MPa] load (thesis 9.2)
DELAY = 120.0  # [s] parameter conditioning at 0 V (thesis 8.3.5)
SQUARE_H = 35.0  # [W/(m^2 K)] thesis 9.2
RANDOM_H = 20.0  # [W/(m^2 K)] thesis 9.2
SQUARE_PERIOD = 60.0  # [s]
SQUARE_TIME_HIGH = 20.0  # [s] at 3 %
RANDOM_STEP = 60.0  # [s] (figure 95)
LOW, HIGH = 0.01, 0.03  # [strain fraction]
SQUARE_DURATION = DELAY + 5 * SQUARE_PERIOD  # [s]
RANDOM_DURATION = DELAY + 8 * RANDOM_STEP  # [s]
SETTLING_BAND = 1e-3  # [strain fraction] 0.1 % strain
REACH_TOLERANCE = 1e-4  # [strain fraction]
BANG_BANG_MAX_S = 120.0  # [s]
#: issue 15: a step counts as settled in time within this factor of its bang-bang time
SETTLING_BB_FACTOR = 2.0
CONTROLLERS = ("variable", "fixed")
#: ``--controllers``: the two PIDs and the ideal policy of :mod:`sma_controller.control.ideal`
ALL_CONTROLLERS = ("variable", "fixed", "ideal")

#: targets of issue 5
ENERGY_RATIO_MAX = 0.8
SETTLING_RATIO_MAX = 0.8
TRANSITION_RATIO_MAX = 1.2

#: ``--tuning``: "trim_contract_hold" the library defaults (since session 10;
#: :data:`TRIM_CONTRACT_HOLD`), "limits" the library defaults before (the variable PID's
#: :meth:`~VariablePidGains.limits` and :meth:`~VariablePidOptions.limits`, the zone
#: selector without ``hold_after_free_cooling``: :data:`LIMITS`), "recovery" the limits
#: with the hold's too-short integral and the zone selector's ``leave_hold_beyond`` and
#: ``hold_after_free_heating`` on (:data:`RECOVERY`), "trim" the limits with the hold's
#: measured trim and ``hold_after_free_heating`` (:data:`TRIM`), "trim_only" the trim
#: without the zone selector's ``hold_after_free_heating`` (:data:`TRIM_ONLY`),
#: "trim_contract" that with the variable PID's ``heat_pending_contraction``
#: (:data:`TRIM_CONTRACT`), "trim_contract_hold" that with the zone selector's
#: ``hold_after_free_cooling`` (:data:`TRIM_CONTRACT_HOLD`), "trim_window" that with the
#: variable PID's ``trim_window_guard`` (:data:`TRIM_WINDOW`), "p6" the P6 tuning of issue 5
#: (module docstring), "thesis" thesis 9.1 / MODEL.md 9 (:func:`tuning_kwargs`)
TUNINGS = ("limits", "recovery", "trim", "trim_only", "trim_contract", "trim_contract_hold",
           "trim_window", "p6", "thesis")
#: the "limits" tuning (issue 15, the library defaults before session 10), as the values
#: of the fields whose defaults have changed since: VariablePidGains fields,
#: VariablePidOptions fields, ZoneSelector arguments. The tunings below are the limits
#: with their changes (:func:`tuning_kwargs`)
LIMITS = {"gains": dict(VariablePidGains._LIMITS),
          "options": dict(VariablePidOptions._LIMITS),
          "zone_selector": {"hold_after_free_cooling": False}}
#: the "recovery" tuning's changes to the limits (issue 15, for estimates that go wrong on
#: a perturbed wire; measured on the control benchmark, README: not better overall, hence
#: not the default): VariablePidGains fields, ZoneSelector arguments
RECOVERY = {"gains": {"hold_short_deadband": 5e-5, "hold_ki_short": 5000.0},
            "zone_selector": {"leave_hold_beyond": 1e-3, "hold_after_free_heating": True}}
#: the "trim" tuning's changes to the limits (issue 15: the hold's measured trim,
#: ``VariablePidGains.hold_ki_trim``, with the zone selector's ``hold_after_free_heating``
#: and ``VariablePidOptions.return_after_free_heating``;
#: measured on the control benchmark, README): VariablePidGains fields, ZoneSelector
#: arguments
TRIM = {"gains": {"hold_ki_trim": 3000.0},
        "options": {"return_after_free_heating": True},
        "zone_selector": {"hold_after_free_heating": True}}
#: the "trim_only" tuning's changes to the limits (issue 15): :data:`TRIM` without the zone
#: selector's ``hold_after_free_heating`` (which kept d at V_SAT on an elongation that had
#: run past r, README "Tried and not made the default: the measured trim"); d becomes e
#: inside the zone selector's deadband, as in the limits
TRIM_ONLY = {"gains": dict(TRIM["gains"]), "options": dict(TRIM["options"]),
             "zone_selector": {}}
#: the "trim_contract" tuning's changes to the limits (issue 15): :data:`TRIM_ONLY` with
#: ``VariablePidOptions.heat_pending_contraction`` (a contraction that has not reached r
#: is heated at the ceiling in b, c, e and h: the small contractions inside the zone
#: selector's deadband and the contractions that d hands to e at -5e-4)
TRIM_CONTRACT = {"gains": dict(TRIM["gains"]),
                 "options": {**TRIM["options"], "heat_pending_contraction": True},
                 "zone_selector": {}}
#: the "trim_contract_hold" tuning's changes to the limits (issue 15): :data:`TRIM_CONTRACT`
#: with the zone selector's ``hold_after_free_cooling`` (an elongation that reaches r in
#: zone e is held, as one in b). The library defaults since session 10 (tested): every
#: field of :data:`LIMITS` at its changed default
TRIM_CONTRACT_HOLD = {"gains": dict(TRIM["gains"]), "options": dict(TRIM_CONTRACT["options"]),
                      "zone_selector": {"hold_after_free_cooling": True}}
#: the "trim_window" tuning's changes to the limits (issue 15, session 11; not the default):
#: :data:`TRIM_CONTRACT_HOLD` with ``VariablePidOptions.trim_window_guard`` (the measured
#: trim does not cool the estimate into its own martensite window: on rho+5_epsL-5 at
#: h = 5 that cooling is what let the estimate's h and T1 run away, README)
TRIM_WINDOW = {"gains": dict(TRIM["gains"]),
               "options": {**TRIM_CONTRACT["options"], "trim_window_guard": True},
               "zone_selector": dict(TRIM_CONTRACT_HOLD["zone_selector"])}
#: the tuning of the library defaults (``--tuning`` default): "trim_contract_hold" since
#: session 10 (issue 15: every target of the control benchmark on the nominal wire, and on
#: the perturbed wires every step target, README); "limits", tuned on the control
#: benchmark against the physical limits before, and "p6", the tuning of issue 5 (this
#: module's "Tuning" section), are kept as named presets
DEFAULT_TUNING = "trim_contract_hold"


def tuning_kwargs(name: str = DEFAULT_TUNING) -> dict[str, Any]:
    """``gains``, ``options`` and ``zone_selector`` (ZoneSelector keyword arguments) of
    :func:`run_controller` for the tuning ``name`` (:data:`TUNINGS`)."""
    changes = {"limits": {"gains": {}, "zone_selector": {}}, "recovery": RECOVERY,
               "trim": TRIM, "trim_only": TRIM_ONLY, "trim_contract": TRIM_CONTRACT,
               "trim_contract_hold": TRIM_CONTRACT_HOLD,
               "trim_window": TRIM_WINDOW}.get(name)
    if changes is not None:  # the limits with the tuning's changes
        return {"gains": VariablePidGains.limits().replace(**changes["gains"]),
                "options": VariablePidOptions(**{**LIMITS["options"],
                                                 **changes.get("options", {})}),
                "zone_selector": {**LIMITS["zone_selector"], **changes["zone_selector"]}}
    if name == "p6":
        return {"gains": VariablePidGains.p6(), "options": VariablePidOptions.p6(),
                "zone_selector": {"heat_when_too_long": False, "leave_hold_beyond": 0.0,
                                  "hold_after_free_heating": False,
                                  "hold_after_free_cooling": False}}
    if name == "thesis":
        return {"gains": VariablePidGains.thesis(), "options": VariablePidOptions.thesis(),
                "zone_selector": dict(THESIS_ZONE_SELECTOR)}
    raise ValueError(f"tuning: one of {', '.join(TUNINGS)}, got {name!r}")


# --------------------------------------------------------------------------------------
# Step metrics (pure functions of traces)


def _direction(y0: float, r: float) -> float:
    return 1.0 if r >= y0 else -1.0


def rise_time(t: np.ndarray, y: np.ndarray, y0: float, r: float,
              low: float = 0.1, high: float = 0.9) -> float | None:
    """10-90 % rise time [s] of ``y`` from ``y0`` to ``r``: time between the first samples
    where the progress (y - y0)/(r - y0) reaches ``low`` and ``high``; None if ``high``
    is never reached (or r == y0)."""
    span = r - y0
    if span == 0.0 or len(t) == 0:
        return None
    prog = (np.asarray(y) - y0) / span
    i_hi = np.flatnonzero(prog >= high)
    if i_hi.size == 0:
        return None
    i_lo = np.flatnonzero(prog >= low)
    return float(t[i_hi[0]] - t[i_lo[0]])


def settling_time(t: np.ndarray, y: np.ndarray, r: float,
                  band: float = SETTLING_BAND) -> float | None:
    """Time [s] from ``t[0]`` to the start of the final stay of ``y`` within ``band`` of
    ``r`` that lasts to the last sample; 0 if always inside; None if the last sample is
    outside (not settled)."""
    if len(t) == 0:
        return None
    outside = np.abs(np.asarray(y) - r) > band
    if outside[-1]:
        return None
    idx = np.flatnonzero(outside)
    if idx.size == 0:
        return 0.0
    return float(t[idx[-1] + 1] - t[0])


def overshoot(y: np.ndarray, y0: float, r: float) -> float:
    """Largest excursion [strain] of ``y`` beyond ``r`` in the direction of the step from
    ``y0`` (0 if none)."""
    if len(y) == 0:
        return 0.0
    d = _direction(y0, r)
    return float(max(0.0, np.max(d * (np.asarray(y) - r))))


def reach_time(t: np.ndarray, y: np.ndarray, y0: float, r: float,
               tolerance: float = REACH_TOLERANCE) -> float | None:
    """Time [s] from ``t[0]`` until ``y`` first reaches ``r`` within ``tolerance``
    (d (y - r) >= -tolerance, d the direction of the step); None if never."""
    if len(t) == 0:
        return None
    d = _direction(y0, r)
    idx = np.flatnonzero(d * (np.asarray(y) - r) >= -tolerance)
    return float(t[idx[0]] - t[0]) if idx.size else None


def bang_bang_time(plant: Actuator, target: float, max_time: float = BANG_BANG_MAX_S,
                   tolerance: float = REACH_TOLERANCE, dt: float | None = None,
                   copy_plant: bool = True) -> float | None:
    """Time [s] the plant needs to bring its true strain to ``target`` within
    ``tolerance`` at V_SAT (contraction: target below the present strain) or at 0 V
    (elongation), from its present state; None if not within ``max_time``. The plant is
    deep-copied first (unless ``copy_plant`` is false), so the caller's is untouched."""
    p = plant.params
    dt = p.t_s if dt is None else dt
    sim = copy.deepcopy(plant) if copy_plant else plant
    y0 = sim.state.strain
    d = _direction(y0, target)
    if d * (y0 - target) >= -tolerance:
        return 0.0
    v = p.V_SAT if d < 0 else 0.0
    n = int(math.ceil(max_time / dt))
    for k in range(1, n + 1):
        s = sim.step(v, dt)
        if d * (s.strain - target) >= -tolerance:
            return k * dt
    return None


def steady_error(t: np.ndarray, y: np.ndarray, r: float,
                 settling_s: float | None) -> float | None:
    """Mean |y - r| [strain] over the step after it settled (from ``t[0] + settling_s``
    to its end); None when it did not settle."""
    if settling_s is None or len(t) == 0:
        return None
    m = np.asarray(t) >= t[0] + settling_s - 1e-9
    return float(np.mean(np.abs(np.asarray(y)[m] - r))) if np.any(m) else None


def step_metrics(t: np.ndarray, y: np.ndarray, y0: float, r: float,
                 band: float = SETTLING_BAND,
                 tolerance: float = REACH_TOLERANCE) -> dict[str, Any]:
    """The metrics of one step from its samples (``t[0]`` = the step instant)."""
    return {
        "direction": "elongation" if r >= y0 else "contraction",
        "rise_time_s": rise_time(t, y, y0, r),
        "settling_time_s": settling_time(t, y, r, band),
        "overshoot": overshoot(y, y0, r),
        "transition_s": reach_time(t, y, y0, r, tolerance),
    }


# --------------------------------------------------------------------------------------
# Running one controller


def make_reference(kind: str, delay: float = DELAY, step_length: float = RANDOM_STEP,
                   seed: int = 1) -> Reference:
    """The P6 reference (module docstring)."""
    if kind == "square":
        return Square(period=SQUARE_PERIOD, time_high=SQUARE_TIME_HIGH, low=LOW, high=HIGH,
                      delay=delay)
    if kind == "random":
        return RandomSteps(step_length=step_length, low=LOW, high=HIGH, delay=delay,
                           seed=seed)
    raise ValueError(f"reference: square or random, got {kind!r}")


def make_controller(kind: str, params: Parameters,
                    gains: VariablePidGains | None = None,
                    options: VariablePidOptions | None = None) -> SwitchedController:
    """The controller of ``controller_node``; the variable PID with ``gains`` and
    ``options`` (None: the library defaults, the P6 tuning)."""
    variable = VariablePid(params, gains, options=options)
    return SwitchedController(params, kind, variable=variable)


def step_ticks(reference: Reference, n: int, dt: float) -> list[int]:
    """Ticks (0..n-1) at which ``reference`` starts a step (active and a new
    ``step_index``): where :func:`run_controller` records its steps."""
    out, prev = [], None
    for k in range(n):
        t = k * dt
        idx = reference.step_index(t)
        if reference.active(t) and idx != prev:
            out.append(k)
        prev = idx
    return out


#: the trace columns :func:`controller_metrics` reads (``run_controller(record="metrics")``)
METRICS_COLUMNS = ("t", "reference", "voltage", "true_strain", "true_zone", "true_T1",
                   "true_T2", "est_T1")


class MetricsRecorder:
    """A ``loop.TraceRecorder`` of :data:`METRICS_COLUMNS` only (the same values, as
    numpy arrays from :meth:`arrays`): what :func:`controller_metrics` needs, without
    the ~60 other columns and the covariance diagonal of every tick (the control
    benchmark's runs; profiled: the full recorder is ~10 % of a fixed-PID run)."""

    def __init__(self) -> None:
        self._cols: dict[str, list] = {c: [] for c in METRICS_COLUMNS}

    def add(self, r: Any) -> None:
        c = self._cols
        c["t"].append(r.t)
        c["reference"].append(r.reference)
        c["voltage"].append(r.voltage)
        c["true_strain"].append(r.truth.strain)
        c["true_zone"].append(r.truth.zone)
        c["true_T1"].append(r.truth.T1)
        c["true_T2"].append(r.truth.T2)
        c["est_T1"].append(r.estimate.T1)

    def __len__(self) -> int:
        return len(self._cols["t"])

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in self._cols.items()}


def run_controller(kind: str, reference: Reference, h: float, duration: float,
                   params: Parameters | None = None, seed: int = 1,
                   gains: VariablePidGains | None = None,
                   options: VariablePidOptions | None = None,
                   zone_selector: dict[str, Any] | None = None,
                   bang_bang: bool = True, noise: bool = True, sigma: float = SIGMA,
                   ideal: bool = False, estimator: str = "ekf",
                   plant_params: Parameters | None = None,
                   memory: str = DEFAULT_MEMORY, record: str = "full",
                   adapt: tuple[str, ...] = ()) -> dict[str, Any]:
    """One closed-loop run. Returns ``{"traces": TraceRecorder arrays, "steps": [...],
    "energy_J": ..., "n": ticks}``; each step has its tick ``k``, ``t`` [s],
    ``reference``, ``strain_start`` (true), ``energy_start_J`` and ``bang_bang_s``.
    ``kind``: "variable", "fixed" or "ideal" (:class:`sma_controller.control.ideal.IdealPolicy`
    on the true state). ``gains``, ``options`` (the variable PID) and ``zone_selector``
    (ZoneSelector keyword arguments): None for the library defaults, the P6 tuning
    (:func:`tuning_kwargs`). ``noise`` False: a plant without measurement noise
    (diagnostics only, not P6). ``sigma`` [MPa]: the load (plant, and the estimator's
    sigma0). ``ideal``: each step also gets ``ideal`` (:func:`sma_controller.control.ideal.
    ideal_step` from the same plant state over the step's length: the energy limit).
    ``estimator``: "ekf" (the EKF, as the graph) or "truth"
    (:class:`~sma_controller.control.ideal.TruthEstimator`: the true state, for controllers that
    do not read the estimate, e.g. the fixed PID: bitwise the same voltages, tested; the
    ideal policy always uses it). ``plant_params``: the plant's parameters when they
    differ from the controller's and estimator's ``params`` (a perturbed wire).
    ``adapt``: parameter corrections of the "ekf" estimator
    (:class:`sma_ekf.filter.adaptive.AdaptiveEstimator` on the strain alone, e.g.
    ``("dT_A", "dT_M")``, as ``ekf_node``'s ``adapt``); empty: the plain EKF.
    ``memory``: the memory rule of MODEL.md 6 of the plant and the estimator. ``record``:
    "full" (``loop.TraceRecorder``, every column) or "metrics" (:class:`MetricsRecorder`,
    the columns of :func:`controller_metrics`: the same metrics, cheaper). With ``ideal``
    and ``bang_bang`` the bang-bang time is the ideal policy's transition time (the same
    voltages on the same copy up to the first tick within the reach tolerance: the same
    number, tested), :func:`bang_bang_time` only when the ideal run did not reach r."""
    p = params or Parameters.thesis()
    pp = plant_params or p
    plant = Actuator(pp, sigma=sigma, h=h, noise=noise, noise_seed=seed, memory=memory)
    if kind == "ideal" or estimator == "truth":
        est = TruthEstimator(plant)
    elif estimator == "ekf":
        ekf_kw: dict[str, Any] = dict(sigma0=sigma, h0=h, dt=p.t_s,
                                      p0={"sigma": P0_CORRECT[0], "h": P0_CORRECT[1]},
                                      memory=memory)
        est = (AdaptiveEstimator(p, adapt=tuple(adapt), use_resistance=False, **ekf_kw)
               if adapt else StateEstimator(p, **ekf_kw))
    else:
        raise ValueError(f"estimator: ekf or truth, got {estimator!r}")
    if kind == "ideal":
        ctl: Any = IdealPolicy(plant, reference)
        zs = None
    else:
        ctl = make_controller(kind, p, gains, options)
        zs = ZoneSelector(p, **(zone_selector or {}))
    loop = ClosedLoop(plant, est, ctl, reference, zs)
    if record not in ("full", "metrics"):
        raise ValueError(f"record: full or metrics, got {record!r}")
    rec: Any = TraceRecorder() if record == "full" else MetricsRecorder()
    steps: list[dict[str, Any]] = []
    n = int(round(duration / p.t_s))
    starts = step_ticks(reference, n, p.t_s)
    ends = starts[1:] + [n]
    j = 0
    for k in range(n):
        if j < len(starts) and k == starts[j]:
            t = k * p.t_s
            r = float(reference.value(t))
            step = {"k": k, "t": t, "reference": r,
                    "strain_start": float(plant.state.strain),
                    "energy_start_J": float(plant.energy.electrical)}
            bb = None
            if ideal:
                step["ideal"] = ideal_step(plant, r, (ends[j] - k) * p.t_s)
                bb = step["ideal"]["transition_s"]
                if bb is not None and bb > BANG_BANG_MAX_S:
                    bb = None
            if bang_bang and bb is None:
                bb = bang_bang_time(plant, r)
            step["bang_bang_s"] = bb if bang_bang else None
            steps.append(step)
            j += 1
        rec.add(loop.tick())
    return {"traces": rec.arrays(), "steps": steps, "energy_J": float(plant.energy.electrical),
            "n": n}


def controller_metrics(run: dict[str, Any], delay: float, params: Parameters,
                       gains: VariablePidGains | None = None) -> dict[str, Any]:
    """The metrics of the module docstring from :func:`run_controller`'s result."""
    a = run["traces"]
    p = params
    t, y, r = a["t"], a["true_strain"], a["reference"]
    dt = p.t_s
    steps_out = []
    bounds = [s["k"] for s in run["steps"]] + [len(t)]
    e_bounds = [s["energy_start_J"] for s in run["steps"]] + [run["energy_J"]]
    for i, s in enumerate(run["steps"]):
        k0, k1 = bounds[i], bounds[i + 1]
        m = step_metrics(t[k0:k1], y[k0:k1], s["strain_start"], s["reference"])
        bb = s["bang_bang_s"]
        tr = m["transition_s"]
        entry = {"t_start_s": s["t"], "duration_s": (k1 - k0) * dt,
                 "reference": s["reference"], "strain_start": s["strain_start"], **m,
                 "bang_bang_s": bb,
                 "transition_ratio": (tr / bb if tr is not None and bb else None),
                 "energy_J": e_bounds[i + 1] - e_bounds[i]}
        entry["steady_error"] = steady_error(t[k0:k1], y[k0:k1], s["reference"],
                                             m["settling_time_s"])
        st = m["settling_time_s"]
        entry["settling_late_s"] = (None if st is None or bb is None
                                    else st - SETTLING_BB_FACTOR * bb)
        idl = s.get("ideal")
        if idl is not None:
            e_id = idl["energy_J"]
            entry["ideal_energy_J"] = e_id
            entry["ideal_overshoot_delta"] = idl["delta"]
            entry["energy_ratio"] = entry["energy_J"] / e_id if e_id > 0.0 else None
            entry["beats_ideal"] = beats_ideal(entry["energy_J"], e_id, m["overshoot"])
        steps_out.append(entry)
    after = t >= delay - 1e-9
    settle = [s["settling_time_s"] if s["settling_time_s"] is not None else s["duration_s"]
              for s in steps_out]
    ratios = [s["transition_ratio"] for s in steps_out if s["transition_ratio"] is not None]
    pz = a["true_zone"][after]
    t_max = (gains or VariablePidGains()).t_max
    ideal_e = [s.get("ideal_energy_J") for s in steps_out]
    ideal_total = sum(ideal_e) if steps_out and None not in ideal_e else None
    step_e = sum(s["energy_J"] for s in steps_out)
    return {
        "steps": steps_out,
        "iae": float(np.sum(np.abs(r - y)[after]) * dt),
        "energy_J": run["energy_J"],
        "mean_power_W": run["energy_J"] / max(float(np.sum(after)) * dt, dt),
        "peak_T1": float(np.max(a["true_T1"])),
        "peak_T2": float(np.max(a["true_T2"])),
        "est_T1_max": float(np.max(a["est_T1"])),
        "voltage_min": float(np.min(a["voltage"])),
        "voltage_max": float(np.max(a["voltage"])),
        "mean_settling_s": float(np.mean(settle)) if settle else None,
        "unsettled_steps": sum(s["settling_time_s"] is None for s in steps_out),
        "overshoot_max": max((s["overshoot"] for s in steps_out), default=0.0),
        "transition_ratio_mean": float(np.mean(ratios)) if ratios else None,
        "transition_ratio_max": float(np.max(ratios)) if ratios else None,
        "unreached_steps": sum(s["transition_s"] is None for s in steps_out),
        "plant_zone_changes": int(np.sum(pz[1:] != pz[:-1])) if pz.size else 0,
        "t_max": t_max,
        "est_T1_below_t_max": bool(np.max(a["est_T1"]) <= t_max),
        "true_T1_below_t_max": bool(np.max(a["true_T1"]) <= t_max),
        "settling_band": SETTLING_BAND,
        "ideal_energy_J": ideal_total,
        "energy_ratio_ideal": (step_e / ideal_total if ideal_total else None),
        "beats_ideal_steps": sum(bool(s.get("beats_ideal")) for s in steps_out),
        "voltage_in_range": bool(np.min(a["voltage"]) >= 0.0
                                 and np.max(a["voltage"]) <= p.V_SAT),
    }


def comparison(var: dict[str, Any], fix: dict[str, Any]) -> dict[str, Any]:
    """Variable vs fixed (issue 5 targets)."""
    def ratio(a, b):
        return a / b if a is not None and b else None

    e_ratio = ratio(var["energy_J"], fix["energy_J"])
    s_ratio = ratio(var["mean_settling_s"], fix["mean_settling_s"])
    tr_max = var["transition_ratio_max"]
    targets = {
        "energy": e_ratio is not None and e_ratio <= ENERGY_RATIO_MAX,
        "settling": s_ratio is not None and s_ratio <= SETTLING_RATIO_MAX,
        "overshoot": var["overshoot_max"] <= fix["overshoot_max"],
        "transition": (tr_max is not None and tr_max <= TRANSITION_RATIO_MAX
                       and var["unreached_steps"] == 0),
        "est_T1_below_t_max": var["est_T1_below_t_max"] and fix["est_T1_below_t_max"],
        "voltage_in_range": var["voltage_in_range"] and fix["voltage_in_range"],
    }
    return {
        "energy_ratio": e_ratio,
        "energy_saving": None if e_ratio is None else 1.0 - e_ratio,
        "mean_settling_ratio": s_ratio,
        "settling_speedup": None if s_ratio is None else 1.0 - s_ratio,
        "overshoot_max": {"variable": var["overshoot_max"], "fixed": fix["overshoot_max"]},
        "transition_ratio": {
            c: {"mean": m["transition_ratio_mean"], "max": m["transition_ratio_max"],
                "unreached_steps": m["unreached_steps"]}
            for c, m in (("variable", var), ("fixed", fix))},
        "iae_ratio": ratio(var["iae"], fix["iae"]),
        "targets": targets,
        "thresholds": {"energy_ratio_max": ENERGY_RATIO_MAX,
                       "settling_ratio_max": SETTLING_RATIO_MAX,
                       "transition_ratio_max": TRANSITION_RATIO_MAX},
        "all_targets_met": all(targets.values()),
    }


# --------------------------------------------------------------------------------------
# Plots (thesis figures 94-95)


def plot_case(name: str, runs: dict[str, dict[str, Any]], title: str, out: Path,
              delay: float) -> str:
    """Strain vs reference, voltage, T1/T2, zones and energy of both controllers."""
    from sma_controller.experiments.runner import pyplot

    plt = pyplot()
    colors = {"variable": "tab:red", "fixed": "tab:blue", "ideal": "tab:green"}
    fig, axs = plt.subplots(5, 1, figsize=(11, 13), sharex=True)
    a0 = next(iter(runs.values()))["traces"]
    t0 = max(0.0, delay - 10.0)
    m0 = a0["t"] >= t0
    axs[0].plot(a0["t"][m0], a0["reference"][m0] * 100.0, "k:", lw=1.2, label="reference")
    for c in runs:
        a = runs[c]["traces"]
        m = a["t"] >= t0
        t = a["t"][m]
        axs[0].plot(t, a["true_strain"][m] * 100.0, color=colors[c], lw=1.0, label=c)
        axs[1].plot(t, a["voltage"][m], color=colors[c], lw=0.6, label=c)
        axs[2].plot(t, a["true_T1"][m], color=colors[c], lw=1.0, label=f"T1 {c}")
        axs[2].plot(t, a["true_T2"][m], color=colors[c], lw=1.0, ls="--", label=f"T2 {c}")
        axs[3].step(t, a["zone"][m] + (0.08 if c == "fixed" else 0.0), where="post",
                    color=colors[c], lw=0.8, label=c)
        power = a["voltage"][m] ** 2 / a["true_r_el"][m]
        axs[4].plot(t, np.cumsum(power) * (t[1] - t[0] if len(t) > 1 else 0.0),
                    color=colors[c], lw=1.0, label=c)
    axs[0].set_ylabel("strain [%]")
    axs[1].set_ylabel("voltage [V]")
    axs[2].set_ylabel("T [degC]")
    axs[2].axhline(71.4, color="0.5", lw=0.6, ls=":")
    axs[2].axhline(76.4, color="0.5", lw=0.6, ls=":")
    axs[3].set_yticks(range(9), ["?", "a", "b", "c", "d", "e", "f", "g", "h"])
    axs[3].set_ylabel("control zone")
    axs[4].set_ylabel("electrical energy [J]")
    axs[4].set_xlabel("t [s]")
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    f = out / f"p6_{name}.png"
    fig.savefig(f, dpi=90)
    plt.close(fig)
    return f.name


# --------------------------------------------------------------------------------------
# The protocol


def _controller_line(name: str, c: str, m: dict[str, Any]) -> str:
    return (f"[p6 {name}] {c:8s}: energy {m['energy_J']:.1f} J "
            f"({_fmt(m.get('energy_ratio_ideal'), '.3f')} x ideal), mean settling "
            f"{m['mean_settling_s']:.2f} s (band {SETTLING_BAND:g}), overshoot max "
            f"{m['overshoot_max']:.5f}, transition/bang-bang max "
            f"{_fmt(m.get('transition_ratio_max'), '.3f')}, IAE {m['iae']:.4f} "
            f"({m.get('wall_time_s', 0.0):.1f} s)")


def _comparison_line(name: str, doc: dict[str, Any]) -> str:
    cmp = doc["comparison"]
    return (f"[p6 {name}] energy ratio {_fmt(cmp['energy_ratio'], '.3f')}, settling ratio "
            f"{_fmt(cmp['mean_settling_ratio'], '.3f')}, targets {cmp['targets']}")


def run_case(name: str, reference: str, h: float, duration: float, delay: float,
             seed: int, params: Parameters, step_length: float = RANDOM_STEP,
             out: Path | None = None, plots: bool = True,
             progress: bool = True, tuning: str = DEFAULT_TUNING, sigma: float = SIGMA,
             controllers: tuple[str, ...] = ALL_CONTROLLERS,
             memory: str = DEFAULT_MEMORY) -> dict[str, Any]:
    """The ``controllers`` on one case; returns its metrics (and writes its plot).
    ``tuning``: the variable PID and zone selector of :func:`tuning_kwargs` ("p6", the
    library defaults, or "thesis", for comparison). Every controller's steps carry the
    limits from its own states (bang-bang time, ideal energy: :mod:`sma_controller.control.ideal`);
    ``ideal`` is also run as a controller of its own."""
    ref = make_reference(reference, delay, step_length, seed)
    kw = tuning_kwargs(tuning)
    runs, metrics = {}, {}
    for c in controllers:
        t0 = time.perf_counter()
        runs[c] = run_controller(c, ref, h, duration, params, seed, sigma=sigma, ideal=True,
                                 memory=memory, **kw)
        metrics[c] = controller_metrics(runs[c], delay, params, kw.get("gains"))
        metrics[c]["wall_time_s"] = time.perf_counter() - t0
        if progress:
            print(_controller_line(name, c, metrics[c]), flush=True)
    doc: dict[str, Any] = {
        "case": name, "reference": ref.to_dict(), "h": h, "sigma": sigma, "delay_s": delay,
        "duration_s": duration, "seed": seed, "memory": memory,
        "settling_band": SETTLING_BAND,
        "estimator": {"sigma0": sigma, "h0": h, "p0_sigma": P0_CORRECT[0],
                      "p0_h": P0_CORRECT[1]},
        **metrics,
    }
    if "variable" in metrics and "fixed" in metrics:
        doc["comparison"] = comparison(metrics["variable"], metrics["fixed"])
    if out is not None and plots:
        title = (f"P6 {name}: {', '.join(controllers)}, {sigma:g} MPa, "
                 f"h = {h:g} W/(m^2 K), seed {seed}")
        doc["figure"] = plot_case(name, runs, title, out, delay)
    if progress and "comparison" in doc:
        print(_comparison_line(name, doc), flush=True)
    return doc


def run_one(case: dict[str, Any]) -> dict[str, Any]:
    """The batch worker (:mod:`sma_controller.experiments.batch`): :func:`run_case` on the JSON-able
    description of one P6 case (its ``name``, ``reference``, ``h``, ``duration``,
    ``delay``, ``seed``, ``step_length``, ``tuning``, ``sigma``, ``controllers``,
    ``memory``, the model parameter values ``params``, the plot directory ``out`` or
    None), without printing."""
    out = case.get("out")
    return run_case(case["name"], case["reference"], case["h"], case["duration"],
                    case["delay"], case["seed"], Parameters.from_dict(case["params"]),
                    case["step_length"], Path(out) if out else None, out is not None,
                    progress=False, tuning=case["tuning"],
                    sigma=case.get("sigma", SIGMA),
                    controllers=tuple(case.get("controllers", ALL_CONTROLLERS)),
                    memory=case.get("memory", DEFAULT_MEMORY))


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def parse_controllers(text: str) -> tuple[str, ...]:
    """``--controllers``: a comma-separated subset of :data:`ALL_CONTROLLERS`."""
    names = tuple(c.strip() for c in str(text).split(",") if c.strip())
    bad = [c for c in names if c not in ALL_CONTROLLERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"controllers: a comma-separated subset of {','.join(ALL_CONTROLLERS)}, "
            f"got {text!r}")
    return tuple(dict.fromkeys(names))


def tuning(name: str = DEFAULT_TUNING) -> dict[str, Any]:
    """The tuning ``name`` as recorded in metrics.json: the zone selector's tuned
    arguments, the variable PID gains that differ from thesis 9.1
    (:meth:`VariablePidGains.thesis`) and the variable PID options."""
    kw = tuning_kwargs(name)
    sel = ZoneSelector(Parameters.thesis(), **kw["zone_selector"])
    thesis = VariablePidGains.thesis()
    return {"name": name,
            "zone_selector": {k: getattr(sel, k) for k in THESIS_ZONE_SELECTOR},
            "variable_gains_changed": {k: v for k, v in kw["gains"].to_dict().items()
                                       if v != getattr(thesis, k)},
            "variable_options": kw["options"].to_dict()}


def add_arguments_p6(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("p6")
    g.add_argument("--reference", choices=("square", "random"), default=None,
                   help="one case (default: both thesis cases)")
    g.add_argument("--sigma", type=float, default=SIGMA,
                   help="load (plant, and the estimator's sigma0) [MPa]")
    g.add_argument("--controllers", type=parse_controllers, default=ALL_CONTROLLERS,
                   help="comma-separated subset of " + ",".join(ALL_CONTROLLERS)
                        + " (default: all)")
    g.add_argument("--h", type=float, default=None,
                   help=f"plant (and estimator h0) convection [W/(m^2 K)]; default "
                        f"{SQUARE_H:g} square, {RANDOM_H:g} random")
    g.add_argument("--delay", type=float, default=DELAY,
                   help="initial delay at 0 V (parameter conditioning) [s]")
    g.add_argument("--duration", type=float, default=None,
                   help=f"run length [s] (default {SQUARE_DURATION:g} square, "
                        f"{RANDOM_DURATION:g} random, with the default delay)")
    g.add_argument("--step-length", type=float, default=RANDOM_STEP,
                   help="random steps: step length [s]")
    g.add_argument("--tuning", choices=TUNINGS, default=DEFAULT_TUNING,
                   help="variable PID and zone selector: trim_contract_hold (the library "
                        "defaults), limits (the defaults before, tuned on control-bench), "
                        "recovery, trim, trim_only, trim_contract (issue 15), p6 (issue 5) "
                        "or thesis 9.1 / MODEL.md 9")
    batch.add_batch_arguments(parser)


def run_p6(args) -> dict[str, Any]:
    """P6: variable vs fixed PID (MODEL.md 10, thesis 9.2)."""
    p: Parameters = args.parameters
    kinds = (args.reference,) if args.reference else ("square", "random")
    todo = []
    for kind in kinds:
        h = args.h if args.h is not None else (SQUARE_H if kind == "square" else RANDOM_H)
        base = (SQUARE_DURATION if kind == "square" else RANDOM_DURATION) - DELAY
        duration = args.duration if args.duration is not None else args.delay + base
        if duration <= args.delay:
            raise SystemExit(f"p6: --duration ({duration:g} s) must exceed --delay "
                             f"({args.delay:g} s)")
        todo.append({"name": kind, "reference": kind, "h": h, "duration": duration,
                     "delay": args.delay, "seed": args.seed, "step_length": args.step_length,
                     "tuning": args.tuning, "params": p.to_dict(), "sigma": args.sigma,
                     "controllers": list(args.controllers),
                     "out": str(args.out) if args.plots and args.out is not None else None,
                     "memory": getattr(args, "memory", DEFAULT_MEMORY)})
    results = batch.run_cases(run_one, todo, jobs=getattr(args, "jobs", 1),
                              dask=getattr(args, "dask", None), label="p6")
    cases = {}
    for kind, doc in zip(kinds, results):
        cases[kind] = doc
        if batch.is_failure(doc):
            print(f"[p6 {kind}] FAILED: {doc['error']}", flush=True)
            continue
        for c in args.controllers:
            print(_controller_line(kind, c, doc[c]), flush=True)
        if "comparison" in doc:
            print(_comparison_line(kind, doc), flush=True)
    failed = batch.failures(results)
    seeds = {"noise": args.seed, "reference": args.seed if "random" in kinds else None}
    if len(cases) == 1:
        doc = dict(next(iter(cases.values())))
    else:
        doc = {"cases": cases}
        if not failed and all("comparison" in c for c in cases.values()):
            doc["all_targets_met"] = all(c["comparison"]["all_targets_met"]
                                         for c in cases.values())
        elif failed:
            doc["all_targets_met"] = None
    doc["failed_cases"] = failed
    doc["tuning"] = tuning(args.tuning)
    doc["seeds"] = seeds
    return doc
