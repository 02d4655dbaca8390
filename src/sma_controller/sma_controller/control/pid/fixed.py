"""The fixed-gain PID (MODEL.md section 9). (Part of the ``sma_controller.control.pid``
package.)
"""

from __future__ import annotations

from typing import Any

from sma_controller.control.pid.common import (
    PidStatus,
    _PidCore,
    _finite,
    _gain,
    _handover,
    _is_number,
    _positive,
)

# --------------------------------------------------------------------------------------
# Fixed PID (thesis 6.2)


class FixedPid:
    """The thesis's reference PID (6.2, MODEL.md 9): Kp = -200, Ki = -20, Kd = 0 on the
    strain error, integral of e clamped to [-0.08, 0] strain s, output clamped to
    [0, V_SAT]. No conditional integration (the thesis's controller exactly).

    The integral is held as the term Ki * integral(e) [V] with the clamp mapped to volts
    (module docstring), so :meth:`set_gains` is bumpless. ``dt`` [s] is the default step.
    """

    def __init__(self, kp: float = -200.0, ki: float = -20.0, kd: float = 0.0,
                 integral_min: float = -0.08, integral_max: float = 0.0,
                 v_sat: float = 1.0, dt: float = 0.005) -> None:
        self.v_sat = _positive("v_sat", v_sat)
        self.dt = _positive("dt", dt)
        self._core = _PidCore(0.0, 0.0, conditional_integration=False)
        self.kp = self.ki = self.kd = 0.0
        self.integral_min, self.integral_max = -0.08, 0.0
        self.set_gains(kp=kp, ki=ki, kd=kd, integral_min=integral_min,
                       integral_max=integral_max)
        self.voltage = 0.0
        self.saturated = False
        self.fault = False

    @classmethod
    def from_params(cls, params: Any, **kw: Any) -> FixedPid:
        """The reference PID with V_SAT and dt = t_s from the model parameters."""
        return cls(v_sat=params.V_SAT, dt=params.t_s, **kw)

    def set_gains(self, kp: float | None = None, ki: float | None = None,
                  kd: float | None = None, integral_min: float | None = None,
                  integral_max: float | None = None) -> None:
        """Change gains / clamps (validated, all or nothing; bumpless)."""
        new_kp = self.kp if kp is None else _gain("kp", kp)
        new_ki = self.ki if ki is None else _gain("ki", ki)
        new_kd = self.kd if kd is None else _gain("kd", kd)
        lo = self.integral_min if integral_min is None else _finite("integral_min", integral_min)
        hi = self.integral_max if integral_max is None else _finite("integral_max", integral_max)
        if lo > hi:
            raise ValueError(f"integral_min: must be <= integral_max, got {lo} > {hi}")
        self.kp, self.ki, self.kd = new_kp, new_ki, new_kd
        self.integral_min, self.integral_max = lo, hi
        a, b = new_ki * lo, new_ki * hi
        self._core.integrator.set_bounds(min(a, b), max(a, b))

    def reset(self) -> None:
        self._core.reset()
        self.voltage = 0.0
        self.saturated = False
        self.fault = False

    def handover(self, integral_term: float) -> None:
        """Take over from another controller (a run-time switch, see
        :class:`SwitchedController`): the integral term [V] becomes ``integral_term``
        clamped to this controller's integrator bounds (0 if not finite) and the derivative
        memory is cleared (the first derivative after the switch is 0). Gains, clamps and
        everything else are unchanged."""
        _handover(self._core, integral_term)
        self.fault = False

    @property
    def integral_term(self) -> float:
        """Integral term Ki * integral(e) [V]."""
        return self._core.integrator.value

    @property
    def integral(self) -> float:
        """Equivalent integral of e [strain s] (thesis form; 0 when ki = 0)."""
        return self.integral_term / self.ki if self.ki != 0.0 else 0.0

    @property
    def p_term(self) -> float:
        return self._core.p_term

    @property
    def d_term(self) -> float:
        return self._core.d_term

    def update(self, error: float, dt: float | None = None) -> float:
        """One tick: the voltage [V] in [0, V_SAT] for the strain error ``error``."""
        if dt is None:
            dt = self.dt
        v = None
        if _is_number(error) and _is_number(dt) and dt > 0.0:
            v = self._core.step(self.kp, self.ki, self.kd, float(error), float(dt), self.v_sat)
        if v is None:
            self.fault = True
            self.saturated = False
            self.voltage = 0.0
            return 0.0
        self.fault = False
        self.saturated = v != self._core.unclamped
        self.voltage = v
        return v

    def status(self) -> PidStatus:
        c = self._core
        return PidStatus(0, self.kp, self.ki, self.kd, self.integral, self.integral_term,
                         c.p_term, c.d_term, c.unclamped, self.voltage, self.saturated,
                         self.fault, False, "fault" if self.fault else "pid")
