"""Zone logic of the controller: estimator zones and control zones a-h (no rclpy).

Implements MODEL.md sections 8 and 9 (thesis 7.3, 7.5 and 9):

* :class:`EstimatorZone`, :class:`ControlZone`: the zone codes. Their numbers equal the
  constants of ``sma_msgs/EstimatedState.EST_ZONE_*`` and ``sma_msgs/ControlZone.ZONE_*``.
* :func:`transformation_zone`: the estimator zones a, b, c (MODEL.md section 8), a pure
  function of plain floats, shared with the estimator (``sma_ekf``) so that both pick the
  zone with the same conditions.
* :class:`ZoneSelector`: the control zones a-h (MODEL.md section 9), with the 50 Hz
  derivative filters and the 0.1 s hold after a sign change of the strain rate.

Units (MODEL.md section 1): degC, MPa, strain as a fraction, seconds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import IntEnum
from types import MappingProxyType
from typing import Any

from sma_plant.model import lowpass_alpha


class EstimatorZone(IntEnum):
    """Estimator (transformation) zones, MODEL.md section 8; = EstimatedState.EST_ZONE_*."""

    NONE = 0  # no transformation
    A = 1  # austenite transformation (heating), plant zone 1
    B = 2  # stress-induced martensite (cooling), plant zone 2
    C = 3  # thermal martensite, plant zone 3 merged with 5'''


class ControlZone(IntEnum):
    """Control zones, MODEL.md section 9; = sma_msgs/ControlZone.ZONE_*."""

    UNKNOWN = 0
    A = 1  # austenite heating (estimator zone a)
    B = 2  # stress-induced martensite cooling (estimator zone b)
    C = 3  # thermal martensite cooling (estimator zone c)
    D = 4  # free heating: no transformation, e < 0, xi > 0
    E = 5  # free cooling: no transformation, e > 0, xi < 1
    F = 6  # 100 % austenite: xi = 0 and e < 0 (cannot contract further)
    G = 7  # 100 % martensite: xi = 1 and e > 0 (cannot elongate further)
    H = 8  # austenite holding: entered from a when e reaches 0


_EZ_NONE = EstimatorZone.NONE
#: the zones of one stay for the h entry after a cooling (``hold_after_cooling``), and
#: with ``hold_after_free_cooling``
_COOL_STAY = (ControlZone.B, ControlZone.C)
_COOL_STAY_FREE = (ControlZone.B, ControlZone.C, ControlZone.E)
_EZ_A = EstimatorZone.A
_EZ_B = EstimatorZone.B
_EZ_C = EstimatorZone.C


def transformation_zone(params: Any, T1: float, sigma: float, dT1: float, dsigma: float,
                        xi_s: float, xi: float) -> EstimatorZone:
    """Estimator zone from the state and its rates, MODEL.md section 8 (thesis 7.3).

    Arguments: ``T1`` [degC], ``sigma`` [MPa], their rates ``dT1`` [degC/s] and
    ``dsigma`` [MPa/s], the stress-induced and total martensite fractions ``xi_s``,
    ``xi``. With T_aust = T1 - sigma/C_A (eq. 7.12) and sigma_mart = sigma - C_M (T1 - M_S)
    (eq. 7.13 with C_M, MODEL.md section 9), the zones are tested in the order a, b, c:

    * a: A_S < T_aust < A_F and dT_aust = dT1 - dsigma/C_A > 0 and xi > 0 (plant zone 1);
    * b: T1 > M_S and sigma_S_cr < sigma_mart < sigma_F_cr and
      dsigma_mart = dsigma - C_M dT1 > 0 and xi_s < 1 (plant zone 2, corrected sign);
    * c: M_F < T1 < M_S and sigma < sigma_F_cr and dT1 <= 0 and xi < 1 (plant zones 3 and
      5''' merged; ``xi < 1`` so that there is martensite left to form);
    * otherwise NONE.

    Any non-finite input gives NONE. ``params`` needs
    ``A_S, A_F, M_S, M_F, C_A, C_M, sigma_S_cr, sigma_F_cr`` and the ``t_aust`` /
    ``sigma_mart`` methods of :class:`sma_plant.model.Parameters` (the equations are
    written there once).
    """
    p = params
    if not math.isfinite(T1 + sigma + dT1 + dsigma + xi_s + xi):
        return _EZ_NONE
    t_aust = p.t_aust(T1, sigma)
    if p.A_S < t_aust < p.A_F and dT1 - dsigma / p.C_A > 0.0 and xi > 0.0:
        return _EZ_A
    if T1 > p.M_S:
        s_mart = p.sigma_mart(T1, sigma)
        if p.sigma_S_cr < s_mart < p.sigma_F_cr and dsigma - p.C_M * dT1 > 0.0 and xi_s < 1.0:
            return _EZ_B
        return _EZ_NONE
    if p.M_F < T1 < p.M_S and sigma < p.sigma_F_cr and dT1 <= 0.0 and xi < 1.0:
        return _EZ_C
    return _EZ_NONE


def strain_error(reference: float, strain: float) -> float:
    """Strain error e = eps_ref - eps [fraction], MODEL.md section 9 (e < 0: too long,
    heat). The one place this subtraction is written: the offline loop and the nodes
    (zone selector, controller) compute the error through it, so both give bitwise the
    same numbers."""
    return reference - strain


def reference_changed(previous_index: int | None, index: int) -> bool:
    """True when the reference's ``step_index`` differs from the previous tick's; False
    on the first tick (``previous_index`` None). What :meth:`ZoneSelector.update` takes
    as ``reference_changed``, in the offline loop and in the zone selector node."""
    return previous_index is not None and index != previous_index


def _positive(name: str, value: float, allow_inf: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
        raise ValueError(f"{name}: must be a number > 0, got {value!r}")
    if value <= 0.0 or (math.isinf(value) and not allow_inf):
        raise ValueError(f"{name}: must be > 0{'' if allow_inf else ' and finite'}, got {value}")
    return float(value)


def _nonneg(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")
    if value < 0.0:
        raise ValueError(f"{name}: must be >= 0, got {value}")
    return float(value)


_VALID_ESTIMATOR_ZONES = frozenset(int(z) for z in EstimatorZone)

#: The :class:`ZoneSelector` arguments whose defaults are the P6 tuning
#: (``sma_controller.experiments.protocols_control``), at their MODEL.md section 9 / thesis values:
#: ``ZoneSelector(params, **THESIS_ZONE_SELECTOR)`` (= :meth:`ZoneSelector.thesis`) is the
#: table of MODEL.md section 9 exactly.
THESIS_ZONE_SELECTOR: Mapping[str, Any] = MappingProxyType(
    {"hold_after_cooling": False, "error_deadband": 0.0, "heat_when_too_long": False,
     "leave_hold_beyond": 0.0, "hold_after_free_heating": False,
     "hold_after_free_cooling": False})
_TIME_EPS = 1e-9  # [s] tolerance when comparing accumulated times


class ZoneSelector:
    """Control zone selection a-h, MODEL.md section 9 (thesis 7.3, 7.5, 9).

    Call :meth:`update` once per tick with the estimate, the strain error and the strain.

    **Derivatives** (thesis 7.5). The rates of T1 and sigma are backward differences
    (x_k - x_{k-1}) / dt of the estimate, each low-pass filtered by the first-order filter
    of :func:`lowpass_alpha` at ``derivative_cutoff_hz`` (50 Hz). The filtered rates of
    T_aust and sigma_mart are the linear combinations dT_aust = dT1 - dsigma/C_A and
    dsigma_mart = dsigma - C_M dT1 of the filtered dT1 and dsigma: because the filter is
    linear and starts from zero, this equals filtering the three derivatives separately,
    as the thesis does, and keeps :func:`transformation_zone` the single place where the
    zone conditions are written. The first sample (and the first after a non-finite
    input) has no previous value: the rates keep their last filtered value (0 at start).

    **Transformation zone and precedence.** If ``estimator_zone`` is given (the zone the
    estimator picked with :func:`transformation_zone` and its own model rates, which have
    no filter delay) and ``use_estimator_zone`` is true, it is used; otherwise the zone
    computed here from the filtered rates. Both are exposed
    (:attr:`transformation_zone`, :attr:`computed_transformation_zone`).

    **Control zone**, tested in this order (first match wins; ``b`` = ``error_deadband``,
    5e-4 by default, the P6 tuning; 0 gives exactly the MODEL.md table):

    1. non-finite input: the last zone is kept and :attr:`fault` is set;
    2. hold active (see below): the held zone;
    3. h latch: the zone was H and the reference did not change: stay in H unless b or c
       *start* (MODEL.md: "left when the reference changes or b/c start") while
       |e| > b. A b/c transformation already running when H was entered (possible only
       with ``hold_after_cooling``) does not count until it has stopped once. With b > 0
       a b/c flicker that leaves the strain within the deadband (the hold after a cooling
       sits on the b boundary, where the estimate's noise toggles the rate sign) keeps H.
       Extension (``leave_hold_beyond``, issue 15; 0 = never, the default, as MODEL.md,
       the thesis and the P6 tuning; 1e-3 in the "recovery" tuning of
       ``sma_controller.experiments.protocols_control``): H is also left when the wire
       is too long by more than that, e < -``leave_hold_beyond`` (the settling band of
       the benchmark). The
       hold works in estimated temperatures; on a wire whose transformation temperatures
       are 2 degC below the model's, the estimated T1 was 14 degC high after a contraction
       at h = 5 and the hold kept the true wire below its austenite start, 1.3e-3 too long
       for the rest of the step (control-bench, cold2, random seed 3, the last step),
       while the latch waited for a b/c start that never came. Leaving H gives d (full
       voltage) and the contraction is redone on the measured error. Not the default: on
       the control benchmark the recovery tuning fixed that step but not the benchmark
       as a whole (README, "Controllers against the physical limits");
    4. h entry, no reference change on this tick: the zone was A, e >= 0, e was < 0 at
       some tick of this stay in A (e *reached* 0 from below: a reference step that makes
       e > 0 while heating does not enter H) and the transformation zone is not b or c.
       Extension (``hold_after_cooling``, on by default, the P6 tuning; off in MODEL.md
       and the thesis, which says in 9: "a similar zone could be defined for the cooling
       direction"): also from B or C when e <= 0 after e was > 0 during this stay (the
       elongation reached the reference). Extension (``hold_after_free_heating``, issue
       15; off by default as in MODEL.md, the thesis and the P6 tuning, on in the
       "recovery" and "trim" tunings): also from D when
       0 <= e <= b and the transformation zone is not b or c (see 8). Extension
       (``hold_after_free_cooling``, issue 15; on by default, the "trim_contract_hold"
       tuning; off in MODEL.md, the thesis, the P6 and the "limits" tunings): also from
       E when e <= 0 after e was > 0 during this stay in e, b or c (one stay: the moves
       between them keep the memory), i.e. an elongation that reached r in free cooling
       is held as one in b does. On a wire whose transformation temperatures differ from
       the model's the estimator can see
       no transformation through an elongation (estimated T1 12-15 degC low on
       rho+5_epsL-5, h = 5): it reached r in e, which never enters h, ran 4.5e-4 past r,
       and b's PID, entered after the crossing, heated the wire for the rest of the
       step without contracting it (1.77x the ideal's energy on that step;
       control-bench, tuning seed 11, the third step);
    5. f: xi <= xi_tolerance and e < -b (fully austenitic, the wire cannot contract any
       more); g: xi >= 1 - xi_tolerance and e > b (fully martensitic, cannot elongate any
       more). They come before a-e because inside them the error cannot be corrected by
       the transformation; this is what thesis 7.3 introduces them for;
    6. a, b, c from the transformation zone. Extension (``heat_when_too_long``, on by
       default, issue 15; off in MODEL.md, the thesis and the P6 tuning): a b or c zone
       while the wire is too long, e < -b, gives d (full voltage) instead. The hold after
       a cooling sits on the b boundary, where the estimator's zone flickers between b
       and none; a reference step that then asks for a contraction found b on its first
       tick, and zone b's PID (Kp -300: 0.24 V for an 8e-4 step, less than the hold's
       0.44 V) let the wire cool and elongate 5e-4 the wrong way for 1.25 s before d took
       over (control-bench, tuning seed 103, h = 20, a contraction 1.44 -> 1.36 %: 3.5 to
       3.7 times its bang-bang time at 150, 200 and 250 MPa). Heating is the only way to
       contract, so d is what a b/c zone must give when e < -b;
    7. d: e < -b (xi > tolerance here); e: e > b (xi < 1 - tolerance here);
    8. |e| <= b and no transformation: the last zone is kept, except that D (full voltage)
       and UNKNOWN become E. With b = 0 this is the measure-zero case e == 0; with b > 0
       (extension) a small error no longer switches to d's full voltage, e.g. when the
       b-zone PID has just stopped an elongation a hair past the reference. With
       ``hold_after_free_heating`` D stays D while e < 0, so a contraction in d (the
       estimator sees no transformation: on a wire whose transformation temperatures
       differ from the model's) goes on to the reference and enters h as one in a does;
       without it d became e at -b, whose weak PID left the wire 4e-4 too long for 17 s
       (control-bench, cold2, h = 5, random seed 3, the last step).

    **Hold** (thesis 7.5: "holds the current zone for up to 0.1 s after the commutation").
    The strain rate is the backward difference of ``strain`` (the measured strain, as in
    the thesis) low-pass filtered at ``strain_rate_cutoff_hz``; its sign is tracked with a
    Schmitt trigger of half-width ``strain_rate_deadband`` [1/s]: the sign becomes +1
    above +deadband and -1 below -deadband and is otherwise kept. A change between +1 and
    -1 is a commutation: the zone of the previous tick is held on this tick and the
    following ones until ``hold_s`` has passed since the commutation (20 ticks of 5 ms for
    0.1 s). Commutations during a hold do not extend it (else noise could freeze the zone
    for ever). A reference change ends the hold at once (a new set point must act now),
    which is why it is "up to" 0.1 s. The filter and deadband are needed because the
    measurement noise of MODEL.md section 7 (variance 5e-8, 10 Hz) gives a raw
    backward-difference rate with a standard deviation of 0.013 /s, larger than the
    transformation rates (~1e-3..4e-3 /s); after a 1 Hz filter it is 5.3e-4 /s, and a
    deadband of 2e-3 /s (3.8 sigma) leaves about one noise commutation per minute
    (numbers from a 10 min simulation of that noise). The internal states of the
    selector (filters, h entry memory) keep updating during a hold.

    **Defaults: the issue-15 tuning** (since session 10 with ``hold_after_cooling``,
    ``heat_when_too_long`` and ``hold_after_free_cooling`` on), built on the P6 tuning
    (``sma_controller.experiments.protocols_control``, "Tuning", has the measurements).
    ``hold_after_cooling`` True and ``error_deadband`` 5e-4 (5.7 standard deviations of
    the 8.8e-5 measurement noise, half the 0.1 % settling band) depart
    from MODEL.md section 9 (h entered from a only, b = 0); :data:`THESIS_ZONE_SELECTOR`
    / :meth:`thesis` give the MODEL.md table exactly. In P6 (seed 1, with the default
    variable PID) ``hold_after_cooling`` off raises the energy from 324.0 to 342.5 J and
    the mean settling time from 4.41 to 20.4 s on the square (zone b's PID stops the
    elongations late: overshoot 1.5e-3, 4 of 10 steps never settle), from 328.1 to
    347.8 J and 3.98 to 8.15 s on the random steps; ``error_deadband`` 0 costs 6.5 J and
    1.1 s of mean settling on the square, 16.9 J on the random steps (the measured
    error's noise throws the hold out to b or d).

    ``params`` needs the fields of :func:`transformation_zone`; ``dt`` defaults to
    ``params.t_s``.
    """

    def __init__(self, params: Any, dt: float | None = None,
                 derivative_cutoff_hz: float = 50.0, hold_s: float = 0.1,
                 xi_tolerance: float = 0.01, strain_rate_cutoff_hz: float = 1.0,
                 strain_rate_deadband: float = 2e-3, use_estimator_zone: bool = True,
                 hold_after_cooling: bool = True, error_deadband: float = 5e-4,
                 heat_when_too_long: bool = True, leave_hold_beyond: float = 0.0,
                 hold_after_free_heating: bool = False,
                 hold_after_free_cooling: bool = True) -> None:
        self.params = params
        self.dt = _positive("dt", params.t_s if dt is None else dt)
        self.derivative_cutoff_hz = _positive("derivative_cutoff_hz", derivative_cutoff_hz,
                                              allow_inf=True)
        self.hold_s = _nonneg("hold_s", hold_s)
        xi_tolerance = _nonneg("xi_tolerance", xi_tolerance)
        if not xi_tolerance < 0.5:
            raise ValueError(f"xi_tolerance: must be < 0.5, got {xi_tolerance}")
        self.xi_tolerance = xi_tolerance
        self.strain_rate_cutoff_hz = _positive("strain_rate_cutoff_hz", strain_rate_cutoff_hz,
                                               allow_inf=True)
        self.strain_rate_deadband = _nonneg("strain_rate_deadband", strain_rate_deadband)
        self.use_estimator_zone = bool(use_estimator_zone)
        self.hold_after_cooling = bool(hold_after_cooling)
        self.error_deadband = _nonneg("error_deadband", error_deadband)
        self.heat_when_too_long = bool(heat_when_too_long)
        self.leave_hold_beyond = _nonneg("leave_hold_beyond", leave_hold_beyond)
        self.hold_after_free_heating = bool(hold_after_free_heating)
        self.hold_after_free_cooling = bool(hold_after_free_cooling)
        self.reset()

    @classmethod
    def thesis(cls, params: Any, **kwargs: Any) -> ZoneSelector:
        """The selector of MODEL.md section 9 / thesis 7.3 exactly: the defaults with
        :data:`THESIS_ZONE_SELECTOR` (no h after a cooling, no error deadband); other
        keyword arguments as in the constructor."""
        return cls(params, **{**THESIS_ZONE_SELECTOR, **kwargs})

    def reset(self) -> None:
        """Back to the initial state: zone UNKNOWN, rates 0, no hold."""
        self.time = 0.0  # [s] time since the start (sum of the dt of all updates)
        self.zone = ControlZone.UNKNOWN
        self.held = False
        self.fault = False
        self.transformation_zone = EstimatorZone.NONE
        self.computed_transformation_zone = EstimatorZone.NONE
        self.dT1 = 0.0  # [degC/s] filtered
        self.dsigma = 0.0  # [MPa/s] filtered
        self.strain_rate = 0.0  # [1/s] filtered rate of the (measured) strain
        self.strain_rate_sign = 0  # Schmitt-trigger sign: -1, 0 (not yet known), +1
        self._prev_T1: float | None = None
        self._prev_sigma: float | None = None
        self._prev_strain: float | None = None
        self._hold_until: float | None = None
        self._a_error_was_negative = False  # e < 0 seen during the current stay in A
        # e > 0 seen during the current stay in B/C (and E, with hold_after_free_cooling)
        self._cool_error_was_positive = False
        self._h_armed = False  # in H: b/c not running since (a b/c start now leaves H)

    # ---- derived rates -----------------------------------------------------------------
    @property
    def dT_aust(self) -> float:
        """Filtered rate of T_aust [degC/s]: dT1 - dsigma / C_A."""
        return self.dT1 - self.dsigma / self.params.C_A

    @property
    def dsigma_mart(self) -> float:
        """Filtered rate of sigma_mart [MPa/s]: dsigma - C_M dT1."""
        return self.dsigma - self.params.C_M * self.dT1

    # ---- one tick ------------------------------------------------------------------------
    def update(self, T1: float, sigma: float, xi: float, xi_s: float, error: float,
               strain: float, reference_changed: bool = False,
               estimator_zone: int | None = None, dt: float | None = None) -> ControlZone:
        """Advance one tick and return the control zone.

        ``T1`` [degC], ``sigma`` [MPa], ``xi``, ``xi_s`` [fraction]: the estimate;
        ``error`` = eps_ref - eps [fraction]; ``strain`` [fraction]: the strain whose rate
        triggers the hold (the measured one in the thesis); ``reference_changed``: true on
        the tick where the reference value changed (e.g. its step_index incremented);
        ``estimator_zone``: optional estimator zone code 0..3; ``dt`` [s] defaults to the
        constructor's.
        """
        if dt is None:
            dt = self.dt
        ok = isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0
        if ok:
            self.time += dt
        values = (T1, sigma, xi, xi_s, error, strain)
        if not ok or not all(math.isfinite(v) for v in values):
            # never propagate: keep the zone, restart the differences at the next good tick
            self.fault = True
            self._prev_T1 = self._prev_sigma = self._prev_strain = None
            return self.zone
        ez_given = None
        self.fault = False
        if estimator_zone is not None:
            try:
                code = int(estimator_zone)
            except (TypeError, ValueError):
                code = -1
            if code in _VALID_ESTIMATOR_ZONES:
                ez_given = EstimatorZone(code)
            else:
                self.fault = True  # invalid code: ignored, the own zone is used

        # 1. filtered rates of the estimate (backward difference + first-order low-pass)
        a = lowpass_alpha(self.derivative_cutoff_hz, dt)
        if self._prev_T1 is not None:
            self.dT1 += a * ((T1 - self._prev_T1) / dt - self.dT1)
            self.dsigma += a * ((sigma - self._prev_sigma) / dt - self.dsigma)
        self._prev_T1 = T1
        self._prev_sigma = sigma

        # 2. transformation zone: the estimator's if given (and allowed), else our own
        own = transformation_zone(self.params, T1, sigma, self.dT1, self.dsigma, xi_s, xi)
        self.computed_transformation_zone = own
        tz = ez_given if (ez_given is not None and self.use_estimator_zone) else own
        self.transformation_zone = tz

        # 3. strain-rate sign (Schmitt trigger) and the hold after a commutation
        commutation = False
        if self._prev_strain is not None:
            b = lowpass_alpha(self.strain_rate_cutoff_hz, dt)
            self.strain_rate += b * ((strain - self._prev_strain) / dt - self.strain_rate)
            db = self.strain_rate_deadband
            sign = self.strain_rate_sign
            if self.strain_rate > db:
                new_sign = 1
            elif self.strain_rate < -db:
                new_sign = -1
            else:
                new_sign = sign
            commutation = sign != 0 and new_sign == -sign
            self.strain_rate_sign = new_sign
        self._prev_strain = strain
        if reference_changed:
            self._hold_until = None
        elif (commutation and self._hold_until is None and self.hold_s > 0.0
              and self.zone != ControlZone.UNKNOWN):
            self._hold_until = self.time + self.hold_s
        if self._hold_until is not None and self.time >= self._hold_until - _TIME_EPS:
            self._hold_until = None

        # 4. candidate zone from the rules, then the hold
        prev = self.zone
        candidate = self._candidate(prev, tz, xi, error, bool(reference_changed))
        if self._hold_until is not None:
            self.held = True
            zone = prev
        else:
            self.held = False
            zone = candidate
        # memories for the h entry and exit
        restart = zone != prev or reference_changed
        if zone == ControlZone.A:
            self._a_error_was_negative = (self._a_error_was_negative and not restart) or error < 0
        else:
            self._a_error_was_negative = False
        stay = _COOL_STAY_FREE if self.hold_after_free_cooling else _COOL_STAY
        if zone in stay:
            cont = prev in stay and not reference_changed
            self._cool_error_was_positive = (self._cool_error_was_positive and cont) or error > 0
        else:
            self._cool_error_was_positive = False
        cooling = tz in (_EZ_B, _EZ_C)
        if zone == ControlZone.H:
            self._h_armed = (self._h_armed and prev == ControlZone.H) or not cooling
        else:
            self._h_armed = False
        self.zone = zone
        return zone

    def _candidate(self, prev: ControlZone, tz: EstimatorZone, xi: float, e: float,
                   reference_changed: bool) -> ControlZone:
        cooling = tz in (_EZ_B, _EZ_C)
        if not reference_changed:
            band = self.error_deadband
            lost = 0.0 < self.leave_hold_beyond < -e
            if prev == ControlZone.H and not (cooling and self._h_armed and abs(e) > band
                                              or lost):
                return ControlZone.H
            if (prev == ControlZone.A and e >= 0.0 and self._a_error_was_negative
                    and not cooling):
                return ControlZone.H
            if (self.hold_after_cooling and prev in (ControlZone.B, ControlZone.C)
                    and e <= 0.0 and self._cool_error_was_positive):
                return ControlZone.H
            if (self.hold_after_free_heating and prev == ControlZone.D
                    and 0.0 <= e <= band and not cooling):
                return ControlZone.H
            if (self.hold_after_free_cooling and prev == ControlZone.E and e <= 0.0
                    and self._cool_error_was_positive):
                return ControlZone.H
        tol = self.xi_tolerance
        band = self.error_deadband
        if xi <= tol and e < -band:
            return ControlZone.F
        if xi >= 1.0 - tol and e > band:
            return ControlZone.G
        if tz == _EZ_A:
            return ControlZone.A
        if self.heat_when_too_long and tz in (_EZ_B, _EZ_C) and e < -band:
            return ControlZone.D
        if tz == _EZ_B:
            return ControlZone.B
        if tz == _EZ_C:
            return ControlZone.C
        if e < -band:
            return ControlZone.D
        if e > band:
            return ControlZone.E
        if prev == ControlZone.D and self.hold_after_free_heating and e < 0.0:
            return ControlZone.D
        if prev == ControlZone.UNKNOWN or prev == ControlZone.D:
            return ControlZone.E
        return prev
