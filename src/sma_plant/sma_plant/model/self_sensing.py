"""Self-sensing: the wire's resistance measured from the applied voltage and the current
(no rclpy). Issue 14.

The board measures the voltage V held over a tick and the wire current I averaged over it
(PROTOCOL.md, ``D`` lines), so R = V / I is a second measurement of the wire, one the
thesis never used: R_el (thesis eq. 5.31, MODEL.md 3) depends on the martensite fraction
through the resistivities rho_A, rho_M, and on the strain through the geometry.

**Noise model** (both the simulated plant and the hardware driver publish the variance
of this first-order propagation with the sample):

    V_m = V + n_V,  I_m = I + n_I,  n_V ~ N(0, s_V^2), n_I ~ N(0, s_I^2), independent, white
    R_m = V_m / I_m,   var(R_m) = R_m^2 ((s_V / V_m)^2 + (s_I / I_m)^2)

Defaults s_V = 2 mV and s_I = 5 mA (:data:`VOLTAGE_NOISE_STD`, :data:`CURRENT_NOISE_STD`):
a 12-bit converter on a 0..1.2 V divider has an LSB of 0.3 mV and one on a 0..5 A shunt
amplifier of 1.2 mA; the defaults allow several LSB of amplifier and PWM ripple on top.
At 1 V and R = 0.3 ohm (I = 3.3 A) the relative standard deviation of R_m is 0.25 %
(0.75 mohm), at 0.4 V 0.6 %; the whole transformation changes R by 20 % (0.301 -> 0.241
ohm at zero strain). A real board's figures go into the driver's parameters.

**Refused samples.** The first-order propagation holds only when the current is large
against its noise; below ``min_current`` [A] (and at V <= 0) there is no resistance
sample (NaN, NaN). Default: 20 s_I = 0.1 A, so the relative error of I_m is at most 5 %
(the ratio's bias, of order (s_I/I)^2, at most 0.25 %). The hardware driver uses the
larger of its ``current_threshold`` and this.

The simulated sensor measures R_el at tick k with the voltage held over [k-1, k): the
board averages the current over the tick that ends with the strain sample.
"""

from __future__ import annotations

import math
import random

#: default standard deviation of the voltage measurement [V]
VOLTAGE_NOISE_STD = 2e-3
#: default standard deviation of the current measurement [A]
CURRENT_NOISE_STD = 5e-3
#: smallest current as a multiple of its standard deviation for a resistance sample
MIN_CURRENT_SIGMAS = 20.0

NO_SAMPLE = (math.nan, math.nan)


def resistance_from_vi(voltage: float, current: float, voltage_std: float = VOLTAGE_NOISE_STD,
                       current_std: float = CURRENT_NOISE_STD,
                       min_current: float | None = None) -> tuple[float, float]:
    """(R [ohm], var(R) [ohm^2]) from a measured voltage [V] and current [A] with the
    noise model of the module docstring; (NaN, NaN) when either is not finite, V <= 0 or
    I < ``min_current`` (default MIN_CURRENT_SIGMAS * ``current_std``)."""
    if min_current is None:
        min_current = MIN_CURRENT_SIGMAS * current_std
    if not (math.isfinite(voltage) and math.isfinite(current)):
        return NO_SAMPLE
    if voltage <= 0.0 or current <= 0.0 or current < min_current:
        return NO_SAMPLE
    r = voltage / current
    var = r * r * ((voltage_std / voltage) ** 2 + (current_std / current) ** 2)
    return r, var


class ResistanceSensor:
    """The simulated board's voltage and current channels (module docstring):
    ``measure(voltage, r_el)`` draws V_m, I_m for the true voltage [V] and the true wire
    resistance [ohm] and returns (R_m, var) or (NaN, NaN). ``seed``: its own random
    stream (independent of the strain noise). ``enabled=False``: never a sample."""

    def __init__(self, voltage_std: float = VOLTAGE_NOISE_STD,
                 current_std: float = CURRENT_NOISE_STD, min_current: float | None = None,
                 seed: int | None = None, enabled: bool = True) -> None:
        for name, v in (("voltage_std", voltage_std), ("current_std", current_std)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name}: must be finite and >= 0, got {v}")
        self.voltage_std = float(voltage_std)
        self.current_std = float(current_std)
        if min_current is None:
            min_current = max(MIN_CURRENT_SIGMAS * self.current_std, 1e-6)
        if not (math.isfinite(min_current) and min_current > 0.0):
            raise ValueError(f"min_current: must be finite and > 0, got {min_current}")
        self.min_current = float(min_current)
        self.enabled = bool(enabled)
        self.rng = random.Random(seed)

    def measure(self, voltage: float, r_el: float) -> tuple[float, float]:
        """(R_m [ohm], var [ohm^2]) of one tick, or (NaN, NaN) (module docstring)."""
        if not self.enabled or voltage <= 0.0 or not r_el > 0.0:
            return NO_SAMPLE
        i_true = voltage / r_el
        v_m = voltage + self.rng.gauss(0.0, self.voltage_std)
        i_m = i_true + self.rng.gauss(0.0, self.current_std)
        # the noise-free variance floor keeps var > 0 when both stds are 0
        r, var = resistance_from_vi(v_m, i_m, max(self.voltage_std, 1e-9),
                                    max(self.current_std, 1e-9), self.min_current)
        return r, var
