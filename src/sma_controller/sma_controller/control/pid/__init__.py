"""Fixed and variable (zone-scheduled) PID controllers of the wire voltage (no rclpy).

MODEL.md section 9, thesis 6.2 (reference PID) and 9.1 (variable PID).

**Sign convention** (MODEL.md 9). The error is e = eps_ref - eps [strain fraction]; e < 0
means the wire is too long and must be heated (contracted). All PID gains are therefore
<= 0 and the voltage is clamp(Kp e + I + Kd de/dt, 0, V_SAT): the wire is heated by the
Joule effect, a negative voltage would heat it as well, so the output is never negative.

**Integrator.** Both controllers share one integrator, :class:`ClampedIntegrator`, that
accumulates the integral *term* I = sum(Ki e dt) in volts. With constant gains this is
exactly the textbook form Ki * integral(e dt), but a change of Ki (a run-time gain change,
or the zone scheduling and T2/h modulation of the variable PID) never makes the output
jump: only the increments use the new gain. The integrator clamp blocks growth beyond its
bounds but never snaps a value that a bound change left outside them (it can only move
back), so changing a clamp is bumpless too.

* Fixed PID: the thesis clamp is on the integral of e, [-0.08, 0] strain s. Since
  Ki * clamp(x, lo, hi) = clamp(Ki x, Ki hi, Ki lo) for Ki < 0, it is applied as the
  volt bounds [Ki * 0, Ki * (-0.08)] = [0, 1.6] V; with fixed gains both forms give the
  same sequence (tested). ``integral`` reports the equivalent integral of e (I / Ki).
* Variable PID: thesis 9.1 writes "the integral action is saturated between 0 and -10",
  "to avoid overshoots due to the integration of a positive error since our controller
  can only work by shortening the wire". A bound of -10 on the integral *term* [V] would
  make it never positive, i.e. no heating at all, so the thesis bound is on the integral
  of e (strain s), like the reference PID's [-0.08, 0]. In volts its upper end 0 maps to
  a floor of 0 V (kept: positive errors drain the integral term to 0 V, never below) and
  its lower end -10 strain s maps to Ki * -10 = 2000 V at Ki = -200, a bound that never
  acts. We keep the floor and replace the inactive bound by the actuator's range: the
  integral term is clamped to [0, V_SAT] V (``integral_min``, ``integral_max`` of
  :class:`VariablePidGains`), which removes windup beyond what the supply can deliver.

**Anti-windup.** Besides the clamp, the variable PID uses conditional integration on the
upper limit only: an increment that would raise the integral term while the output is
at its ceiling (V_SAT, or the T_MAX derating) is cut to what just reaches the ceiling.
At the 0 V limit the increments of a positive error are kept on purpose: they drain the
integral term to its 0 V floor (the thesis's intent above). The fixed PID is the
thesis's reference exactly: clamp only.

**Faults.** A non-finite error, estimate field or dt gives 0 V and sets ``fault``; the
controller state is not touched, so the next good sample continues from where it was.

Integration is backward rectangular (the current error is included in the output of the
same tick); the derivative is the backward difference of e (0 on the first tick).

The package's modules (import from the package; the modules import each other by their full path):

* ``sma_controller.control.pid.common``: What the PIDs share: the estimate they read,
  checks, the clamped integrator, the status record and the PID core.
* ``sma_controller.control.pid.fixed``: The fixed-gain PID (MODEL.md section 9).
* ``sma_controller.control.pid.variable``: The variable PID (MODEL.md section 9): per-
  zone gains and options, the controller.
* ``sma_controller.control.pid.switched``: The switched controller: hand-over between
  the fixed and the variable PID.
"""

from sma_controller.control.pid.common import (
    Estimate,
    ClampedIntegrator,
    PidStatus,
)
from sma_controller.control.pid.common import _finite as _finite
from sma_controller.control.pid.fixed import (
    FixedPid,
)
from sma_controller.control.pid.variable import (
    VariablePidGains,
    ERROR_SOURCES,
    VariablePidOptions,
    VariablePid,
)
from sma_controller.control.pid.switched import (
    CONTROLLER_KINDS,
    SwitchedController,
)

__all__ = [
    "Estimate",
    "ClampedIntegrator",
    "PidStatus",
    "FixedPid",
    "VariablePidGains",
    "ERROR_SOURCES",
    "VariablePidOptions",
    "VariablePid",
    "CONTROLLER_KINDS",
    "SwitchedController",
]
