"""The switched controller: hand-over between the fixed and the variable PID. (Part of the
``sma_controller.control.pid`` package.)
"""

from __future__ import annotations

from typing import Any

from sma_controller.control.zones import strain_error

from sma_controller.control.pid.common import PidStatus, _positive
from sma_controller.control.pid.fixed import FixedPid
from sma_controller.control.pid.variable import VariablePid

# --------------------------------------------------------------------------------------
# The controller of the loop and of controller_node

CONTROLLER_KINDS = ("variable", "fixed")


class SwitchedController:
    """The fixed and the variable PID behind one :meth:`command`, the ``Controller``
    interface of :mod:`sma_controller.experiments.loop`; ``kind`` ("variable" or "fixed") says which
    one acts. The offline runner and ``controller_node`` both call :meth:`command`, so a
    lockstep graph run gives bitwise the offline numbers.

    One tick, ``command(t, reference, strain, zone, estimate)``: fixed:
    ``fixed.update(e)`` with e = :func:`~sma_controller.control.zones.strain_error` (reference,
    strain), the measured strain (thesis 6.2; exactly ``loop.ErrorController(fixed)``);
    variable: ``variable.update(zone, e, estimate)`` with e = ``variable.error_for(
    reference, strain, estimate)`` (r - estimate.strain with the default
    ``VariablePidOptions.error_source`` "estimate", r - strain with "measured"; zone g
    compares ``estimate.strain`` with eps_MAX, the VariablePid default).
    :meth:`strain_used` is the strain the acting controller compared with r. ``dt`` [s]
    None is the controllers' own step (t_s). ``t`` is not used.

    **Switching** (:meth:`select`, e.g. at run time): nothing is reset abruptly. The
    controller taking over gets the integral term [V] of the one that acted until now
    (clamped into its own integrator bounds: [0, 1.6] V for the thesis fixed PID, [0, 1] V
    for the variable one), its derivative memory and zone memories are cleared (as on
    entering a zone), and its gains are its own: the proportional part changes with the
    gain, the integral part carries on. The controller left keeps its state, frozen, until
    it takes over again (then it gets the integral term once more).
    """

    def __init__(self, params: Any, kind: str = "variable", fixed: FixedPid | None = None,
                 variable: VariablePid | None = None) -> None:
        self.params = params
        self.fixed = fixed if fixed is not None else FixedPid.from_params(params)
        self.variable = variable if variable is not None else VariablePid(params)
        self._kind = _check_kind(kind)

    @property
    def kind(self) -> str:
        return self._kind

    @property
    def active(self) -> FixedPid | VariablePid:
        """The controller that acts now."""
        return self.fixed if self._kind == "fixed" else self.variable

    def select(self, kind: str) -> bool:
        """Make ``kind`` the acting controller (class docstring); returns True if it
        changed. An unknown kind raises ValueError and changes nothing."""
        kind = _check_kind(kind)
        if kind == self._kind:
            return False
        integral_term = self.active.integral_term
        self._kind = kind
        self.active.handover(integral_term)
        return True

    def set_model(self, params: Any) -> None:
        """New model parameters (V_SAT, and for the variable PID the transformation
        temperatures, R_t1, ...); controller states and dt are kept."""
        v_sat = _positive("V_SAT", params.V_SAT)
        self.params = params
        self.fixed.v_sat = v_sat
        self.variable.params = params
        self.variable.v_sat = v_sat

    def strain_used(self, strain: float, estimate: Any) -> float:
        """The strain [fraction] the acting controller compares with the reference: the
        measured ``strain`` (fixed PID), or :meth:`VariablePid.strain_for`."""
        if self._kind == "fixed":
            return strain
        return self.variable.strain_for(strain, estimate)

    def command(self, t: float, reference: float, strain: float, zone: int, estimate: Any,
                dt: float | None = None) -> float:
        """Voltage [V] in [0, V_SAT] of one tick (class docstring)."""
        if self._kind == "fixed":
            return self.fixed.update(strain_error(reference, strain), dt)
        v = self.variable
        return v.update(zone, v.error_for(reference, strain, estimate), estimate, dt,
                        measured_error=strain_error(reference, strain), reference=reference)

    def status(self) -> PidStatus:
        """Status of the acting controller (the fixed PID reports zone 0)."""
        return self.active.status()

    def reset(self) -> None:
        """Both controllers back to their initial state."""
        self.fixed.reset()
        self.variable.reset()


def _check_kind(kind: Any) -> str:
    if kind not in CONTROLLER_KINDS:
        raise ValueError(f"controller: must be one of {', '.join(CONTROLLER_KINDS)}, "
                         f"got {kind!r}")
    return str(kind)
