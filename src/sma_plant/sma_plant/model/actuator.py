"""The Actuator: its state, energy ledger, measurement noise (MODEL.md section 7) and the
time step that composes the laws. (Part of the ``sma_plant.model`` package.)
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

from sma_plant.model.parameters import Parameters, _PI
from sma_plant.model.kinetics import (
    DEFAULT_MEMORY,
    FRACTION_CHANGE_TOL,
    LawMemory,
    MEMORY_RETURN_POINT_CROSSING,
    Memory,
    REACH_TOL,
    RETURN_POINT_RULES,
    ZONE_NONE,
    check_memory,
    forward_fractions,
    fractions,
    law_drivers,
    plant_zone,
)
from sma_plant.model.constitutive import resistance, rest_fractions, rest_strain, strain
from sma_plant.model.thermal import heat_flows

# --------------------------------------------------------------------------------------
# The simulated plant


@dataclass(frozen=True, slots=True)
class ActuatorState:
    """One sample of the plant (ground truth plus the measured strain).

    t [s], T1, T2 [degC] (T2 = T_inf for the naked wire), xi_s, xi_t, xi [fraction],
    strain, strain_measured [fraction], r_el [ohm], power [W] (mean Joule power over the
    last step), zone (plant zone code), sigma [MPa], h [W/(m^2 K)], voltage [V] (applied
    over the last step), tick (number of steps taken).
    """

    t: float
    T1: float
    T2: float
    xi_s: float
    xi_t: float
    xi: float
    strain: float
    strain_measured: float
    r_el: float
    power: float
    zone: int
    sigma: float
    h: float
    voltage: float
    tick: int


@dataclass
class EnergyLedger:
    """Energies accumulated since the start [J] (for balances and the P2 protocol)."""

    electrical: float = 0.0  # Joule heat delivered, integral of V^2/R_el
    to_ambient: float = 0.0  # heat lost to the environment
    latent: float = 0.0  # latent heat released by forming martensite, m1 L_h int dxi


#: MODEL.md 7: the strain noise's variance before the low-pass [strain^2] and the
#: low-pass cut-off [Hz] (the :class:`Actuator` defaults)
NOISE_VARIANCE = 5e-8
NOISE_CUTOFF_HZ = 10.0


def lowpass_alpha(cutoff_hz: float, dt: float) -> float:
    """Gain of the first-order discrete low-pass ``y += alpha (x - y)``.

    alpha = 1 - exp(-2 pi f_c dt): the exact (zero-order-hold, matched-pole) discretisation
    of tau dy/dt = x - y with tau = 1/(2 pi f_c), the measurement noise filter of the
    plant (MODEL.md section 7; the controller's filters use the same form). A cutoff of
    ``inf`` gives alpha = 1 (no filtering).
    """
    if math.isinf(cutoff_hz):
        return 1.0
    return 1.0 - math.exp(-2.0 * _PI * cutoff_hz * dt)


def whiten(x, cutoff_hz: float = NOISE_CUTOFF_HZ, dt: float = 0.005):
    """The white noise w behind MODEL.md 7's coloured noise y (the low-pass inverted
    exactly): w_k = (y_k - (1 - a) y_{k-1}) / a, w_0 = y_0 / a (the low-pass starts at
    0), a = :func:`lowpass_alpha`. ``x``: a numpy array of samples along axis 0 (ticks;
    further axes, e.g. sensitivities per unknown, are whitened alike). A residual of
    the measured strain, whitened, is N(0, :data:`NOISE_VARIANCE`) white."""
    import numpy as np

    x = np.asarray(x, dtype=float)
    a = lowpass_alpha(cutoff_hz, dt)
    w = np.empty_like(x)
    w[:1] = x[:1] / a
    w[1:] = (x[1:] - (1.0 - a) * x[:-1]) / a
    return w


@dataclass
class _Noise:
    """White Gaussian noise through a first-order low-pass (MODEL.md section 7)."""

    variance: float
    cutoff_hz: float
    seed: int | None
    rng: random.Random = field(init=False)
    value: float = 0.0

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)

    def sample(self, dt: float) -> float:
        """Advance by dt [s]: y += alpha (w - y), alpha = 1 - exp(-2 pi f_c dt) (the exact
        discretisation of tau dy/dt = w - y with tau = 1/(2 pi f_c), input held over dt)."""
        if self.variance <= 0.0:
            return 0.0
        alpha = lowpass_alpha(self.cutoff_hz, dt)
        w = self.rng.gauss(0.0, math.sqrt(self.variance))
        self.value += alpha * (w - self.value)
        return self.value


# modes of Actuator._heun
_ZONE_ENTRY = 0
_RP_NORMAL = 1
_RP_HOLD = 2
_RP_ACTIVE = 3
_SPLIT_DEPTH = 3


def _crossing(p: Parameters, zone: int, T1a: float, sig_a: float, T1b: float, sig_b: float,
              reach: tuple[float, float]) -> float:
    """Fraction of a straight step from (T1a, sig_a) to (T1b, sig_b) at which the law's
    driving variable(s) first reach ``reach`` (:func:`law_drivers`), in (0, 1) or -1."""
    xa = law_drivers(p, zone, T1a, sig_a)
    xb = law_drivers(p, zone, T1b, sig_b)
    theta = 2.0
    for x0, x1, r in ((xa[0], xb[0], reach[0]), (xa[1], xb[1], reach[1])):
        if x0 < r < x1:
            theta = min(theta, (r - x0) / (x1 - x0))
    return theta if theta < 1.0 else -1.0


class Actuator:
    """The simulated SMA actuator: wire + coating, dead load, voltage input (MODEL.md 3-7).

    ``step(voltage, dt)`` holds the voltage over ``dt`` and integrates with Heun's method
    (second order) on internal steps of at most ``internal_dt`` [s]. Within a step the load
    ramps linearly from its previous to its new value (``sigma`` and ``h`` may be changed
    between steps), on internal steps of at most ``load_substep`` [MPa] each. The zone is
    decided at the start of each internal step from the sign of the thermal numerator
    (MODEL.md section 3) and held during it; on a zone change the
    memory takes the state at the end of the previous step (MODEL.md section 6).
    ``memory`` names the memory rule of MODEL.md 6: ``"return_point"`` (default: each
    law resumes its own anchor unless another law changed a fraction meanwhile, and moves
    its fraction forward only, with no latent heat on a step that does not advance it;
    :class:`LawMemory`, :func:`forward_fractions`) or ``"zone_entry"`` (the thesis rule:
    every anchor renewed at every zone change; bitwise the model before issue 12) or
    ``"return_point_crossing"`` (the return-point rule with a law entered across its
    window's start anchored at that start, :func:`window_start_anchor`: the laws do
    not depend on where a step boundary falls; issue 14). On
    every rule ``memory`` (the attribute) is the constitutive law's reference, renewed at
    every zone change (its expression is conserved, so the strain does not depend on it);
    ``kinetics_memory`` is the anchor the active law runs from.
    Voltages outside [0, V_SAT] or non-finite are refused with ValueError: clamping is
    the caller's (node's) job, so that it can report it.
    """

    def __init__(self, params: Parameters | None = None, sigma: float = 200.0,
                 h: float = 15.0, coated: bool = True, t_inf: float | None = 25.0,
                 noise: bool = True, noise_seed: int | None = None,
                 noise_variance: float = NOISE_VARIANCE,
                 noise_cutoff_hz: float = NOISE_CUTOFF_HZ,
                 internal_dt: float = 0.005, load_substep: float = 0.5,
                 memory: str = DEFAULT_MEMORY) -> None:
        self.params = params or Parameters.thesis()
        p = self.params
        self.memory_rule = check_memory(memory)
        self._rp = memory in RETURN_POINT_RULES
        _check_finite("sigma", sigma)
        _check_positive("h", h)
        if t_inf is None:
            t_inf = p.T_inf
        _check_finite("t_inf", t_inf)
        _check_positive("internal_dt", internal_dt)
        _check_positive("load_substep", load_substep)
        self.load_substep = float(load_substep)
        if noise_variance < 0.0 or not math.isfinite(noise_variance):
            raise ValueError(f"noise_variance: must be finite and >= 0, got {noise_variance}")
        _check_positive("noise_cutoff_hz", noise_cutoff_hz)
        self.coated = bool(coated) and p.t_coat > 0.0
        self.t_inf = float(t_inf)
        self.internal_dt = float(internal_dt)
        self._sigma = float(sigma)
        self._h = float(h)
        self._noise = _Noise(noise_variance if noise else 0.0, noise_cutoff_hz, noise_seed)
        self.energy = EnergyLedger()
        # consistent rest state (MODEL.md section 6)
        self.t = 0.0
        self.tick = 0
        self.T1 = self.t_inf
        self.T2 = self.t_inf
        self.xi_s, self.xi_t = rest_fractions(p, self._sigma)
        eps = rest_strain(p, self._sigma, self.xi_s, self.xi_t)
        self.memory = Memory.at(p, self.T1, self._sigma, self.xi_s, self.xi_t, eps)
        self.laws = LawMemory(crossing=memory == MEMORY_RETURN_POINT_CROSSING)
        #: (T1, sigma) at the start of the previous internal step (return_point_crossing)
        self._before: tuple[float, float] | None = None
        self.zone = ZONE_NONE
        self._sigma_prev = self._sigma
        self._state = self._make_state(0.0, 0.0, eps)

    # ---- inputs that may change between steps -------------------------------------
    @property
    def sigma(self) -> float:
        """Load [MPa]; a new value is reached by a linear ramp over the next step."""
        return self._sigma

    @sigma.setter
    def sigma(self, value: float) -> None:
        _check_finite("sigma", value)
        self._sigma = float(value)

    @property
    def h(self) -> float:
        """Convection coefficient [W/(m^2 K)]."""
        return self._h

    @h.setter
    def h(self, value: float) -> None:
        _check_positive("h", value)
        self._h = float(value)

    @property
    def state(self) -> ActuatorState:
        """The latest sample."""
        return self._state

    @property
    def kinetics_memory(self) -> Memory:
        """The anchor the active law runs from: ``memory`` (the last zone change) on the
        zone-entry rule, the law's own anchor on the return-point rule (MODEL.md 6)."""
        if self._rp and self.laws.anchor is not None:
            return self.laws.anchor
        return self.memory

    # ---- integration -------------------------------------------------------------
    def step(self, voltage: float, dt: float = 0.005) -> ActuatorState:
        """Hold ``voltage`` [V] for ``dt`` [s] and return the new state."""
        p = self.params
        if not math.isfinite(voltage) or voltage < 0.0 or voltage > p.V_SAT:
            raise ValueError(f"voltage: must be finite and in [0, {p.V_SAT}] V, got {voltage}")
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ValueError(f"dt: must be > 0, got {dt}")
        s0 = self._sigma_prev
        ds = self._sigma - s0
        # internal steps: at most internal_dt long and at most load_substep [MPa] of load
        # change each, so that a load step entering a zone is resolved (MODEL.md 5)
        n = max(1, math.ceil(dt / self.internal_dt - 1e-9),
                math.ceil(abs(ds) / self.load_substep - 1e-9))
        hs = dt / n
        dsdt = ds / dt
        e_el0 = self.energy.electrical
        for j in range(n):
            sig_a = s0 + ds * j / n
            sig_b = s0 + ds * (j + 1) / n
            self._substep(voltage, sig_a, sig_b, dsdt, hs)
        self._sigma_prev = self._sigma
        self.t += dt
        self.tick += 1
        power = (self.energy.electrical - e_el0) / dt
        eps = strain(p, self._sigma, self.T1, self.xi_s, self.xi_t, self.memory)
        self._state = self._make_state(voltage, power, eps, dt)
        return self._state

    def _substep(self, V: float, sig_a: float, sig_b: float, dsdt: float, hs: float) -> None:
        p = self.params
        T1, T2, xs, xt = self.T1, self.T2, self.xi_s, self.xi_t
        mem = self.memory
        before, self._before = self._before, (T1, sig_a)
        eps = strain(p, sig_a, T1, xs, xt, mem)
        r_el = resistance(p, eps, xs + xt)
        p_in, q12, q_amb = heat_flows(p, V, T1, T2, r_el, self._h, self.t_inf, self.coated)
        num = p_in - q12
        # 1. zone from the sign of the thermal numerator (exact latent form, MODEL.md 3)
        zone = plant_zone(p, T1, sig_a, num / p.m1c1, dsdt, xs, xt)
        rp = self._rp
        laws = self.laws
        if zone != ZONE_NONE and dsdt != 0.0:
            # with a moving load the magnitude of dT1 matters: refine once with the latent term
            if zone == self.zone:
                cand = mem
            else:
                cand = Memory.at(p, T1, sig_a, xs, xt, eps)
            if rp:
                anc, reach = laws.candidate(p, zone, cand, before)
                _, _, a, b, c, d = forward_fractions(p, zone, T1, sig_a, anc, reach)[0]
            else:
                _, _, a, b, c, d = fractions(p, zone, T1, sig_a, cand)
            dT1 = (num + p.m1Lh * (c + d) * dsdt) / (p.m1c1 - p.m1Lh * (a + b))
            zone = plant_zone(p, T1, sig_a, dT1, dsdt, xs, xt)
        if zone != self.zone:
            # 2. zone change: memory from the last state before the change (MODEL.md 6);
            # on the return-point rule it is the constitutive law's reference only (a
            # conserved quantity), and the law resumes or renews its own anchor
            mem = self.memory = Memory.at(p, T1, sig_a, xs, xt, eps)
            self.zone = zone
            if rp:
                laws.activate(p, zone, mem, before)
        if rp and zone != ZONE_NONE:
            self._heun(V, sig_a, sig_b, dsdt, hs, zone, mem, laws.anchor, _RP_NORMAL,
                       (p_in, q12, q_amb))
        else:
            self._heun(V, sig_a, sig_b, dsdt, hs, zone, mem, mem, _ZONE_ENTRY,
                       (p_in, q12, q_amb))

    def _heun(self, V: float, sig_a: float, sig_b: float, dsdt: float, hs: float, zone: int,
              mem: Memory, kin: Memory, mode: int, flows: tuple | None = None,
              depth: int = 0) -> None:
        """Heun step of T1, T2 over ``hs`` [s] in ``zone`` with the law's anchor ``kin``,
        then the fractions at the new state (MODEL.md 3, 5, 6).

        ``mode``: ``_ZONE_ENTRY`` (the law plainly, :func:`fractions`; also zone 0 on
        both rules), ``_RP_NORMAL`` (return point: :func:`forward_fractions` with the
        law's reach), ``_RP_HOLD`` (return point, the part of a step before the driver
        reaches the reach: no latent heat, fractions held) or ``_RP_ACTIVE`` (the part
        after it: the latent heat of the law at its reach from the start). A
        return-point step whose start lies behind the reach and whose predictor passes
        it is split at the crossing into a held and an active part, so that the latent
        heat starts where the transformation starts (else a tick-by-tick dither that
        crosses the reach on every tick would lose the corrector's latent heat of every
        crossing: an energy error of the order of the step, MODEL.md 6 (a)). The held
        part's end misses the crossing by the curvature of the step (about 1e-2 of the
        gap); the rest is split again (at most ``_SPLIT_DEPTH`` times) until the start
        lies within ``REACH_TOL`` of the reach.
        ``flows``: (P_in, Q_12, Q_amb) at the start if already computed.
        """
        p = self.params
        T1, T2, xs, xt = self.T1, self.T2, self.xi_s, self.xi_t
        if flows is None:
            eps = strain(p, sig_a, T1, xs, xt, mem)
            r_el = resistance(p, eps, xs + xt)
            flows = heat_flows(p, V, T1, T2, r_el, self._h, self.t_inf, self.coated)
        p_in, q12, q_amb = flows
        num = p_in - q12
        # Heun: predictor with the derivative at the start ...
        m1lh = p.m1Lh
        if mode == _ZONE_ENTRY:
            if zone == ZONE_NONE:
                k1 = num / p.m1c1
            else:
                _, _, a, b, c, d = fractions(p, zone, T1, sig_a, kin)
                k1 = (num + m1lh * (c + d) * dsdt) / (p.m1c1 - m1lh * (a + b))
        else:
            reach = self.laws.reach
            if mode == _RP_HOLD:
                a = b = c = d = 0.0
            else:
                _, _, a, b, c, d = forward_fractions(
                    p, zone, T1, sig_a, kin, reach,
                    math.inf if mode == _RP_ACTIVE else REACH_TOL)[0]
            k1 = (num + m1lh * (c + d) * dsdt) / (p.m1c1 - m1lh * (a + b))
        l1 = (q12 - q_amb) / p.m2c2 if self.coated else 0.0
        T1p = T1 + hs * k1
        T2p = T2 + hs * l1
        # ... corrector with the derivative at the predicted state (same zone and memory)
        if mode == _ZONE_ENTRY:
            xs_p, xt_p, a, b, c, d = fractions(p, zone, T1p, sig_b, kin)
        elif mode == _RP_HOLD:
            xs_p, xt_p = xs, xt
        else:
            fr, _, ahead = forward_fractions(p, zone, T1p, sig_b, kin, reach)
            if (ahead and mode == _RP_NORMAL and a == 0.0 and b == 0.0 and c == 0.0
                    and d == 0.0 and (fr[2] != 0.0 or fr[3] != 0.0 or fr[4] != 0.0
                                      or fr[5] != 0.0)):
                theta = _crossing(p, zone, T1, sig_a, T1p, sig_b, reach)
                if 0.0 < theta < 1.0:
                    sig_m = sig_a + theta * (sig_b - sig_a)
                    self._heun(V, sig_a, sig_m, dsdt, theta * hs, zone, mem, kin, _RP_HOLD,
                               flows)
                    self._heun(V, sig_m, sig_b, dsdt, (1.0 - theta) * hs, zone, mem, kin,
                               _RP_NORMAL if depth < _SPLIT_DEPTH else _RP_ACTIVE,
                               None, depth + 1)
                    return
            xs_p, xt_p, a, b, c, d = fr if ahead else (xs, xt, *fr[2:])
        eps_p = strain(p, sig_b, T1p, xs_p, xt_p, mem)
        r_p = resistance(p, eps_p, xs_p + xt_p)
        p_in2, q12b, q_amb2 = heat_flows(p, V, T1p, T2p, r_p, self._h, self.t_inf, self.coated)
        k2 = (p_in2 - q12b + m1lh * (c + d) * dsdt) / (p.m1c1 - m1lh * (a + b))
        l2 = (q12b - q_amb2) / p.m2c2 if self.coated else 0.0
        T1n = T1 + 0.5 * hs * (k1 + k2)
        self.T1 = T1n
        self.T2 = T2 + 0.5 * hs * (l1 + l2)
        # algebraic fractions at the new state
        if mode == _ZONE_ENTRY:
            xs_n, xt_n = fractions(p, zone, T1n, sig_b, kin)[:2]
        elif mode == _RP_HOLD:
            xs_n, xt_n = xs, xt
        else:
            # forward only (MODEL.md 6): a law value behind the fractions changes nothing
            laws = self.laws
            fr, laws.reach, ahead = forward_fractions(p, zone, T1n, sig_b, kin, reach)
            if ahead:
                xs_n, xt_n = fr[0], fr[1]
                if abs(xs_n - xs) + abs(xt_n - xt) > FRACTION_CHANGE_TOL:
                    laws.changed()
            else:
                xs_n, xt_n = xs, xt
        self.xi_s, self.xi_t = xs_n, xt_n
        led = self.energy
        led.electrical += 0.5 * hs * (p_in + p_in2)
        led.to_ambient += 0.5 * hs * (q_amb + q_amb2)
        led.latent += m1lh * ((xs_n + xt_n) - (xs + xt))

    def _make_state(self, voltage: float, power: float, eps: float,
                    dt: float = 0.0) -> ActuatorState:
        p = self.params
        xi = self.xi_s + self.xi_t
        noise = self._noise.sample(dt) if dt > 0.0 else 0.0
        return ActuatorState(
            t=self.t, T1=self.T1, T2=self.T2 if self.coated else self.t_inf,
            xi_s=self.xi_s, xi_t=self.xi_t, xi=xi, strain=eps, strain_measured=eps + noise,
            r_el=resistance(p, eps, xi), power=power, zone=self.zone, sigma=self._sigma,
            h=self._h, voltage=voltage, tick=self.tick,
        )

    def stored_heat(self) -> float:
        """Sensible heat above the ambient [J]: m1 c1 (T1 - T_inf) + m2 c2 (T2 - T_inf)."""
        p = self.params
        q = p.m1c1 * (self.T1 - self.t_inf)
        if self.coated:
            q += p.m2c2 * (self.T2 - self.t_inf)
        return q


def _check_finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")


def _check_positive(name: str, value: float) -> None:
    _check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name}: must be > 0, got {value}")
