"""The variable PID (MODEL.md section 9): per-zone gains and options, the controller. (Part
of the ``sma_controller.control.pid`` package.)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from sma_plant.model import resistance

from sma_controller.control.zones import ControlZone, lowpass_alpha, strain_error

from sma_controller.control.pid.common import (
    Estimate,
    PidStatus,
    _PidCore,
    _ZONES,
    _clamp,
    _finite,
    _gain,
    _handover,
    _is_number,
    _positive,
)


def _bias_corrected(lp: float | None, error: float, measured: float, cutoff_hz: float,
                    dt: float) -> tuple[float, float]:
    """One tick of an estimated strain error corrected by the measured one: (the new
    low-pass state, ``error`` + LP(``measured`` - ``error``)), the first-order low-pass
    (:func:`sma_plant.model.lowpass_alpha` at ``cutoff_hz`` [Hz], step ``dt`` [s])
    starting at the first difference (``lp`` None). The measured guard and clamp
    (``measured_cutoff_hz``) and the measured trim (``hold_trim_cutoff_hz``) read it."""
    d = measured - error
    lp = d if lp is None else lp + lowpass_alpha(cutoff_hz, dt) * (d - lp)
    return lp, error + lp

# --------------------------------------------------------------------------------------
# Variable PID (thesis 9.1)


@dataclass(frozen=True)
class VariablePidGains:
    """Gains and limits of the variable PID (thesis 9.1, MODEL.md 9); all validated.

    PID gains are on the strain error [V per unit strain, V/s, V s] and <= 0.

    Zone a (austenite heating): Kp ``a_kp``; Ki from ``a_ki_low_h`` at h <= ``h_low`` to
    ``a_ki_high_h`` at h >= ``h_high``, linear in between (thesis: -190 at low, -200 at
    high convection); both multiplied by a T2 factor going linearly from
    ``t2_factor_cold`` at T2 <= ``t2_cold`` to ``t2_factor_hot`` at T2 >= ``t2_hot``
    (thesis: 3 at 20 degC, 1 at 90 degC).
    Zones b, c: ``bc_*``; 0 V until e < 0 during the stay in b/c, then the PID.
    Zone d: P only, ``d_kp`` = -10000 (full voltage for any error beyond 1e-4).
    Zone e: ``e_*`` (thesis: as the reference PID).
    Zone f: small gains ``f_kp``, ``f_ki`` (thesis: "smaller PID gains"); 0 V at T1 >= T_MAX.
    Zone g: 0 V until the strain exceeds ``eps_max``, then P on the excess,
    V = clamp(``g_kp`` (eps_max - eps)), to stop the elongation.
    Zone h: temperature hold (see :class:`VariablePid`): ``hold_kt`` [W/K] proportional
    gain on T1 (the thesis's K_T = 0.5 reused), ``hold_margin`` [degC] above the
    temperature where cooling would start a martensite transformation,
    ``hold_cooling_margin`` [degC] above the entry temperature when H is entered inside
    the b band (after cooling), ``hold_ke`` [degC per unit strain] shift of the target
    per unit of strain error beyond ``hold_deadband`` [fraction] (defaults 10000 and
    1.5e-4, the "limits" tuning of issue 15; P6: 2000 and 3e-4, :meth:`p6`). The error is
    the estimate's (std 8e-6) by default, so the dead zone need not cover the measurement
    noise; on a wire whose transformation temperatures are 2 degC below the model's the
    estimated T1 is ~2 degC high and drifts, the held wire creeps into the martensite band
    and elongates, and the P6 values let it creep 5e-4 before acting, where the zone
    selector's deadband throws the hold out to b (a step settled 27 s late in
    control-bench, 200 MPa, h = 20); the "limits" values stop it at ~2e-4.
    ``hold_kc`` [degC per unit strain], ``hold_kc_deadband`` [fraction], ``hold_kc_max``
    [degC], ``hold_kc_delay`` [s] (issue 15, defaults 30000, 5e-5, 10 and 2; ``hold_kc`` 0
    in :meth:`p6` and :meth:`thesis`): creep action of the hold, the target raised by
    ``hold_kc`` * max(0, c_max - ``hold_kc_deadband``), at most ``hold_kc_max``, where
    c_max is the largest elongation of the wire (the estimate's) since ``hold_kc_delay``
    after the start of the hold (a ratchet: the shift never falls within a hold, and
    starts from 0 at every hold). On a wire whose transformation temperatures are below
    the model's (or whose slopes differ) the estimated T1 is biased high by 2-3.5 degC
    and the bias grows while the wire is held, so a hold at the estimated entry
    temperature lets the true wire creep into the martensite band; the proportional
    term acts only beyond ``hold_deadband`` and, until then, the creep (measured
    2.2-4e-4 over 15-20 s, control-bench tuning seeds 101-110, 200 MPa, h = 20) lets the
    zone selector's measured error leave h on a noise excursion, after which zone b's
    weak PID lets the wire elongate 1.3-1.4e-3 past r. The creep action raises the target
    as far as the creep goes, so the creep stops within ~1e-4. It acts on the creep, not
    on e, and not before ``hold_kc_delay``: a move that stopped 1e-4 past r (its thermal
    lag), and the estimate catching up with it (up to 1.5e-4 within 1.5 s after the stop
    on a wire with 10 % steeper slopes), are left to the proportional term and its dead
    zone, since heating the wire back to its austenite start to correct them would cost
    more than the error is worth. Tried first (tuning seeds): an integral on e raised the
    energy of the perturbed wires from 1.02-1.04 to 1.05-1.21 times the ideal's, an
    integral on the creep up to 1.22 (it winds up once the creep has stopped, the
    hysteresis keeping the elongation). On the nominal wire the estimated strain stays
    within 2e-5 in the hold: the creep action does not act. With the too-short integral
    below, the creep is counted from no farther than ``hold_short_deadband`` on the
    too-short side (an elongation back to r is that integral's correction, not creep).
    ``hold_short_deadband`` [fraction] and ``hold_ki_short`` [degC per unit strain and s]
    (issue 15, defaults 1.5e-4 and 0: the too-short side mirrors the too-long side; 3e-4
    and 0 in :meth:`p6` and :meth:`thesis`; 5e-5 and 5000 in the "recovery" tuning of
    ``sma_controller.experiments.protocols_control``, not the default: on the control
    benchmark it fixed the steps below but not the benchmark as a whole, README): the
    too-short side (e > 0) of the hold. Its dead zone can be narrower than the
    too-long side's (``hold_deadband``), and an integral (``hold_ki_short`` > 0) lowers
    the target at ``hold_ki_short`` * (e - ``hold_short_deadband``) per second (at most
    ``hold_kc_max``; from 0 at every hold), so the wire is cooled until it has elongated
    to within the dead zone. Cooling costs no energy, unlike the heating of the too-long
    side. With the integral and the measured guard (:class:`VariablePidOptions`) this
    side reads the smaller of the estimated and the
    (filtered) measured error, so both must say the wire is short. Why: on a wire whose
    transformation temperatures differ from the model's the estimate leads a fast
    elongation by ~2e-4, the approach at 0 V ends on it and the wire stops 1.2-1.4e-4
    short of r; inside a 1.5e-4 dead zone it stayed there for the rest of the step, never
    within the 1e-4 reach tolerance (control-bench, 200 MPa, warm2 h = 20 seed 2 and
    rho+5_epsL-5 h = 35 seed 2). A proportional action alone leaves an offset (the
    estimated T1 is biased by 2-3 degC there, and the hysteresis needs the wire colder
    than where it stopped).
    ``hold_ki_trim`` k_T [degC per unit strain and s], ``hold_trim_deadband`` d_T and
    ``hold_trim_reach`` d_R [fraction], ``hold_trim_max`` and ``hold_trim_max_cool``
    [degC], ``hold_trim_cutoff_hz`` f_T [Hz] (issue 15, defaults 3000, 3e-4, 6e-5, 15,
    3 and 0.5; ``hold_ki_trim`` 0 (off) in :meth:`limits`, :meth:`p6` and :meth:`thesis`):
    the **measured trim**
    of the hold, a slow integral action on the measured strain error that makes the true
    strain converge to r whatever the bias of the estimate. The hold works in estimated
    temperatures and strains; on a wire whose parameters differ from the model's the
    estimated T1 can be biased by 3-14 degC, and a proportional action on the strain
    error then leaves a steady error (the target it asks for is the estimated, not the
    true, temperature the wire needs) or, inside its dead zone, a stop 1-2e-4 short of r.
    The trim reads the bias-corrected error e_T = e + LP(e_m - e): the estimated error
    plus the first-order low-pass at f_T (:func:`sma_plant.model.lowpass_alpha`) of the
    difference between the measured and the estimated error, i.e.
    the measured error with the estimate carrying the fast part of the motion (the noise
    of MODEL.md 7, std 8.8e-5 at 10 Hz, is cut to ~1.9e-5 at 0.5 Hz; the bias is
    followed with a time constant of 0.32 s). In the hold proper the target falls by
    I_T, dI_T/dt = k_T dz(e_T), dz with a dead zone of half-width d_R on the too-short
    side (e_T > 0: cooling costs nothing) and, on the too-long side, d_R until the move
    has *reached* r (since the controller left its last hold for another zone, a new
    move, e_T has come to within d_R of r or past it, and so has the measured guard's
    filtered error within d_R + ``measured_guard``) and d_T after that: the trim
    completes a contraction that stopped short of the 1e-4 reach tolerance but does not
    pay to correct the small stops past r of a move that reached it (the thermal lag of
    the return; reheating to the austenite start costs more than the error is worth),
    only errors approaching the 1e-3 settling band. An approach at 0 V of zone h (and
    the carried return of ``return_across_zones``) goes on while e_T > d_R: on warm2 and
    rho+5_epsL-5 the estimate leads a fast elongation by ~2e-4 and the approach ended
    on it 1.1-1.4e-4 short of r. The creep action (``hold_kc``) counts the elongation
    from no farther than d_R on the too-short side (the elongation to r is the trim's).
    Anti-windup: the target rises by at most ``hold_trim_max`` and falls by at most
    ``hold_trim_max_cool`` (the hold after a move sits less than a degree above the
    temperature where the wire elongates; a wire that has not elongated after a 3 degC
    fall is one whose estimated T1 drifts with the target: the trim integrated 9.5 degC
    of such a fall on rho+5_epsL-5, h = 5, tuning seed 11, without elongating it, and the
    next steps cost 1.2-1.8x the ideal's energy), and I_T does not move further in a
    direction the hold cannot follow (target raise at the ceiling or at T_MAX - band,
    target fall at 0 V). I_T starts from 0 at every hold. Needs the measured error
    (``VariablePid.update(..., measured_error=...)``); without it e_T = e.
    Integral term clamp ``integral_min`` .. ``integral_max`` [V] (module docstring).
    ``t_max`` [degC]: the estimated T1 must not exceed it; in every zone the voltage
    ceiling falls linearly from V_SAT at ``t_max - t_max_band`` to 0 at ``t_max``.
    Default 110 degC: above the end of the austenite transformation at the top of the
    nominal 200-300 MPa range (A_F + sigma/C_A = 83.6 degC at 200 MPa, 97.1 at 300 MPa,
    with the 5 degC band starting at 105 degC), so full contraction stays reachable, and
    well below the temperatures that age NiTi (shape setting at 400-500 degC, thesis 4.1)
    or degrade silicone rubber (~200 degC continuous).
    ``eps_max`` [fraction] default 0.06: above the fully martensitic strain at the nominal
    200 MPa (5.55 %, MODEL.md 6), so it never acts in the nominal 1-3 % range, and at
    about the 6 % strain where NiTi wires start to accumulate plastic strain.

    **Defaults: the issue-15 tuning "trim_contract_hold"** (since session 10; the one before
    is :meth:`limits`, issue 5's :meth:`p6`), which keeps the P6 tuning's departures from
    thesis 9.1 / MODEL.md 9 (measurements in ``sma_controller.experiments.protocols_control``,
    "Tuning"); :meth:`thesis` gives the thesis values. Two of them:

    * ``a_kp`` -5000 (thesis -1000): zone a saturated until 1e-4..2e-4 from its target
      ("arrive quickly at the reference"). With -1000 the output falls below ~0.7 V,
      where the wire stops heating, ~4e-4 short of the target and the contraction creeps
      in on the integral: in P6 without the contraction overshoot the slowest transition
      takes 2.1 (square) / 2.8 (random) times the bang-bang time, against 1.00 with
      -5000. With the default ``VariablePidOptions.contraction_overshoot`` zone a is
      saturated up to the entry into h with either gain (P6 is then the same with both);
    * ``hold_margin`` 0.5 degC (2 before the tuning, after the thesis's "M_S - 2"): the hold
      entered from a sits at T_cool + hold_margin; the estimated T1 is within 0.05 degC
      of the truth, and each degC costs ~0.03 W at h = 35: in P6 without the contraction
      overshoot 2 degC costs 7.4 J (2.3 %) on the square and 5.9 J on the random steps.
      With the default contraction overshoot the hold after a contraction is below
      T_cool (on the martensite branch, ``hold_cooling_margin``), where it does not act.
    """

    a_kp: float = -5000.0
    a_ki_high_h: float = -200.0
    a_ki_low_h: float = -190.0
    a_kd: float = 0.0
    h_low: float = 5.0
    h_high: float = 35.0
    t2_cold: float = 20.0
    t2_hot: float = 90.0
    t2_factor_cold: float = 3.0
    t2_factor_hot: float = 1.0
    bc_kp: float = -300.0
    bc_ki: float = -20.0
    bc_kd: float = 0.0
    d_kp: float = -10000.0
    e_kp: float = -200.0
    e_ki: float = -20.0
    e_kd: float = 0.0
    f_kp: float = -100.0
    f_ki: float = -10.0
    g_kp: float = -1000.0
    eps_max: float = 0.06
    hold_kt: float = 0.5
    hold_margin: float = 0.5
    hold_cooling_margin: float = 0.5
    hold_ke: float = 10000.0
    hold_deadband: float = 1.5e-4
    hold_short_deadband: float = 1.5e-4
    hold_ki_short: float = 0.0
    hold_kc: float = 30000.0
    hold_kc_deadband: float = 5e-5
    hold_kc_max: float = 10.0
    hold_kc_delay: float = 2.0
    hold_ki_trim: float = 3000.0
    hold_trim_deadband: float = 3e-4
    hold_trim_reach: float = 6e-5
    hold_trim_max: float = 15.0
    hold_trim_max_cool: float = 3.0
    hold_trim_cutoff_hz: float = 0.5
    integral_min: float = 0.0
    integral_max: float = 1.0
    t_max: float = 110.0
    t_max_band: float = 5.0

    def __post_init__(self) -> None:
        self.validate()

    _GAINS = ("a_kp", "a_ki_high_h", "a_ki_low_h", "a_kd", "bc_kp", "bc_ki", "bc_kd",
              "d_kp", "e_kp", "e_ki", "e_kd", "f_kp", "f_ki", "g_kp")

    def validate(self) -> None:
        """Raise ValueError naming the first bad field."""
        for f in fields(self):
            _finite(f.name, getattr(self, f.name))
        for name in self._GAINS:
            _gain(name, getattr(self, name))
        if not self.h_low < self.h_high:
            raise ValueError(f"h_low: must be < h_high, got {self.h_low} >= {self.h_high}")
        if not self.t2_cold < self.t2_hot:
            raise ValueError(f"t2_cold: must be < t2_hot, got {self.t2_cold} >= {self.t2_hot}")
        for name in ("t2_factor_cold", "t2_factor_hot"):
            _positive(name, getattr(self, name))
        for name in ("hold_kt", "hold_margin", "hold_cooling_margin", "hold_ke",
                     "hold_deadband", "hold_short_deadband", "hold_ki_short", "hold_kc",
                     "hold_kc_deadband", "hold_kc_max", "hold_kc_delay", "hold_ki_trim",
                     "hold_trim_deadband", "hold_trim_reach", "hold_trim_max", "hold_trim_max_cool",
                     "t_max_band"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not self.hold_trim_cutoff_hz > 0.0:
            raise ValueError(f"hold_trim_cutoff_hz: must be > 0 [Hz], got "
                             f"{self.hold_trim_cutoff_hz}")
        if not self.hold_trim_reach <= self.hold_trim_deadband:
            raise ValueError(f"hold_trim_reach: must be <= hold_trim_deadband, got "
                             f"{self.hold_trim_reach} > {self.hold_trim_deadband}")
        if not 0.0 < self.eps_max < 0.2:
            raise ValueError(f"eps_max: a strain fraction in (0, 0.2) (0.06 = 6 %), "
                             f"got {self.eps_max}")
        if self.integral_min > self.integral_max:
            raise ValueError(f"integral_min: must be <= integral_max, got "
                             f"{self.integral_min} > {self.integral_max}")
        if not self.t_max > self.t_max_band:
            raise ValueError(f"t_max: must be > t_max_band, got {self.t_max}")

    #: the fields whose defaults are the P6 tuning, at their thesis 9.1 values (class
    #: docstring)
    _THESIS = (("a_kp", -1000.0), ("hold_margin", 2.0))

    #: the fields whose defaults are the "trim_contract_hold" tuning of issue 15 (the
    #: defaults since session 10), at their values in the "limits" tuning (the defaults
    #: before)
    _LIMITS = (("hold_ki_trim", 0.0),)

    #: the fields whose defaults are the "limits" tuning of issue 15, at their P6 values
    _P6 = (("hold_ke", 2000.0), ("hold_deadband", 3e-4), ("hold_short_deadband", 3e-4),
           ("hold_ki_short", 0.0), ("hold_kc", 0.0))

    @classmethod
    def limits(cls) -> VariablePidGains:
        """The "limits" tuning of issue 15 (the defaults before session 10): the
        defaults without the measured trim (``hold_ki_trim`` 0)."""
        return cls().replace(**dict(cls._LIMITS))

    @classmethod
    def p6(cls) -> VariablePidGains:
        """The P6 tuning of issue 5 (the defaults before issue 15): the "limits" tuning
        (:meth:`limits`) with ``hold_ke`` 2000, ``hold_deadband`` and
        ``hold_short_deadband`` 3e-4, no creep action (``hold_kc`` 0)."""
        return cls.limits().replace(**dict(cls._P6))

    @classmethod
    def thesis(cls, **changes: float) -> VariablePidGains:
        """The gains of thesis 9.1 as implemented here before the P6 tuning: the P6 tuning
        (:meth:`p6`) with ``a_kp`` -1000 and ``hold_margin`` 2 degC; ``changes`` as in
        :meth:`replace`."""
        return cls.p6().replace(**{**dict(cls._THESIS), **changes})

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in asdict(self).items()}

    def replace(self, **changes: float) -> VariablePidGains:
        """A validated copy with ``changes``; unknown names raise ValueError."""
        unknown = sorted(set(changes) - set(self.field_names()))
        if unknown:
            raise ValueError(f"unknown gain(s): {', '.join(unknown)}")
        return replace(self, **changes)


ERROR_SOURCES = ("measured", "estimate")


@dataclass(frozen=True)
class VariablePidOptions:
    """Extensions of the variable PID beyond thesis 9.1, found while tuning protocol P6
    (``sma_controller.experiments.protocols_control``, "Tuning", has the measurements). The defaults
    are the "limits" tuning of issue 15: ``error_source`` "estimate", ``approach`` on,
    ``approach_tolerance`` 2e-5, ``contraction_overshoot`` 6e-4, ``return_across_zones``,
    ``measured_guard`` 1.5e-4, ``measured_clamp`` 4e-4; :meth:`p6` is the P6 tuning of
    issue 5 (``contraction_overshoot`` 8e-4, the issue-15 options off). :meth:`thesis`
    switches them all off: the
    controller is then exactly the one documented in :class:`VariablePid` (thesis 9.1).
    One at a time, in P6 (square h = 35 / random h = 20, seed 1; defaults 324.0 / 328.1 J):
    ``error_source`` "measured" leaves 3 of the 10 square steps short of r by more than
    1e-4 (the stops are as noisy as the measurement); ``approach`` off costs 6.8 / 7.2 J
    and leaves one step per case short; ``contraction_overshoot`` 0 costs 6.8 / 7.1 J
    (2.1 %), 1e-3 saves ~1 J more but overshoots out of the 1e-3 settling band.

    ``error_source``: ``"measured"`` (thesis 6.2: e = r - y, the measured strain) or
    ``"estimate"`` (e = r - estimate.strain, the estimator's strain). In P6 the estimated
    strain has an error std of 8e-6 against 8.8e-5 for the measurement (MODEL.md 7): the
    high zone-a gain and the exact stops of the approach below need it. Only the variable
    PID uses it; the zone selector keeps the measured error (``sma_controller.experiments.loop``).

    ``approach``: complete in zone h the move that led there. The zone selector enters h
    on the first sample at which the *measured* error reaches 0, which its noise makes
    up to ~2e-4 early. With ``approach`` on, entering h from a heating zone with
    e < ``contraction_overshoot`` - ``approach_tolerance`` keeps the ceiling voltage on
    until e >= ``contraction_overshoot`` - ``approach_tolerance``; entering from b or c
    (``ZoneSelector(hold_after_cooling=True)``) with e > ``approach_tolerance`` keeps 0 V
    until e <= ``approach_tolerance``. Then the hold proper starts (class docstring).
    ``approach_tolerance`` [strain fraction], default 2e-5 (2.5 std of the estimated
    strain).

    ``contraction_overshoot`` delta [strain fraction] (thesis 9.1, zone a: "arrive quickly
    at the reference possibly with a little overshoot, this overshoot creates a small
    excess of austenite ... it will be possible to reach the reference strain without
    maintaining the wire in the transformation zone and saving up some energy"): with
    ``approach`` on, zone a's PID acts on e - delta (it aims at r - delta) and a
    contraction goes on to r - delta; then 0 V until the wire, cooling on the
    stress-induced martensite branch (zone b), has elongated back to r, where it is held
    at the temperature reached, below the martensite start. 0 disables it. Aiming zone a
    beyond r also makes sure that the measured error crosses 0, which is what lets the
    zone selector enter h: zone a's P action alone stalls short of its target (below
    ~0.7 V the wire stops heating), by less than 1e-4 with ``a_kp`` = -5000, so without
    measurement noise and with delta = 0 the wire could stay in a, held at ~81 degC.
    With delta above the zone selector's ``error_deadband`` the selector leaves h for b
    during the return; its ``hold_after_cooling`` then brings it back to h at r (without
    it, zone b's PID stops the elongation late). Default 6e-4 (issue 15; 8e-4 in :meth:`p6`):
    the stop of a fast contraction comes up to ~3e-4 after its target on a wire whose
    transformation temperatures differ from the model's (the measured guard, the noise
    of the measurement at the stop and one tick of 8e-5 at h = 5), so 8e-4 overshot the
    1e-3 target there (tuning seeds 101-103, 2 degC warmer, 200 MPa, h = 5: 1.03, 1.02,
    1.13e-3, the last one settled 8.3 s after twice its bang-bang time); 6e-4: at most
    0.91e-3, every step settled in time.

    ``return_across_zones`` (issue 15; off in :meth:`p6` and :meth:`thesis`): with
    ``approach``, the elongation that finishes a move (the return after the contraction
    overshoot, or the rest of a cooling) goes on at 0 V and stops at r even when the zone
    selector has meanwhile left h for b or c (it does when the b transformation starts
    with |e| above its deadband, and its 0.1 s hold after the strain-rate reversal
    delays the way back to h): the wire is then held at the temperature where r was
    reached, as in h, until the selector is back in h (which keeps that entry
    temperature). Without it zone b's PID acts in between, too weakly to stop the
    elongation, which runs 80 ms (2.6e-4 strain at h = 35) past r before h takes over;
    the hold then sits that far off r, inside ``hold_deadband``, and a noise excursion of
    the measured error beyond the selector's deadband throws it out to b (measured:
    control-bench, 200 MPa, h = 35, square, seed 1: a contraction settled 12.7 s after
    twice its bang-bang time).

    ``measured_guard`` g [strain fraction] (issue 15, default 1.5e-4, 1.7 standard
    deviations of the measurement noise; 0 in :meth:`p6` and :meth:`thesis`): the
    approach phases also end on the measured error e_m = r - y: the one at the ceiling
    when e_m - g reaches its target, the one at 0 V when e_m + g does, whichever of the
    estimate and the measurement says so first. On the nominal wire the estimate decides
    (the measurement's noise ends an approach early by a few 1e-5 at most now and then:
    harmless, the hold corrects it); on a wire whose transformation temperatures differ
    from the model's the estimated strain lags the contraction by up to 1e-3 (measured:
    transformation temperatures 2 degC warmer, 200 MPa, h = 5: overshoot 1.3e-3 and 2.5e-3
    without the guard), and the measurement stops it in time. Needs the measured error
    (``VariablePid.update(..., measured_error=...)``; ``SwitchedController`` passes it).
    ``measured_cutoff_hz`` f_m [Hz] (issue 15, default 2; ``inf``: the raw
    measured error): the guard and the clamp below read e + LP(e_m - e), the estimated
    error plus the
    first-order low-pass (:func:`sma_plant.model.lowpass_alpha`) of the
    difference between the measured and the estimated error. The difference is the
    estimate's bias plus the measurement noise; the estimate carries the move itself,
    so the filter adds no lag on the ramp of a transition, only on the bias (80 ms),
    and cuts the noise std from 8.8e-5 to about 4e-5. On the raw measurement a noise
    excursion of 3.4 standard deviations ended an elongation 1.7e-4 short of r, where
    the hold's dead zone kept it (control-bench, nominal wire, tuning seed 102, 150 MPa,
    h = 20, and one step of the report seeds).

    ``measured_clamp`` G [strain fraction] (issue 15, default 4e-4, 4.5 standard deviations
    of the raw measurement noise, 10 of the filtered one; 0 in :meth:`p6` and
    :meth:`thesis`): with
    ``error_source`` "estimate", the error the controller acts on is clamped to within G
    of the measured error e_m, e <- min(max(e, e_m - G), e_m + G), in every zone. On the
    nominal wire the estimated and measured errors differ by the measurement noise
    (8.8e-5 std), so the clamp almost never acts; on a wire whose transformation
    temperatures differ from the model's, the estimated strain can lag a fast
    contraction by several 1e-3 (measured: 2 degC warmer, 200 MPa, h = 5, random seed
    101: 3e-3 while the measurement had already crossed r). The measured guard then
    ends the approach in time, but the hold read the lagging estimate as "still too
    long" and heated on: overshoot 2.0e-3, settled 27 s after twice the bang-bang time.
    With the clamp the hold sees the wire too short by at least e_m - G and lets it
    cool back. Needs the measured error, as ``measured_guard``.

    ``return_after_free_heating`` (issue 15, default on; off in :meth:`limits`,
    :meth:`p6` and :meth:`thesis`; on in the "trim" tunings of
    ``sma_controller.experiments.protocols_control``): with ``approach``, a hold entered
    from d (the zone selector's ``hold_after_free_heating``: d went on at full voltage to
    the measured reference) starts with the return at 0 V (or the hold, when the wire is
    not past r) instead of the contraction overshoot's phase at the ceiling. d heats at
    V_SAT because the estimate sees no transformation (on a wire whose temperatures
    differ from the model's); the contraction then runs at its full rate, and going on at
    the ceiling to r - ``contraction_overshoot`` by the guard's filtered measured error
    (80 ms behind it) overshot by 1.7e-3 (control-bench, rho+5_epsL-5, 200 MPa, h = 5,
    random seed 3, the last step).

    ``heat_pending_contraction`` (issue 15, default on; off in :meth:`limits`, :meth:`p6`
    and :meth:`thesis`; on in the "trim_contract" and "trim_contract_hold" tunings of
    ``sma_controller.experiments.protocols_control``): a
    contraction that has not
    reached r is heated at the ceiling in the zones whose law cannot contract the wire.
    A *pending contraction*: a move (since the controller left its hold, or since a step
    of r larger than ``VariablePidGains.hold_trim_reach`` d_R, :meth:`VariablePid.update`'s
    ``reference``) whose bias-corrected error e_T (VariablePidGains, the measured trim's)
    was negative at its start, that has not reached r (the trim's "reached"), with the
    estimated error e and e_T both below -d_R. Then b and c (cooling zones) and e (free
    cooling) give the ceiling on the ticks whose raw measured error e_m also says the
    wire is too long (e_m < 0; their own laws on the other ticks and once the move is no
    longer pending: the zone selector then gives a, and a and h end the contraction as
    they end any), and a hold (zone h in its hold proper) starts the approach's heat
    phase (to r - ``contraction_overshoot``, then the return at 0 V) with its ceiling on
    the ticks where e_m < ``contraction_overshoot`` (0 V on the others). The raw
    measurement, because the filtered errors lag a fast contraction: where the wire sits
    at its austenite start (2.7 % strain) it contracts at 1.4e-2 /s, and ended on the
    filtered errors the heat phase overshot by 1.3-1.5e-3 and the ceiling in e by
    1.2e-3 (tuning seed 13, warm2 and rho+5_epsL-5). Ending the ceiling in h where the
    move is no longer pending (at r, not r - ``contraction_overshoot``) left the wire
    1.2e-4 short of r where the estimate leads (cold2), and the hold after it, on the
    cooling side of the hysteresis, let the wire elongate back (tuning seed 12). Why
    the option: a contraction inside the zone
    selector's 5e-4 deadband from a hold (which sits on the cooling side of the
    hysteresis) stays in b or h, whose laws heat it through the hysteresis by their
    integrals only: a 1.6e-4 step took 55x its 0.31 s bang-bang time with the measured
    trim and never reached r without it (control-bench, warm2, h = 35, tuning seed 12,
    the last step); and a contraction in d that the estimator sees as free heating
    becomes e at -5e-4, whose weak PID left the wire 4e-4 too long for 17-34 s (cold2,
    warm2, rho+5_epsL-5, h = 5; the zone selector's ``hold_after_free_heating`` kept d
    on instead, which also held an elongation that had run 4e-4 past r in d at V_SAT for
    6 s). Needs the measured error; without it e_T = e.

    ``trim_window_guard`` (issue 15, session 11; default off, the "trim_window" tuning of
    ``sma_controller.experiments.protocols_control``): the measured trim
    (``VariablePidGains.hold_ki_trim``) does not cool the *estimate* into its own
    martensite window. Its integral stops lowering the hold target once the target is at
    or below the estimate's martensite start T_cool(sigma_est) (:meth:`VariablePid.t_cool`,
    the estimated load), and an approach at 0 V (and the carried return) no longer goes on
    by the bias-corrected error e_T once the estimated T1 is below T_cool(sigma_est) (the
    estimated and the guard's errors still end it, as without the trim). Why (control-bench,
    rho+5_epsL-5, 200 MPa, h = 5, tuning seeds 11-20, traced): the first full-power
    contraction leaves the estimate's h at 12.2-13.0 W/(m^2 K) (true 5: it absorbs the 5 %
    smaller Joule heat) and the hold, which holds the estimated T1 at its entry, then heats
    the true wire 71 -> 77 degC in 30 s to its austenite start, where it contracts
    1.5-2.4e-4 past r. While the estimate holds still inside its window its zone is none, in
    which its fractions carry no process noise, so that strain innovation can only go into
    the thermal states: without the trim (the "limits" tuning, seed 16) h falls 12.2 -> 4.9 in
    36 s and the true wire cools back to 70.7 degC held at r. The trim instead cools the
    target by its full 3 degC within 14 s and the approach at 0 V after a noise exit to b
    went on by e_T for 16-18 s more: the estimate cools inside its window, i.e. in its zone
    b, where the update explains the contraction by its xi (0.266 -> 0.261) rather than h
    (12.86 -> 11.85), and it ends 12-14 degC below its own martensite start untransformed
    (T_cool 68.2 degC at its sigma 178.5 MPa, estimated T1 54-56). From there a free
    cooling saturates its xi (1.0 against 0.37 true in 15 s; h runs away 10 -> 34, T1 48 ->
    37 degC; seed 20: 1.47x the ideal on that step) or a full-power contraction makes the
    update throw its T1 across its austenite window (54 -> 93 degC in 2 s; seed 18: later
    an estimated T1 of 290 degC, the wire never settled). With the guard: seeds 11, 18, 20
    at 1.066, 1.079, 1.037x the ideal per period (1.209, 1.217, 1.179 without), no runaway;
    on the square references up to 0.08 more (the hold stays hotter; README). Needs the
    measured trim; no effect without it.
    """

    error_source: str = "estimate"
    approach: bool = True
    approach_tolerance: float = 2e-5
    contraction_overshoot: float = 6e-4
    return_across_zones: bool = True
    measured_guard: float = 1.5e-4
    measured_clamp: float = 4e-4
    measured_cutoff_hz: float = 2.0
    return_after_free_heating: bool = True
    heat_pending_contraction: bool = True
    trim_window_guard: bool = False

    #: the fields whose defaults are the "trim_contract_hold" tuning of issue 15 (the
    #: defaults since session 10), at their values in the "limits" tuning (the defaults
    #: before)
    _LIMITS = (("return_after_free_heating", False), ("heat_pending_contraction", False))

    def __post_init__(self) -> None:
        if not isinstance(self.return_across_zones, bool):
            raise ValueError(f"return_across_zones: must be a bool, got "
                             f"{self.return_across_zones!r}")
        if self.error_source not in ERROR_SOURCES:
            raise ValueError(f"error_source: one of {', '.join(ERROR_SOURCES)}, "
                             f"got {self.error_source!r}")
        if not isinstance(self.approach, bool):
            raise ValueError(f"approach: must be a bool, got {self.approach!r}")
        for name in ("return_after_free_heating", "heat_pending_contraction",
                     "trim_window_guard"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: must be a bool, got {getattr(self, name)!r}")
        for name in ("approach_tolerance", "contraction_overshoot", "measured_guard",
                     "measured_clamp"):
            v = _finite(name, getattr(self, name))
            if not 0.0 <= v < 0.01:
                raise ValueError(f"{name}: a strain fraction in [0, 0.01), got {v}")
        fc = self.measured_cutoff_hz
        if not (_is_number(fc) or fc == math.inf) or not fc > 0.0:
            raise ValueError(f"measured_cutoff_hz: must be > 0 [Hz] (inf: no "
                             f"filter), got {fc!r}")

    @classmethod
    def thesis(cls) -> VariablePidOptions:
        """Every extension off: the controller of thesis 9.1 (measured error, no
        approach, no contraction overshoot)."""
        return cls(error_source="measured", approach=False, contraction_overshoot=0.0,
                   return_across_zones=False, measured_guard=0.0, measured_clamp=0.0,
                   return_after_free_heating=False, heat_pending_contraction=False)

    @classmethod
    def limits(cls) -> VariablePidOptions:
        """The "limits" tuning of issue 15 (the defaults before session 10): no
        ``return_after_free_heating``, no ``heat_pending_contraction``."""
        return cls(**dict(cls._LIMITS))

    @classmethod
    def p6(cls) -> VariablePidOptions:
        """The P6 tuning of issue 5 (the defaults before issue 15): the "limits" tuning
        (:meth:`limits`) without ``return_across_zones``, ``measured_guard`` and
        ``measured_clamp``, ``contraction_overshoot`` 8e-4."""
        return cls(contraction_overshoot=8e-4, return_across_zones=False, measured_guard=0.0,
                   measured_clamp=0.0, **dict(cls._LIMITS))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class VariablePid:
    """Zone-scheduled PID of thesis 9.1 (MODEL.md 9); output always in [0, V_SAT].

    ``update(zone, error, estimate)`` applies the law of the control zone (a ControlZone
    code, from :class:`sma_controller.control.zones.ZoneSelector`):

    * A: PID with Kp, Ki modulated by h and T2 (:meth:`zone_gains`);
    * B, C: 0 V until the error is < 0 for the first time since entering b/c, then the
      PID (a latch, so that the voltage rises gradually from 0 and does not drop back to
      0 when e crosses 0 again). While idle the PID integrates the positive error, which
      drains the integral term to its 0 V floor: the PID starts from a clean state;
    * D: P only with Kp = -10000 (full voltage), integrator held;
    * E: PID (as the reference PID);
    * F: PID with small gains; 0 V when the estimated T1 >= T_MAX;
    * G: 0 V while the strain is <= eps_MAX, then P on the excess strain;
    * H: temperature hold. The wire is partly austenitic and must stay so at the least
      power. Cooling starts martensite at T_cool(sigma) = max(M_S, M_S + (sigma -
      sigma_S_cr)/C_M) (zone b start, 71.4 degC at 200 MPa; ``Parameters.
      martensite_window``) and heating contracts the wire only above the austenite start
      A_S + sigma/C_A (76.4 degC): in between the position holds by itself (hysteresis).
      The lowest safe temperature is T_cool + ``hold_margin`` when H is entered from a
      (the wire is above T_cool), or, when H is entered inside the b band after a cooling
      (ZoneSelector ``hold_after_cooling``), the entry temperature T1_in +
      ``hold_cooling_margin``: there any further cooling restarts b. So the target is
      T* = min(T1_in + hold_cooling_margin, T_cool(sigma) + hold_margin)
      - ``hold_ke`` dz(e) + the creep shift of ``hold_kc`` (VariablePidGains), at most
      T_MAX - band, with dz the dead zone of half-width
      ``hold_deadband`` d and ``hold_short_deadband`` d_s (dz(e) = e - d_s above d_s,
      e + d below -d, else 0; above d_s an integral on e - d_s joins it). When the wire is
      too long (e < -d) the target rises and, past the austenite start, contracts it
      again; when it is too short (e > d, an overshoot of zone a) the target falls below
      T_cool, b starts, the ZoneSelector leaves H and the wire elongates back (with
      ``hold_after_cooling`` it is then held inside the b band, colder). The power is
      the feedforward that keeps dT1/dt = 0 at T* plus a proportional term,
      P = (T* - T2)/R_t1 + K_T (T* - T1) with K_T = ``hold_kt`` [W/K], and
      V = sqrt(P R_el): the T1 loop is first order with time constant
      m1 c1 / (K_T + 1/R_t1) = 0.31 s and has no steady-state offset (up to the estimate's
      errors). No integral or derivative action (thesis 9.1). The thesis's own law (zone
      a's Kp times a factor inversely proportional to T_aust - (M_S - 2), K_T = 0.5) is a
      P law on the strain error with that intent (M_S - 2 = 45 degC is near the T_aust of
      the b start at 200 MPa, 44.3 degC) but gives no voltage while e >= 0, so it cannot
      keep T1 above the b start by itself; the temperature loop states the intent
      directly and is valid at any stress. With ``hold_ki_trim`` > 0 (the measured trim,
      :class:`VariablePidGains`) an integral of the bias-corrected measured error also
      moves T*, so that the true strain converges to r when the estimate is biased.
      :class:`VariablePidOptions` (on by default,
      the P6 tuning; off with ``VariablePidOptions.thesis()``) make h first finish the
      move that led there (``approach``) and zone a aim past the reference
      (``contraction_overshoot``);
    * UNKNOWN: 0 V.

    The integrator is shared by all zones (bumpless across gain changes, module
    docstring) and only moves in the PID zones. In every zone the ceiling is V_SAT
    derated linearly to 0 between T_MAX - band and T_MAX (estimated T1), so the estimated
    T1 approaches T_MAX smoothly from below.

    ``params``: :class:`sma_plant.model.Parameters` (V_SAT, t_s, R_t1, the transformation
    temperatures and slopes). ``conditional_integration``: see the module docstring.
    ``options``: :class:`VariablePidOptions` (extensions; None: the defaults, the P6
    tuning). ``VariablePid(params, VariablePidGains.thesis(),
    options=VariablePidOptions.thesis())`` is the controller of thesis 9.1.
    """

    def __init__(self, params: Any, gains: VariablePidGains | None = None,
                 dt: float | None = None, conditional_integration: bool = True,
                 options: VariablePidOptions | None = None) -> None:
        self.options = options if options is not None else VariablePidOptions()
        if not isinstance(self.options, VariablePidOptions):
            raise ValueError("options: must be a VariablePidOptions")
        self.params = params
        self.v_sat = _positive("V_SAT", params.V_SAT)
        self.dt = _positive("dt", params.t_s if dt is None else dt)
        self._gains = gains if gains is not None else VariablePidGains()
        if not isinstance(self._gains, VariablePidGains):
            raise ValueError("gains: must be a VariablePidGains")
        g = self._gains
        self._core = _PidCore(g.integral_min, g.integral_max, bool(conditional_integration))
        self.reset()

    # ---- gains -----------------------------------------------------------------------
    @property
    def gains(self) -> VariablePidGains:
        return self._gains

    def set_gains(self, gains: VariablePidGains | None = None,
                  **changes: float) -> VariablePidGains:
        """Replace the gains (a whole VariablePidGains, or named fields), validated and
        applied all at once; the integrator state is kept (bumpless)."""
        new = gains if gains is not None else self._gains
        if not isinstance(new, VariablePidGains):
            raise ValueError("gains: must be a VariablePidGains")
        if changes:
            new = new.replace(**changes)
        self._core.integrator.set_bounds(new.integral_min, new.integral_max)
        self._gains = new
        return new

    def reset(self) -> None:
        self._core.reset()
        self._status = PidStatus(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False,
                                 False, False, "off")
        self._last_zone = ControlZone.UNKNOWN
        self._bc_armed = False
        self._h_entry_T1 = math.inf
        self._h_phase = "hold"
        self._carry = "none"  # return_across_zones: "return" (0 V to r), "held", "none"
        self._em: float | None = None  # measured error of the tick
        self._dm: float | None = None  # low-passed measured - estimated error
        self._em_filtered: float | None = None  # the measured error guard and clamp read
        self._hold_c = 0.0  # zone h: largest creep since hold_kc_delay [fraction]
        self._hold_e0: float | None = None  # zone h: the error the creep is measured from
        self._hold_age = 0.0  # zone h: time since the start of the hold [s]
        self._hold_i = 0.0  # zone h: the too-short integral's target shift [degC]
        self._tick_dt = self.dt
        self._db: float | None = None  # measured trim: LP of measured - estimated error
        self._e_trim: float | None = None  # measured trim: the bias-corrected error e_T
        self._trim_i = 0.0  # measured trim: its target fall I_T [degC]
        self._trim_sat = 0  # measured trim: +1 hold at its ceiling, -1 at 0 W, else 0
        self._last_r: float | None = None  # the reference of the last tick (if given)
        # trim_window_guard: (estimated T1, T_cool at the estimated load) of the tick
        self._window: tuple[float, float] | None = None
        self._reset_move()

    def handover(self, integral_term: float) -> None:
        """Take over from another controller (a run-time switch, see
        :class:`SwitchedController`): the integral term [V] becomes ``integral_term``
        clamped to [integral_min, integral_max] (0 if not finite); the derivative memory
        and the zone memories (the b/c latch, the H entry temperature) are cleared, as on
        entering a zone. Gains are unchanged."""
        _handover(self._core, integral_term)
        self._last_zone = ControlZone.UNKNOWN
        self._bc_armed = False
        self._h_entry_T1 = math.inf
        self._h_phase = "hold"
        self._carry = "none"
        self._clear_hold()
        self._reset_move()

    def set_options(self, options: VariablePidOptions) -> None:
        """Replace the options (at run time: the next tick uses them). The integrator and
        the zone memories are kept; switching ``approach`` off ends an approach phase of
        zone h at once (the hold proper goes on)."""
        if not isinstance(options, VariablePidOptions):
            raise ValueError("options: must be a VariablePidOptions")
        self.options = options
        if not options.approach:
            self._h_phase = "hold"

    def strain_for(self, strain: float, estimate: Any) -> float:
        """The strain [fraction] this controller compares with the reference: the measured
        ``strain``, or ``estimate.strain`` with ``options.error_source == "estimate"``
        (NaN if the estimate has no finite strain: the tick then gives 0 V)."""
        if self.options.error_source == "estimate":
            s = getattr(estimate, "strain", math.nan)
            return float(s) if _is_number(s) else math.nan
        return strain

    def error_for(self, reference: float, strain: float, estimate: Any) -> float:
        """The strain error [fraction] this controller acts on:
        r - :meth:`strain_for` (strain, estimate), i.e. r - y with the measured strain, or
        r - estimate.strain with ``options.error_source == "estimate"``."""
        return strain_error(reference, self.strain_for(strain, estimate))

    @property
    def voltage(self) -> float:
        return self._status.voltage

    @property
    def integral_term(self) -> float:
        return self._core.integrator.value

    @property
    def fault(self) -> bool:
        return self._status.fault

    @property
    def saturated(self) -> bool:
        return self._status.saturated

    def status(self) -> PidStatus:
        return self._status

    # ---- scheduling ------------------------------------------------------------------
    def t2_factor(self, T2: float) -> float:
        """Zone a gain factor: t2_factor_cold at T2 <= t2_cold .. t2_factor_hot at T2 >=
        t2_hot, linear in between (thesis 9.1: 3 at 20 degC, 1 at 90 degC)."""
        g = self._gains
        r = _clamp((T2 - g.t2_cold) / (g.t2_hot - g.t2_cold), 0.0, 1.0)
        return g.t2_factor_cold + r * (g.t2_factor_hot - g.t2_factor_cold)

    def a_ki(self, h: float) -> float:
        """Zone a Ki before the T2 factor: a_ki_low_h at h <= h_low .. a_ki_high_h at
        h >= h_high, linear in h (thesis 9.1: -190 .. -200)."""
        g = self._gains
        r = _clamp((h - g.h_low) / (g.h_high - g.h_low), 0.0, 1.0)
        return g.a_ki_low_h + r * (g.a_ki_high_h - g.a_ki_low_h)

    def zone_gains(self, zone: int, estimate: Estimate) -> tuple[float, float, float]:
        """(kp, ki, kd) that the PID part of ``zone`` uses for ``estimate`` (0 for the
        parts that are not a PID)."""
        g = self._gains
        z = int(zone)
        if z == ControlZone.A:
            m = self.t2_factor(estimate.T2)
            return g.a_kp * m, self.a_ki(estimate.h) * m, g.a_kd * m
        if z in (ControlZone.B, ControlZone.C):
            return g.bc_kp, g.bc_ki, g.bc_kd
        if z == ControlZone.D:
            return g.d_kp, 0.0, 0.0
        if z == ControlZone.E:
            return g.e_kp, g.e_ki, g.e_kd
        if z == ControlZone.F:
            return g.f_kp, g.f_ki, 0.0
        if z == ControlZone.G:
            return g.g_kp, 0.0, 0.0
        return 0.0, 0.0, 0.0

    def ceiling(self, T1: float) -> float:
        """Voltage ceiling [V] at the estimated T1: V_SAT derated to 0 at T_MAX."""
        g = self._gains
        if g.t_max_band > 0.0:
            return self.v_sat * _clamp((g.t_max - T1) / g.t_max_band, 0.0, 1.0)
        return 0.0 if T1 >= g.t_max else self.v_sat

    def t_cool(self, sigma: float) -> float:
        """T_cool [degC]: the temperature where cooling starts martensite at the load
        ``sigma`` [MPa], max(M_S, the zone b start ``Parameters.martensite_window``)."""
        p = self.params
        return max(p.M_S, p.martensite_window(sigma)[0])

    def hold_target(self, sigma: float, error: float, t1_entry: float = math.inf,
                    short_error: float | None = None) -> float:
        """Zone h target temperature T* [degC] for the load ``sigma`` [MPa], the error and
        the T1 at the entry into H (class docstring); ``short_error`` (default ``error``)
        is the error read on the too-short side, beyond ``hold_short_deadband``."""
        g = self._gains
        t_cool = self.t_cool(sigma)
        base = min(t1_entry + g.hold_cooling_margin, t_cool + g.hold_margin)
        d, ds = g.hold_deadband, g.hold_short_deadband
        es = error if short_error is None else short_error
        dz = es - ds if es > ds else error + d if error < -d else 0.0
        return min(base - g.hold_ke * dz, g.t_max - g.t_max_band)

    def _r_el(self, estimate: Estimate) -> float:
        for name in ("R_el", "r_el"):
            r = getattr(estimate, name, None)
            if _is_number(r) and r > 0.0:
                return float(r)
        return resistance(self.params, estimate.strain, estimate.xi)

    # ---- one tick --------------------------------------------------------------------
    def update(self, zone: int, error: float, estimate: Estimate, dt: float | None = None,
               strain: float | None = None, measured_error: float | None = None,
               reference: float | None = None) -> float:
        """One tick: the voltage [V] in [0, V_SAT].

        ``zone``: ControlZone code; ``error`` = eps_ref - eps [fraction]; ``estimate``:
        see :class:`Estimate`; ``dt`` [s]; ``strain`` [fraction]: the strain compared with
        eps_MAX in zone g (default: ``estimate.strain``); ``measured_error`` [fraction]:
        r - the measured strain, for ``VariablePidOptions.measured_guard`` (None, or not
        finite: not used); ``reference`` [fraction]: r, whose steps start a new move for
        ``VariablePidOptions.heat_pending_contraction`` (None: not used).
        """
        self._em = float(measured_error) if _is_number(measured_error) else None
        if _is_number(reference):
            r_prev, self._last_r = self._last_r, float(reference)
            if (self.options.heat_pending_contraction and r_prev is not None
                    and abs(self._last_r - r_prev) > self._gains.hold_trim_reach):
                self._reset_move()
        if dt is None:
            dt = self.dt
        self._tick_dt = dt
        self._update_guard(error, dt)
        self._update_trim(error, dt)
        try:
            T1, T2 = estimate.T1, estimate.T2
            vals = (error, dt, T1, T2, estimate.sigma, estimate.h, estimate.xi,
                    estimate.strain, estimate.strain if strain is None else strain)
        except AttributeError:
            vals = (math.nan,)
        try:
            z = int(zone)
        except (TypeError, ValueError):
            z = -1
        if z not in _ZONES or not all(_is_number(v) for v in vals) or not dt > 0.0:
            return self._fail(z)
        eps = float(estimate.strain if strain is None else strain)
        if self.options.trim_window_guard:
            self._window = (float(T1), self.t_cool(float(estimate.sigma)))
        e = self._clamped_error(float(error))
        g = self._gains
        zone_e = ControlZone(z)
        v_max = self.ceiling(T1)
        limited = v_max < self.v_sat
        kp, ki, kd = self.zone_gains(zone_e, estimate)
        core = self._core
        mode = "pid"
        v: float | None
        entering_bc = zone_e in (ControlZone.B, ControlZone.C) and self._last_zone not in (
            ControlZone.B, ControlZone.C)
        if entering_bc:
            self._bc_armed = False
        o = self.options
        carry = (o.approach and o.return_across_zones and self._carry != "none"
                 and zone_e in (ControlZone.B, ControlZone.C))

        if carry:
            v = self._carry_return(e, estimate, v_max)
            mode = "approach" if self._carry == "return" else "hold"
            kp, ki, kd = 0.0, 0.0, 0.0
        elif (zone_e in (ControlZone.B, ControlZone.C, ControlZone.E)
              and self._contraction_pending(e) and self._still_long()):
            v = self._at_ceiling(v_max)  # heat_pending_contraction (VariablePidOptions)
            mode = "full"
            kp, ki, kd = 0.0, 0.0, 0.0
        elif zone_e in (ControlZone.A, ControlZone.E, ControlZone.F):
            # zone f's "0 V above T_MAX" is the global ceiling, 0 at T1 >= T_MAX
            o = self.options
            if zone_e == ControlZone.A and o.approach:
                e -= o.contraction_overshoot  # zone a aims at r - delta (VariablePidOptions)
            v = core.step(kp, ki, kd, e, dt, v_max)
        elif zone_e in (ControlZone.B, ControlZone.C):
            if e < 0.0:
                self._bc_armed = True
            v = core.step(kp, ki, kd, e, dt, v_max)
            if not self._bc_armed and v is not None:
                v, mode = 0.0, "idle"
        elif zone_e == ControlZone.D:
            v = self._p_only(kp, e, v_max)
            mode = "full"
        elif zone_e == ControlZone.G:
            if eps > g.eps_max:
                v = self._p_only(kp, g.eps_max - eps, v_max)
                mode = "limit"
            else:
                v = self._p_only(0.0, 0.0, v_max)
                mode = "off"
        elif zone_e == ControlZone.H:
            v = self._hold(e, estimate, v_max)
            mode = "hold" if self._h_phase == "hold" else "approach"
            kp, ki, kd = 0.0, 0.0, 0.0
        else:  # UNKNOWN
            v = self._p_only(0.0, 0.0, v_max)
            mode = "off"

        if v is None or not math.isfinite(v):
            return self._fail(z)
        v = _clamp(v, 0.0, v_max)
        if zone_e == ControlZone.H:
            self._carry = "return" if self._h_phase in ("cool", "return") else "none"
        elif not carry:
            self._carry = "none"
        self._track_move(zone_e == ControlZone.H or carry)
        self._last_zone = zone_e
        i_term = core.integrator.value
        self._status = PidStatus(
            z, kp, ki, kd, i_term / ki if ki != 0.0 else 0.0, i_term, core.p_term,
            core.d_term, core.unclamped, v, v != core.unclamped or mode == "idle", False,
            limited, mode)
        return v

    def _at_ceiling(self, v_max: float) -> float:
        """The ceiling ``v_max`` without touching the integrator; the status shows it."""
        c = self._core
        c.p_term, c.d_term, c.unclamped = 0.0, 0.0, v_max
        c.prev_error = None
        return v_max

    def _p_only(self, kp: float, e: float, v_max: float) -> float | None:
        """P law without touching the integrator; the status terms show it."""
        c = self._core
        p = kp * e
        if not math.isfinite(p):
            return None
        c.p_term, c.d_term, c.unclamped = p, 0.0, p
        c.prev_error = None
        return _clamp(p, 0.0, v_max)

    def _hold(self, e: float, est: Estimate, v_max: float) -> float | None:
        o = self.options
        tol = o.approach_tolerance
        if self._last_zone != ControlZone.H and self._carry == "held":
            self._h_phase = "hold"  # the return finished in b/c: keep its temperature
        elif self._last_zone != ControlZone.H:
            self._start_hold(est)
            self._h_phase = "hold"
            if o.approach:
                # from e only with the zone selector's hold_after_free_cooling: an
                # elongation that reached r in free cooling, entered as from b/c
                if self._last_zone in (ControlZone.B, ControlZone.C, ControlZone.E):
                    if self._cool_error(e) > tol or self._trim_short():
                        self._h_phase = "cool"
                elif (o.return_after_free_heating and self._last_zone == ControlZone.D
                      and o.contraction_overshoot > 0.0):
                    self._h_phase = "return"
                elif self._heat_error(e) < o.contraction_overshoot - tol:
                    self._h_phase = "heat"
                elif o.contraction_overshoot > 0.0:
                    self._h_phase = "return"
        if (o.approach and self._h_phase == "hold" and self._contraction_pending(e)
                and self._heat_error(e) < o.contraction_overshoot - tol):
            self._h_phase = "contract"  # heat_pending_contraction (VariablePidOptions)
        if self._h_phase == "contract":  # the heat phase, its ceiling on the raw measurement
            if self._heat_error(e) < o.contraction_overshoot - tol:
                if self._still_long(o.contraction_overshoot - tol):
                    return self._at_ceiling(v_max)
                return self._p_only(0.0, 0.0, v_max)
            self._h_phase = "return" if o.contraction_overshoot > 0.0 else "hold"
        # approach phases (VariablePidOptions): ceiling or 0 V until the move is complete
        if self._h_phase == "heat":
            if self._heat_error(e) < o.contraction_overshoot - tol:
                return self._at_ceiling(v_max)
            self._h_phase = "return" if o.contraction_overshoot > 0.0 else "hold"
        if self._h_phase in ("cool", "return"):
            if self._cool_error(e) > tol or self._trim_short():
                return self._p_only(0.0, 0.0, v_max)
            self._h_phase = "hold"
            self._start_hold(est)  # held where the elongation reached r
        return self._hold_power(e, est, v_max)

    def _carry_return(self, e: float, est: Estimate, v_max: float) -> float | None:
        """``return_across_zones`` in b or c (VariablePidOptions): 0 V until e <=
        approach_tolerance, then the hold of zone h at the temperature reached."""
        if self._carry == "return":
            if self._cool_error(e) > self.options.approach_tolerance or self._trim_short():
                return self._p_only(0.0, 0.0, v_max)
            self._carry = "held"
            self._start_hold(est)
        return self._hold_power(e, est, v_max)

    def _start_hold(self, est: Estimate) -> None:
        """A new hold: its reference temperature is the estimated T1 now, its integral
        shift (``hold_kc``) starts from 0 and its creep is measured from the error at
        ``hold_kc_delay`` after its start."""
        self._h_entry_T1 = float(est.T1)
        self._clear_hold()

    def _clear_hold(self) -> None:
        """The state of one hold back to its start: the creep, its reference error and
        age, the too-short integral and the measured trim's integral and saturation."""
        self._hold_c = 0.0
        self._hold_e0 = None
        self._hold_age = 0.0
        self._hold_i = 0.0
        self._trim_i = 0.0
        self._trim_sat = 0

    def _reset_move(self) -> None:
        """A new move (the controller left its hold, or a reset): the measured trim's
        too-long dead zone is ``hold_trim_reach`` until the move has reached r."""
        self._reached = False
        self._move_sign = 0  # sign of e_T at the start of the move (0: not yet known)
        self._was_held = False  # the previous tick was a hold (zone h or a carried hold)

    def _update_trim(self, error: Any, dt: Any) -> None:
        """The measured trim's bias-corrected error e_T = e + LP(e_m - e)
        (``hold_trim_cutoff_hz``); e_T = e without a measured error (the filter restarts at
        the next one)."""
        if not _is_number(error) or not _is_number(dt) or not dt > 0.0:
            self._e_trim = None
            return
        em = self._em
        if em is None:
            self._db = None
            self._e_trim = float(error)
            return
        self._db, self._e_trim = _bias_corrected(self._db, float(error), em,
                                                 self._gains.hold_trim_cutoff_hz, dt)

    def _track_move(self, held: bool) -> None:
        """End of a tick: a new move when the controller leaves its hold. The move has
        reached r once both the bias-corrected error e_T and the guard's filtered measured
        error say that the wire has come to within ``hold_trim_reach`` of r or past it
        (the latter with the ``measured_guard`` margin): e_T alone lags a fast move of a
        wrong estimate (it low-passes the estimate's bias), the faster filtered error
        alone is noisier."""
        if self._was_held and not held:
            self._reset_move()
        self._was_held = held
        et = self._e_trim
        if self._reached or et is None:
            return
        if self._move_sign == 0:
            self._move_sign = (et > 0.0) - (et < 0.0)
        d = self._gains.hold_trim_reach
        s = self._move_sign if self._move_sign != 0 else 1
        em = self._em_filtered
        if s * et <= d and (em is None or s * em <= d + self.options.measured_guard):
            self._reached = True

    def _update_guard(self, error: Any, dt: Any) -> None:
        """The measured error the guard and the clamp read (``measured_cutoff_hz``): the
        error plus the low-passed difference measured - estimated; None without a
        measured error (the filter restarts at the next one)."""
        em = self._em
        if em is None or not _is_number(error) or not _is_number(dt) or not dt > 0.0:
            self._dm = self._em_filtered = None
            return
        self._dm, self._em_filtered = _bias_corrected(self._dm, float(error), em,
                                                      self.options.measured_cutoff_hz, dt)

    def _clamped_error(self, e: float) -> float:
        """``measured_clamp`` (VariablePidOptions): ``e`` within G of the measured error of
        the tick (unchanged when G is 0 or there is no measured error)."""
        em, g = self._em_filtered, self.options.measured_clamp
        if em is None or g <= 0.0:
            return e
        return min(max(e, em - g), em + g)

    def _contraction_pending(self, e: float) -> bool:
        """``heat_pending_contraction`` (VariablePidOptions): a move that began too long
        (e_T < 0 at its start) has not reached r and both the error ``e`` and the
        bias-corrected error e_T say the wire is too long by more than
        ``hold_trim_reach``."""
        et = self._e_trim
        if not self.options.heat_pending_contraction or self._reached or et is None:
            return False
        d = self._gains.hold_trim_reach
        sign = self._move_sign if self._move_sign != 0 else (et > 0.0) - (et < 0.0)
        return sign < 0 and e < -d and et < -d

    def _still_long(self, aim: float = 0.0) -> bool:
        """``heat_pending_contraction``: the tick's raw measured error e_m is below ``aim``
        (0: the wire still too long; True without a measured error). The ceiling of a
        pending contraction stops on it, not on the filtered errors (VariablePidOptions:
        their lag let a fast contraction run 1.2e-3 past r). Near the aim the noise
        (8.8e-5 std) makes it a ceiling on most ticks, off on the others; against
        -``hold_trim_reach`` instead of 0 a 1.1e-4 step (bang-bang 25 ms) took 5.2x its
        bang-bang time (control-bench, warm2, h = 5, tuning seed 13, the second step)."""
        em = self._em
        return em is None or em < aim

    def _trim_short(self) -> bool:
        """With the measured trim (``hold_ki_trim`` > 0): the bias-corrected error says
        the wire is still too short by more than ``hold_trim_reach``; an approach at 0 V
        then goes on (VariablePidGains)."""
        g = self._gains
        if self._in_window():
            return False  # trim_window_guard (VariablePidOptions)
        return (g.hold_ki_trim > 0.0 and self._e_trim is not None
                and self._e_trim > g.hold_trim_reach)

    def _in_window(self) -> bool:
        """``trim_window_guard`` (VariablePidOptions): the estimated T1 of the tick is below
        the estimate's martensite start T_cool(sigma_est) (False when the option is off)."""
        w = self._window
        return self.options.trim_window_guard and w is not None and w[0] < w[1]

    def _heat_error(self, e: float) -> float:
        """The error that ends an approach at the ceiling: e, or the measured error less
        ``measured_guard`` when that is larger (VariablePidOptions)."""
        em, g = self._em_filtered, self.options.measured_guard
        return e if em is None or g <= 0.0 else max(e, em - g)

    def _cool_error(self, e: float) -> float:
        """The error that ends an approach at 0 V: e, or the measured error plus
        ``measured_guard`` when that is smaller (VariablePidOptions)."""
        em, g = self._em_filtered, self.options.measured_guard
        return e if em is None or g <= 0.0 else min(e, em + g)

    def _hold_power(self, e: float, est: Estimate, v_max: float) -> float | None:
        """The hold law of zone h (class docstring) around ``_h_entry_T1``."""
        p = self.params
        g = self._gains
        # the too-short integral on (hold_ki_short > 0): with the measured guard, the
        # too-short side reads the smaller of the estimated and the measured error, so
        # both must say the wire is short (the estimate can lead an elongation by 2e-4 on
        # a perturbed wire); off, the too-short side is the too-long side's mirror
        short = g.hold_ki_short > 0.0
        em = self._em_filtered
        es = (min(e, em) if short and em is not None and self.options.measured_guard > 0.0
              else e)
        target = self.hold_target(est.sigma, e, self._h_entry_T1, short_error=es)
        if short:
            self._hold_i = min(self._hold_i + g.hold_ki_short * max(
                0.0, es - g.hold_short_deadband) * self._tick_dt, g.hold_kc_max)
            target -= self._hold_i
        if g.hold_kc > 0.0:
            self._hold_age += self._tick_dt
            if self._hold_e0 is None or self._hold_age <= g.hold_kc_delay:
                self._hold_e0 = e
            # the elongation since (e falls as the wire elongates), its largest value;
            # with the too-short integral, from no farther than hold_short_deadband on
            # the too-short side, where the elongation is its correction, not creep
            e0 = self._hold_e0
            if short:
                e0 = min(e0, g.hold_short_deadband)
            if g.hold_ki_trim > 0.0:  # and the measured trim's too-short side
                e0 = min(e0, g.hold_trim_reach)
            self._hold_c = max(self._hold_c, e0 - e)
            shift = min(g.hold_kc * max(0.0, self._hold_c - g.hold_kc_deadband),
                        g.hold_kc_max)
            target = min(target + shift, g.t_max - g.t_max_band)
        if g.hold_ki_trim > 0.0 and self._e_trim is not None:
            target = self._trim_target(target)
        r_t1 = p.R_t1
        feed = (target - est.T2) / r_t1 if r_t1 > 0.0 else 0.0
        power = max(0.0, feed + g.hold_kt * (target - est.T1))
        r_el = self._r_el(est)
        if not (math.isfinite(power) and math.isfinite(r_el)) or r_el <= 0.0:
            return None
        v = math.sqrt(power * r_el)
        c = self._core
        c.p_term, c.d_term, c.unclamped = v, 0.0, v
        c.prev_error = None
        self._trim_sat = 1 if v >= v_max else -1 if power <= 0.0 else 0
        return _clamp(v, 0.0, v_max)

    def _trim_target(self, target: float) -> float:
        """The measured trim (``hold_ki_trim``, VariablePidGains): ``target`` [degC]
        lowered by the integral I_T of the dead-zoned bias-corrected error, with its
        anti-windup."""
        g = self._gains
        et = float(self._e_trim)
        d = g.hold_trim_deadband if self._reached and et < 0.0 else g.hold_trim_reach
        dz = et - d if et > d else et + d if et < -d else 0.0
        top = g.t_max - g.t_max_band
        # no further raise when the hold is at its ceiling or T_MAX - band, no further
        # fall when it gives 0 W
        if dz < 0.0 and (self._trim_sat > 0 or target - self._trim_i >= top):
            dz = 0.0
        if dz > 0.0 and self._trim_sat < 0:
            dz = 0.0
        w = self._window
        if (dz > 0.0 and self.options.trim_window_guard and w is not None
                and target - self._trim_i <= w[1]):
            dz = 0.0  # trim_window_guard: no further fall into the estimate's window
        self._trim_i = _clamp(self._trim_i + g.hold_ki_trim * dz * self._tick_dt,
                              -g.hold_trim_max, g.hold_trim_max_cool)
        return min(target - self._trim_i, top)

    def _fail(self, z: int) -> float:
        i_term = self._core.integrator.value
        self._status = PidStatus(z if z in _ZONES else 0, 0.0, 0.0, 0.0, 0.0, i_term, 0.0,
                                 0.0, 0.0, 0.0, False, True, False, "fault")
        return 0.0
