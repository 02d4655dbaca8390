"""Closed-loop composition without ROS: plant + estimator + zone selector + controller +
reference, in the tick order of GRAPH.md ("Rate and order of one 5 ms tick").

One :meth:`ClosedLoop.tick` at tick k (t_k = k t_s):

1. the plant's sample of tick k: the measured strain y(k) (ground truth kept for records);
2. the estimator predicts with voltage(k-1) and the zone of tick k-1 and updates with
   y(k): ``estimate(k) = estimator.step(v(k-1), y(k), zone(k-1))``; zone(k-1) is the zone
   selector's transformation zone of tick k-1, or None (the estimator's own choice) when
   there is no zone selector;
3. the reference r(k) = reference.value(t_k);
4. the zone selector: zone(k) from estimate(k), e(k) = r(k) - y(k), y(k), the reference
   change flag and the estimator's zone;
5. the controller: voltage(k) from (t_k, r(k), y(k), zone(k), estimate(k)); while the
   reference is not active (its initial delay: the parameter conditioning of thesis
   8.3.5) the controller is not called and the voltage is 0 V, or the open-loop
   ``rest_voltage(t_k)`` when given (e.g. a calibration excursion, issue 14);
6. the plant holds voltage(k) over [k, k+1): ``plant.step(v(k))`` gives the sample of
   tick k+1.

The first tick (k = 0) predicts with v(-1) = 0 V and zone(-1) = none from the estimator's
initial state (a rest state, on which that prediction only adds Q). Everything is
deterministic: the same objects give bitwise the same numbers as the ROS graph in
lockstep, provided the nodes make the same calls in the same order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


#: Default of ``ClosedLoop(estimator_zone_from_selector=...)``. False: the estimator picks
#: the zone of each prediction itself (``step(..., zone=None)``), from its posterior of
#: tick k-1 and voltage(k-1), the plant's own rule. The zone selector's transformation
#: zone of tick k-1 can only use voltage(k-2) (the selector runs before the controller),
#: and in closed loop the thermal balance of a holding wire changes sign with the
#: controller's noise on almost every tick, so that one-tick lag mismatches the plant's
#: zone on every flip. Measured (fixed PID, seed 1): the estimator's zone agrees with the
#: plant's on 99.8 % of the P5 ticks with its own choice, 92 % with the selector's (P4:
#: 99.2-99.7 % vs 88-91 %), and the h error std grows from 0.042 to 0.050 (P5).
ESTIMATOR_ZONE_FROM_SELECTOR = False


class Controller(Protocol):
    """What the loop asks of a controller (duck typed)."""

    def command(self, t: float, reference: float, strain: float, zone: int,
                estimate: Any) -> float:
        """Voltage [V] of tick k from t_k [s], r(k), y(k) [strain], the control zone and
        the estimate of tick k."""


class ErrorController:
    """Adapter for controllers of the strain error only, e.g.
    ``sma_controller.control.pid.FixedPid``:
    ``command(...) = pid.update(r(k) - y(k))`` (the measured strain, thesis 6.2)."""

    def __init__(self, pid: Any) -> None:
        self.pid = pid

    def command(self, t: float, reference: float, strain: float, zone: int,
                estimate: Any) -> float:
        return self.pid.update(reference - strain)


class OpenLoopVoltage:
    """A voltage [V] that is a function of time only (``fn(t)``), e.g. a pulse train."""

    def __init__(self, fn: Callable[[float], float]) -> None:
        self.fn = fn

    def command(self, t: float, reference: float, strain: float, zone: int,
                estimate: Any) -> float:
        return float(self.fn(t))


class PulseTrain:
    """Voltage ``level`` [V] inside the intervals [start, end) [s] of ``pulses``, 0 V
    elsewhere (open loop)."""

    def __init__(self, pulses: list[tuple[float, float]], level: float = 1.0) -> None:
        self.pulses = [(float(a), float(b)) for a, b in pulses]
        self.level = float(level)

    def __call__(self, t: float) -> float:
        for a, b in self.pulses:
            if a - 1e-9 <= t < b - 1e-9:
                return self.level
        return 0.0


@dataclass(frozen=True, slots=True)
class TickRecord:
    """Everything that happened in one tick: k, t [s], reference r(k) [strain] and
    whether it is active, the voltage v(k) [V], the control zone(k), the zone given to
    the estimator (zone(k-1) or None), the plant's sample (ground truth and measured
    strain) and the estimate of tick k."""

    k: int
    t: float
    reference: float
    reference_active: bool
    voltage: float
    zone: int
    estimator_zone_in: int | None
    truth: Any
    estimate: Any


class ClosedLoop:
    """The loop of the module docstring. ``plant``: an ``sma_plant.model.Actuator`` (or an
    object with ``state`` and ``step(voltage)``); ``estimator``: an
    ``sma_ekf.filter.StateEstimator``; ``controller``: an object with ``command`` (see
    :class:`Controller`; None gives 0 V); ``reference``: an
    ``sma_controller.control.reference.Reference`` (None: always active, r = 0);
    ``zone_selector``: an ``sma_controller.control.zones.ZoneSelector`` or None;
    ``estimator_zone_from_selector``: feed the selector's transformation zone of tick k-1
    to the estimator (thesis 7.1) instead of None (the estimator's own choice, which
    decides the zone of [k-1, k) with voltage(k-1) itself: the default, see
    :data:`ESTIMATOR_ZONE_FROM_SELECTOR`); ``resistance_sensor``: a
    ``sma_plant.model.self_sensing.ResistanceSensor`` (self-sensing, issue 14) measuring the
    plant's R_el of tick k with voltage(k-1); its sample and variance are passed to
    ``estimator.step(..., resistance=, resistance_variance=)``. None: strain only.
    ``rest_voltage``: a function of t [s] giving the voltage [V] while the reference is
    not active (default None: 0 V), e.g. a :class:`PulseTrain`.
    """

    def __init__(self, plant: Any, estimator: Any, controller: Any = None,
                 reference: Any = None, zone_selector: Any = None,
                 estimator_zone_from_selector: bool | None = None,
                 resistance_sensor: Any = None,
                 rest_voltage: Callable[[float], float] | None = None) -> None:
        self.plant = plant
        self.rest_voltage = rest_voltage
        self.estimator = estimator
        self.controller = controller
        self.reference = reference
        self.zone_selector = zone_selector
        self.resistance_sensor = resistance_sensor
        if estimator_zone_from_selector is None:
            estimator_zone_from_selector = ESTIMATOR_ZONE_FROM_SELECTOR
        self.estimator_zone_from_selector = bool(estimator_zone_from_selector
                                                 and zone_selector is not None)
        self.dt = float(estimator.dt)
        self.k = 0
        self.voltage = 0.0  # v(k-1)
        self.zone_for_estimator: int | None = 0 if self.estimator_zone_from_selector else None
        self._step_index: int | None = None

    def tick(self) -> TickRecord:
        """Run tick k (module docstring) and return its record."""
        k = self.k
        t = k * self.dt
        truth = self.plant.state
        y = truth.strain_measured
        zone_in = self.zone_for_estimator
        sensor = self.resistance_sensor
        if sensor is None:
            est = self.estimator.step(self.voltage, y, zone_in)
        else:
            r_m, r_var = sensor.measure(self.voltage, truth.r_el)
            est = self.estimator.step(self.voltage, y, zone_in, resistance=r_m,
                                      resistance_variance=r_var)
        ref = self.reference
        if ref is not None:
            r = float(ref.value(t))
            active = bool(ref.active(t))
            idx = ref.step_index(t)
            changed = self._step_index is not None and idx != self._step_index
            self._step_index = idx
        else:
            r, active, changed = 0.0, True, False
        zone = 0
        zs = self.zone_selector
        if zs is not None:
            zone = int(zs.update(est.T1, est.sigma, est.xi, est.xi_s, r - y, y,
                                 reference_changed=changed, estimator_zone=est.zone))
            if self.estimator_zone_from_selector:
                self.zone_for_estimator = int(zs.transformation_zone)
        if active and self.controller is not None:
            v = float(self.controller.command(t, r, y, zone, est))
        elif not active and self.rest_voltage is not None:
            v = float(self.rest_voltage(t))
        else:
            v = 0.0
        self.plant.step(v, self.dt)
        self.voltage = v
        self.k = k + 1
        return TickRecord(k, t, r, active, v, zone, zone_in, truth, est)

    def run(self, duration: float, recorder: TraceRecorder | None = None) -> TraceRecorder:
        """Run ``duration`` [s] (round(duration / t_s) ticks) into ``recorder``."""
        rec = recorder if recorder is not None else TraceRecorder()
        n = int(round(duration / self.dt))
        for _ in range(n):
            rec.add(self.tick())
        return rec


_TRUTH = ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "strain_measured", "r_el", "sigma",
          "h", "zone")
_EST = ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h", "zone",
        "prediction_zone", "innovation", "innovation_variance", "nis")
_EST_VAR = ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h")
#: estimate attributes recorded when the estimator has them (NaN otherwise): the
#: resistance channel and the parameter corrections of issue 14
_EST_OPTIONAL = ("nis_strain", "nis_resistance", "innovation_resistance", "eps_L_correction",
                 "dT_correction", "dT_A_correction", "dT_M_correction", "T_inf_correction",
                 "c2_correction", "P_in_correction")


class TraceRecorder:
    """Traces of a run as numpy arrays (:meth:`arrays`): ``t``, ``reference``,
    ``reference_active``, ``voltage``, ``zone``, ``estimator_zone_in`` (-1 for None),
    ``true_<q>`` for the plant's T1, T2, xi_s, xi_t, xi, strain, strain_measured, r_el,
    sigma, h, zone; ``est_<q>`` for the estimate's nine quantities, zone,
    prediction_zone, innovation, innovation_variance, nis (and, with ``optional`` and when
    the estimate has them, nis_strain, nis_resistance, innovation_resistance,
    eps_L_correction, dT_correction, dT_A_correction, dT_M_correction, T_inf_correction,
    c2_correction, P_in_correction:
    the issue-14 channels);
    ``var_<q>`` the diagonal of the estimate's 9x9 covariance."""

    def __init__(self, optional: bool = False) -> None:
        self.optional = bool(optional)
        self._cols: dict[str, list] = {}
        for name in ("t", "reference", "reference_active", "voltage", "zone",
                     "estimator_zone_in"):
            self._cols[name] = []
        for q in _TRUTH:
            self._cols["true_" + q] = []
        for q in _EST:
            self._cols["est_" + q] = []
        for q in _EST_VAR:
            self._cols["var_" + q] = []

    def add(self, r: TickRecord) -> None:
        c = self._cols
        c["t"].append(r.t)
        c["reference"].append(r.reference)
        c["reference_active"].append(r.reference_active)
        c["voltage"].append(r.voltage)
        c["zone"].append(r.zone)
        c["estimator_zone_in"].append(-1 if r.estimator_zone_in is None
                                      else r.estimator_zone_in)
        tr = r.truth
        for q in _TRUTH:
            c["true_" + q].append(getattr(tr, q))
        e = r.estimate
        for q in _EST:
            c["est_" + q].append(getattr(e, q))
        d = np.diag(e.covariance)
        for i, q in enumerate(_EST_VAR):
            c["var_" + q].append(float(d[i]))
        for q in _EST_OPTIONAL if self.optional else ():
            if hasattr(e, q):
                c.setdefault("est_" + q, []).append(getattr(e, q))

    def __len__(self) -> int:
        return len(self._cols["t"])

    def arrays(self) -> dict[str, np.ndarray]:
        """All traces as numpy arrays (a new dict each call)."""
        return {k: np.asarray(v) for k, v in self._cols.items()}


def applied_voltages(traces: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], applied voltage [V] per plant step) of a run's traces: the voltage the
    plant integrates over step k is the one the loop computed at tick k - 1 (0 V at
    k = 0)."""
    v = np.asarray(traces["voltage"], dtype=float)
    return np.asarray(traces["t"], dtype=float), np.concatenate([[0.0], v[:-1]])
