"""What the PIDs share: the estimate they read, checks, the clamped integrator, the status
record and the PID core. (Part of the ``sma_controller.control.pid`` package.)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Protocol

from sma_controller.control.zones import ControlZone

_ZONES = frozenset(int(z) for z in ControlZone)


class Estimate(Protocol):
    """What the variable PID reads from the estimator (duck typed).

    T1, T2 [degC], sigma [MPa], h [W/(m^2 K)], xi [fraction], strain [fraction]; an
    optional ``R_el`` or ``r_el`` [ohm] (else computed from strain and xi, thesis eq. 5.31).
    """

    T1: float
    T2: float
    sigma: float
    h: float
    xi: float
    strain: float


def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def _gain(name: str, value: Any) -> float:
    v = _finite(name, value)
    if v > 0.0:
        raise ValueError(f"{name}: PID gains are <= 0 (e < 0 asks for heating), got {v}")
    return v


def _positive(name: str, value: Any) -> float:
    v = _finite(name, value)
    if v <= 0.0:
        raise ValueError(f"{name}: must be > 0, got {v}")
    return v


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class ClampedIntegrator:
    """Accumulator of increments with a bumpless clamp [lo, hi].

    ``add(inc)``: value + inc, clamped to [lo, hi] when the value was inside; a value
    left outside the bounds by :meth:`set_bounds` is not snapped: it can move towards the
    bounds but not further away.
    """

    __slots__ = ("lo", "hi", "value")

    def __init__(self, lo: float, hi: float, value: float = 0.0) -> None:
        self.lo = lo
        self.hi = hi
        self.value = value
        self.set_bounds(lo, hi)

    def set_bounds(self, lo: float, hi: float) -> None:
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(f"integrator bounds: need finite lo <= hi, got [{lo}, {hi}]")
        self.lo = lo
        self.hi = hi

    def candidate(self, inc: float) -> float:
        """The value that :meth:`add` would store, without storing it."""
        v = self.value
        new = v + inc
        if new > self.hi:
            new = max(self.hi, min(new, v))
        elif new < self.lo:
            new = min(self.lo, max(new, v))
        return new

    def add(self, inc: float) -> float:
        self.value = self.candidate(inc)
        return self.value

    def reset(self, value: float = 0.0) -> None:
        self.value = value


@dataclass(frozen=True)
class PidStatus:
    """Controller state for ``sma_msgs/ControllerStatus`` and logs.

    zone (ControlZone code, 0 for the fixed PID), kp [V], ki [V/s], kd [V s] the gains used
    on the last tick; integral [strain s] the equivalent integral of e (integral_term / ki,
    0 when ki = 0); integral_term [V] the integrator state sum(Ki e dt); p_term, d_term [V];
    unclamped [V] the sum before clamping; voltage [V] in [0, V_SAT]; saturated: the
    output was clamped (to 0, V_SAT or the T_MAX derating); fault: non-finite input,
    0 V given; t_max_limited: the T_MAX derating lowered the ceiling; mode: the control
    law used ("pid", "idle", "full", "off", "hold", "limit", "fault"; "approach": zone h
    finishing the move, :class:`VariablePidOptions`).
    """

    zone: int
    kp: float
    ki: float
    kd: float
    integral: float
    integral_term: float
    p_term: float
    d_term: float
    unclamped: float
    voltage: float
    saturated: bool
    fault: bool
    t_max_limited: bool
    mode: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class _PidCore:
    """One PID step with the shared integrator (volts), see the module docstring."""

    def __init__(self, i_lo: float, i_hi: float, conditional_integration: bool) -> None:
        self.integrator = ClampedIntegrator(i_lo, i_hi)
        self.conditional_integration = conditional_integration
        self.prev_error: float | None = None
        self.p_term = 0.0
        self.d_term = 0.0
        self.unclamped = 0.0

    def reset(self) -> None:
        self.integrator.reset()
        self.prev_error = None
        self.p_term = self.d_term = self.unclamped = 0.0

    def step(self, kp: float, ki: float, kd: float, e: float, dt: float, v_max: float,
             integrate: bool = True) -> float | None:
        """Return the clamped output in [0, v_max], or None if anything is non-finite
        (then nothing is stored)."""
        p = kp * e
        d = kd * (e - self.prev_error) / dt if self.prev_error is not None else 0.0
        inc = ki * e * dt if integrate else 0.0
        integ = self.integrator
        i_new = integ.candidate(inc)
        u = p + i_new + d
        if not (math.isfinite(p) and math.isfinite(d) and math.isfinite(inc)
                and math.isfinite(u)):
            return None
        if self.conditional_integration and inc > 0.0 and u > v_max:
            # integrate only up to the ceiling, never beyond (and never backwards)
            i_new = max(integ.value, min(i_new, v_max - p - d))
            u = p + i_new + d
        integ.value = i_new
        self.prev_error = e
        self.p_term, self.d_term, self.unclamped = p, d, u
        return _clamp(u, 0.0, v_max)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _handover(core: _PidCore, integral_term: float) -> None:
    integ = core.integrator
    value = float(integral_term) if _is_number(integral_term) else 0.0
    integ.value = _clamp(value, integ.lo, integ.hi)
    core.prev_error = None
