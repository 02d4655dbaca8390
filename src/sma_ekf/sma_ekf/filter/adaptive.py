"""The estimator on a wire that is not the nominal one (issue 14; no rclpy): a second
measurement (the self-sensing resistance), slowly varying parameter corrections in the
state, and a windowed NIS test per channel for mismatch detection.

:class:`AdaptiveEstimator` extends :class:`sma_ekf.filter.estimator.StateEstimator`: eps_L
and rho enter only the measurement equations; dT, T_inf, c2 and P_in enter the base
transition (which has their exact Jacobian columns, ``StateEstimator.dT_index``,
``Tinf_index``, ``c2_index``, ``P_in_index``); the corrections are random walks
(identity rows). Units: MODEL.md section 1.

**Resistance channel** (``use_resistance``). y_R = R_m, the board's V/I
(:mod:`sma_plant.model.self_sensing`), with the variance the sample carries plus
``r_resistance_model`` [ohm^2] (what the model of R cannot reproduce). Predicted:

    R = (1 + k_rho) R_el(eps_c, xi),  eps_c = eps(x) + d_eps_L xi_s

(thesis eq. 5.31 through ``sma_plant.model.resistance_partials``). The two channels
have independent noise (the strain's coloured noise is a state), so the update is two
sequential scalar updates (strain, then R), each in Joseph form; NIS per channel
(``Estimate.nis_strain``, ``nis_resistance``; ``nis`` stays the strain's). When no sample
arrives (V = 0, the board's current too small to divide by, a driver without current
sensing, a stopped channel) the step is strain only: the fallback needs no switch.

**Parameter corrections** (``adapt``), random walks with process noise ``q_adapt`` per
step, prior ``p0_adapt``, hard bounds ``adapt_bounds`` (a clamp, as the h floor):

* ``eps_L``: d_eps_L [strain], the plant's eps_L minus the estimator's. With the
  constitutive law anchored as in MODEL.md 4/6 (conserved
  sigma - D eps - Omega xi_S - Theta T1), the strain is *linear* in eps_L:
  eps = (sigma - Theta (T1 - T_0))/D(xi) + eps_L xi_S + const, so an eps_L error adds
  exactly d_eps_L xi_s to the strain (and to the strain R sees). Chosen from the
  benchmark: the only grid row with a sigma bias far beyond the target (-14.7 MPa for
  -3 %), a bias no tuning of Q removes because the strain model itself is wrong.
  Observability: at rest (xi_s = 1) d_eps_L and sigma/D_M enter the strain only as a
  sum, so the conditioning phase cannot separate them; they separate only while xi
  moves far from 1 (dstrain/dsigma / dstrain/d(d_eps_L) = 1/(D(xi) xi_s), which differs
  from 1/D_M only at small xi: 1/(12500) at xi = 1, 1/(12375) at 0.5, 1/(3455) at 0.1).
  So: observable in closed loop when the reference goes down to small strains (P5's
  1 % step, xi ~ 0.1; P4's steps near 1 %) and on P3's complete cycles (xi -> 0);
  NOT during the 0 V conditioning, not on references that stay above ~2.5 % strain
  (xi > 0.4), and weakly with strain alone (xi then comes from the thermal model with an
  unknown h); the resistance channel measures xi directly.
* ``rho``: k_rho [1], a common relative correction of the resistivities (rho_A and rho_M
  scaled together). Observable only with the resistance channel and only while current
  flows (V > 0); separable from xi because xi is also seen by the strain.
* ``dT``: [degC], one offset added to A_S, A_F, M_S, M_F in the estimator's kinetics: the
  plant's functions at T1 - dT with the anchors there (every zone condition and law
  depends on T1 only through T1 - A_S, T1 - M_S, ..., so this is the plant with shifted
  parameters). Observable while a law moves a fraction (T1 tied to xi); not at rest, not
  while holding.
* ``dT_A``, ``dT_M``: [degC], instead of ``dT``, one offset of A_S and A_F (the austenite
  law and zone a at T1 - dT_A) and one of M_S and M_F (zones b and c at T1 - dT_M): the
  identification moves the two windows independently, which one common offset cannot
  fit. Each is observable only while its own law moves a fraction (dT_A while heating
  through the austenite window, dT_M while cooling through zone b or c) and gated so.
  (With dsigma/dt = 0 only zone a can hold while T1 rises and only b or c while it
  falls, so the zone conditions are those of the shifted wire exactly.)
* ``T_inf``: dTi [degC], the plant's ambient minus ``t_inf``: the heat lost to the
  ambient is (T2 - t_inf - dTi)/R_t2(h), and the wire starts at that ambient (T1, T2 and
  dTi fully correlated in P0). In steady state only h (T2 - T_inf) is seen, so over the
  closed loop's band of T2 (~60-85 degC on P5) dTi and h are nearly collinear (a +3 degC
  error is fitted by h -1.3 at 60 degC to -0.75 at 85 degC); the heating from the
  ambient after the rest and the cooling back are what separates them: learnt only while
  a law moves a fraction (T1 tied to xi), held at rest (at 0 V the wire's temperature is
  seen only through Theta T1 / D, collinear with sigma / D). Experimental: measured
  (README) worse than none on P5, and collinear with dT (only dT - T_inf is seen in
  steady state); a measured ambient (``t_inf``) is the fix there.
* ``c2``: k_c2 [1], the relative error of the coating's heat capacity: the T2 equation of
  MODEL.md 3 with m2 c2 (1 + k_c2), i.e. the plant with c2 (1 + k_c2) (or the silicone
  density so scaled). It multiplies only dT2/dt: in a steady state (dT2/dt = 0) it drops
  out and the heat balance (T1 - T2)/R_t1 = (T2 - T_inf)/R_t2(h) fixes h alone, so what a
  c2 error does to an estimator without this state is an h error in every transient of
  the coating (the grid's c2 rows: h max 8.6). Per unit, h changes dT2/dt by
  -(T2 - T_inf) / (R_t2 h m2 c2) and k_c2 by -dT2/dt: the two are told apart only where
  dT2/dt is not proportional to T2 - T_inf, i.e. in P5's band (T2 ~60-85 degC, T2 - T_inf
  nearly constant while dT2/dt changes sign every half period), and not in the first
  heating out of the ambient (T2 - T_inf small, dT2/dt large: a wrong start of h, 10
  instead of 15 on P5, looks like a smaller c2 there: on the nominal wire k_c2 went to
  -0.06 and h 3.3 off at 140 s with the prior (0.1)^2). T2 is seen only through T1 (the
  conduction (T1 - T2)/R_t1) and T1 only while a law ties it to xi: learnt only while a
  law moves a fraction. (A second gate, learning only once std(h) <= 1 or 3, was tried
  on noise seed 1 and not kept: the nominal wire's h max 3.3 -> 5.3, T1 max 1.2 -> 3.6,
  k_c2 then ran to its bound +0.3 once released.)
* ``P_in``: k_P [1], the relative error of the Joule heat the wire takes up:
  P_in = (1 + k_P) V^2/R_el in the T1 equation (a resistivity error of the heat balance,
  rho_A / rho_M -> 1/(1 + k_P); a voltage or contact error alike; with the resistance
  channel R_el itself is measured and ``rho`` is its correction). In steady state
  T1 - T_inf = (1 + k_P) P_in (R_t1 + R_t2(h)) at every power: collinear with h. Seen in
  the T1 transients (time constant m1 c1 R_t1 ~ 2 s, where dT1/dt ~ (1 + k_P) P_in / C
  whatever h) while a law ties T1 to xi; inside the austenite window C holds the latent
  heat m1 L_h dxi/dT1, so an L_h error partly projects on it. Same gate as ``c2``.

**Gates** (README, issue 14): a correction gets no gain where it is not observable (dT:
no law moves a fraction; eps_L: that, or xi > ``eps_L_xi_max``; after its release the
update along the released direction is dropped too) nor from an outlier (NIS above
``innovation_gate``): a Schmidt update, P stays consistent through the Joseph form. The
variances are capped at their priors and the bounds are a projection (:meth:`_guard`).
Measured (README): eps_L is not robustly observable on P5 (at the plateau it trades off
against Theta T1 / D with h unknown), and with the resistance channel a resistivity error
moves dT; so no correction is on by default.

The corrections are reported in :class:`AdaptiveEstimate` (``<name>_correction`` and
its standard deviation ``<name>_correction_std`` for each name of ``adapt``, NaN for the
others), and by ``ekf_node`` in ``sma_msgs/EstimatedState`` (``eps_l_correction``, ...,
``t_inf_correction``, ``c2_correction``, ``p_in_correction`` and their ``_std``).

**Mismatch detection** (:class:`NisMonitor`): per channel the mean NIS over the last
``window`` samples against the two-sided 95 % bounds of chi^2(n)/n; a channel whose window
mean stays outside them for ``hold`` seconds of samples is reported (the reason names the
channel, the window mean, the bounds and since when). A consistent filter leaves a window
outside its bounds 5 % of the time, independently from window to window, so ``hold`` of
several windows makes a false alarm rare.
"""

from __future__ import annotations

import math
import statistics
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from sma_plant.model import (
    ZONE_AUSTENITE,
    ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE,
    Memory,
    resistance_partials,
    rest_fractions,
    rest_strain,
    strain_partials,
)

from sma_ekf.filter.state import _BOUND_R, I_S, I_T1, I_T2, I_XS, I_XT
from sma_ekf.filter.estimator import Estimate, StateEstimator, _check_number
from sma_ekf.filter.zones import KINETICS

#: parameter corrections that can be estimated, in state order
ADAPTABLE = ("eps_L", "rho", "dT", "dT_A", "dT_M", "T_inf", "c2", "P_in")
#: the transformation-temperature offsets: ``dT`` common, or ``dT_A`` (A_S, A_F) and
#: ``dT_M`` (M_S, M_F) separately (not both forms at once: dT = dT_A = dT_M is one of them)
OFFSETS = ("dT", "dT_A", "dT_M")
#: default random-walk process noise per step of t_s (eps_L: strain^2, rho: 1, dT: K^2,
#: c2, P_in: 1; the relative scales as dT: 4e-8 of a (2-sigma) prior per step)
DEFAULT_Q_ADAPT = {"eps_L": 1e-14, "rho": 1e-12, "dT": 1e-7, "dT_A": 1e-7, "dT_M": 1e-7,
                   "T_inf": 1e-8, "c2": 4e-10, "P_in": 1e-10}
#: default prior variance: 2 sigma of the Monte Carlo spreads (3 % of eps_L, 5 % of rho,
#: 1.5 degC of the transformation temperatures, A and M windows drawn independently;
#: 3 degC of the ambient, room temperature not measured; 5 % of the Joule heat, the
#: resistivities' 5 %). c2: 7.1 % of the coating's heat capacity (variance 0.005), 1.4
#: sigma of the 5 % spread, tuned on noise seed 1: with the 2-sigma (0.1)^2 the
#: nominal wire's k_c2 took up the first heating's h error (h max 3.3), with (0.05)^2 a
#: -10 % wire was not fitted (h max 4.9)
DEFAULT_P0_ADAPT = {"eps_L": (0.03 * 0.03953) ** 2, "rho": 0.05 ** 2, "dT": 1.5 ** 2,
                    "dT_A": 1.5 ** 2, "dT_M": 1.5 ** 2, "T_inf": 3.0 ** 2, "c2": 0.005,
                    "P_in": 0.05 ** 2}
#: default bounds (clamped): +-10 % of eps_L, +-15 % of the resistivities, +-5 degC
#: (thesis Tables 1 and 4, DSC against the curve fit, differ by up to 4.9 degC), +-30 %
#: of m2 c2 (silicone rubbers: 1.1-1.5 kJ/(kg K) and the density's fillers), +-15 % of
#: the Joule heat (as rho)
DEFAULT_BOUNDS = {"eps_L": (-0.1 * 0.03953, 0.1 * 0.03953), "rho": (-0.15, 0.15),
                  "dT": (-5.0, 5.0), "dT_A": (-5.0, 5.0), "dT_M": (-5.0, 5.0),
                  "T_inf": (-8.0, 8.0), "c2": (-0.3, 0.3), "P_in": (-0.15, 0.15)}
#: default innovation gate: a scalar update whose NIS exceeds it moves no correction
DEFAULT_INNOVATION_GATE = 9.0
#: default observability gate of eps_L: learnt only while xi <= this (module docstring)
DEFAULT_EPS_L_XI_MAX = 0.3
#: variance of d_eps_L while it is held (initial rest) [strain^2]
_HELD_VARIANCE = 1e-14
#: default model variance added to each resistance sample [ohm^2]
DEFAULT_R_RESISTANCE_MODEL = 1e-8  # (0.1 mohm)^2


def chi2_mean_bounds(n: int, level: float = 0.95) -> tuple[float, float]:
    """Two-sided ``level`` bounds of the mean of n chi^2_1 samples (Wilson-Hilferty)."""
    nd = statistics.NormalDist()
    a = 2.0 / (9.0 * n)
    return tuple((1.0 - a + nd.inv_cdf(q) * math.sqrt(a)) ** 3
                 for q in ((1.0 - level) / 2.0, (1.0 + level) / 2.0))


class NisMonitor:
    """Windowed NIS test of one channel (module docstring). ``window`` samples, ``hold``
    samples outside the bounds in a row before :attr:`alarm`. ``add(nis)`` takes one
    sample (NaN ignored) and returns the alarm state."""

    def __init__(self, name: str, window: int = 200, hold: int = 2000,
                 level: float = 0.95) -> None:
        if window < 2 or hold < 1:
            raise ValueError("NisMonitor: window >= 2 and hold >= 1 samples")
        self.name = name
        self.window = int(window)
        self.hold = int(hold)
        self.bounds = chi2_mean_bounds(self.window, level)
        self._buf: deque[float] = deque(maxlen=self.window)
        self._sum = 0.0
        self.outside_run = 0  # samples in a row whose window mean was outside the bounds
        self.samples = 0
        self.alarm = False
        self.mean = math.nan

    def add(self, nis: float) -> bool:
        if not math.isfinite(nis):
            return self.alarm
        if len(self._buf) == self.window:
            self._sum -= self._buf[0]
        self._buf.append(nis)
        self._sum += nis
        self.samples += 1
        if len(self._buf) < self.window:
            return self.alarm
        self.mean = self._sum / self.window
        lo, hi = self.bounds
        if lo <= self.mean <= hi:
            self.outside_run = 0
            self.alarm = False
        else:
            self.outside_run += 1
            self.alarm = self.outside_run >= self.hold
        return self.alarm

    def reason(self, dt: float) -> str:
        lo, hi = self.bounds
        side = "too large: innovations bigger than the filter expects" if self.mean > hi \
            else "too small: the filter is over-cautious"
        return (f"{self.name} channel: mean NIS {self.mean:.3g} over the last {self.window} "
                f"samples outside [{lo:.3g}, {hi:.3g}] for {self.outside_run} samples "
                f"(~{self.outside_run * dt:.1f} s at every tick) - {side}; the wire's "
                f"parameters or the noise model may not be the estimator's")


@dataclass(frozen=True, slots=True)
class AdaptiveEstimate(Estimate):
    """:class:`sma_ekf.filter.estimator.Estimate` plus the issue-14 channels: ``nis_strain`` (=
    nis),
    ``nis_resistance``, ``innovation_resistance`` [ohm], ``innovation_variance_resistance``
    [ohm^2] (NaN without a resistance sample); ``eps_L_correction`` [strain] and
    ``rho_correction`` [1], ``dT_correction`` [degC] (or ``dT_A_correction``,
    ``dT_M_correction``), ``T_inf_correction`` [degC], ``c2_correction`` and
    ``P_in_correction`` [1] with their standard deviations (NaN when not estimated);
    ``mismatch``: names of the channels whose windowed NIS test is in alarm."""

    nis_strain: float = math.nan
    nis_resistance: float = math.nan
    innovation_resistance: float = math.nan
    innovation_variance_resistance: float = math.nan
    eps_L_correction: float = math.nan
    eps_L_correction_std: float = math.nan
    rho_correction: float = math.nan
    rho_correction_std: float = math.nan
    dT_correction: float = math.nan
    dT_correction_std: float = math.nan
    dT_A_correction: float = math.nan
    dT_A_correction_std: float = math.nan
    dT_M_correction: float = math.nan
    dT_M_correction_std: float = math.nan
    T_inf_correction: float = math.nan
    T_inf_correction_std: float = math.nan
    c2_correction: float = math.nan
    c2_correction_std: float = math.nan
    P_in_correction: float = math.nan
    P_in_correction_std: float = math.nan
    mismatch: tuple = ()

    def as_dict(self) -> dict[str, Any]:
        """Plain dict of every field (covariance as a nested list)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["covariance"] = self.covariance.tolist()
        d["mismatch"] = list(self.mismatch)
        return d



class AdaptiveEstimator(StateEstimator):
    """:class:`~sma_ekf.filter.estimator.StateEstimator` with the resistance channel, the parameter
    corrections and the NIS monitors of the module docstring. Arguments: those of
    StateEstimator, plus ``use_resistance`` (fuse resistance samples when given),
    ``adapt`` (subset of :data:`ADAPTABLE`), ``q_adapt``, ``p0_adapt`` (mappings name ->
    variance), ``adapt_bounds`` (name -> (low, high)), ``r_resistance_model`` [ohm^2],
    ``nis_window`` [samples], ``nis_hold`` [samples], ``innovation_gate`` (NIS above
    which an update moves no correction; inf: off), ``eps_L_xi_max`` (the eps_L
    correction learns only while the estimated xi <= this; 1: always)."""

    def __init__(self, *args: Any, use_resistance: bool = True,
                 adapt: Sequence[str] = (), q_adapt: Mapping | None = None,
                 p0_adapt: Mapping | None = None, adapt_bounds: Mapping | None = None,
                 r_resistance_model: float = DEFAULT_R_RESISTANCE_MODEL,
                 nis_window: int = 200, nis_hold: int = 2000,
                 innovation_gate: float = DEFAULT_INNOVATION_GATE,
                 eps_L_xi_max: float = DEFAULT_EPS_L_XI_MAX, **kw: Any) -> None:
        adapt = tuple(adapt)
        unknown = [a for a in adapt if a not in ADAPTABLE]
        if unknown or len(set(adapt)) != len(adapt):
            raise ValueError(f"adapt: choose among {ADAPTABLE} (each once), got {adapt}")
        if "dT" in adapt and ("dT_A" in adapt or "dT_M" in adapt):
            raise ValueError(f"adapt: dT (common offset) or dT_A / dT_M, not both: {adapt}")
        self.adapt = tuple(a for a in ADAPTABLE if a in adapt)
        self.use_resistance = bool(use_resistance)
        self.r_resistance_model = _check_number("r_resistance_model", r_resistance_model)
        if self.r_resistance_model < 0.0:
            raise ValueError("r_resistance_model: must be >= 0")
        q_a = dict(DEFAULT_Q_ADAPT, **dict(q_adapt or {}))
        p_a = dict(DEFAULT_P0_ADAPT, **dict(p0_adapt or {}))
        b_a = dict(DEFAULT_BOUNDS, **dict(adapt_bounds or {}))
        for name, d in (("q_adapt", q_a), ("p0_adapt", p_a)):
            if set(d) - set(ADAPTABLE) or any(not (float(v) >= 0.0) for v in d.values()):
                raise ValueError(f"{name}: names among {ADAPTABLE}, variances >= 0")
        for a, (lo, hi) in b_a.items():
            if not lo < 0.0 < hi:
                raise ValueError(f"adapt_bounds[{a}]: need low < 0 < high, got {(lo, hi)}")
        self.innovation_gate = float(innovation_gate)
        self.eps_L_xi_max = float(eps_L_xi_max)
        if not self.innovation_gate > 0.0 or not 0.0 <= self.eps_L_xi_max <= 1.0:
            raise ValueError("innovation_gate: > 0 (inf: off); eps_L_xi_max: in [0, 1]")
        self._observable: dict[str, bool] = {}
        self.monitors = {"strain": NisMonitor("strain", nis_window, nis_hold),
                         "resistance": NisMonitor("resistance", nis_window, nis_hold)}
        self._pending_r = (math.nan, math.nan)
        self._r_result = (math.nan, math.nan, math.nan)
        self.idx: dict[str, int] = {}
        super().__init__(*args, **kw)
        # augment the state: the corrections after the base states (identity dynamics)
        n0 = self.n
        self.n0 = n0
        self.idx = {a: n0 + i for i, a in enumerate(self.adapt)}
        n = n0 + len(self.adapt)
        self.bounds = {a: tuple(map(float, b_a[a])) for a in self.adapt}
        self.dT_index = self.idx.get("dT")  # the base kinetics run at T1 - dT
        self.Tinf_index = self.idx.get("T_inf")  # the ambient is t_inf + dTi
        self.c2_index = self.idx.get("c2")  # the coating's m2 c2 (1 + k_c2)
        self.P_in_index = self.idx.get("P_in")  # the Joule heat (1 + k_P) V^2/R_el
        if "dT_A" in self.idx or "dT_M" in self.idx:
            # one offset per law: the austenite law at T1 - dT_A, the martensite laws
            # (zones b and c) at T1 - dT_M
            iA, iM = self.idx.get("dT_A"), self.idx.get("dT_M")
            self.dT_law_index = {k: i for k, i in ((ZONE_AUSTENITE, iA),
                                                   (ZONE_STRESS_MARTENSITE, iM),
                                                   (ZONE_THERMAL_MARTENSITE, iM))
                                 if i is not None}
        self._var_cap = {a: float(p_a[a]) for a in self.adapt}

        def grow(m: np.ndarray, diag: Mapping) -> np.ndarray:
            out = np.zeros((n, n))
            out[:n0, :n0] = m
            for a, i in self.idx.items():
                out[i, i] = float(diag[a])
            return out

        self.Q = grow(self.Q, q_a)
        self.Q_none = grow(self.Q_none, q_a)
        self._P0 = grow(self._P0, p_a)
        # eps_L: released after the initial rest along the direction the rest cannot see
        self._q_eps = float(q_a["eps_L"])
        self._p0_eps = float(p_a["eps_L"])
        j = self.idx.get("T_inf")
        if j is not None:
            # the wire starts at the (unknown) ambient: T1 = T2 = t_inf + dTi at rest
            v = float(p_a["T_inf"])
            for a in (I_T1, I_T2, j):
                for b in (I_T1, I_T2, j):
                    self._P0[a, b] += v if a != j or b != j else 0.0
        if "eps_L" in self.idx:  # (a tiny variance keeps P positive definite)
            i = self.idx["eps_L"]
            self._P0[i, i] = _HELD_VARIANCE
        self.n = n
        self._I = np.eye(n)
        self._kf = ExtendedKalmanFilter(dim_x=n, dim_z=1)
        self._kf.R = np.array([[self.R]])
        self.reset()

    def reset(self, sigma0: float | None = None, h0: float | None = None) -> None:
        """:meth:`StateEstimator.reset`; the corrections back to 0, the monitors cleared,
        the eps_L correction held until the end of the initial rest."""
        for name, m in list(self.monitors.items()):
            self.monitors[name] = NisMonitor(m.name, m.window, m.hold)
        self.eps_L_released = False
        self._v_eps: np.ndarray | None = None
        self._observable = {a: False for a in self.adapt}
        i = self.idx.get("eps_L")
        if i is not None:
            self.Q[i, i] = self.Q_none[i, i] = 0.0
        super().reset(sigma0, h0)

    def _release_eps_L(self) -> None:
        """End of the initial rest: give d_eps_L its prior ``p0_adapt['eps_L']`` along the
        direction the rest strain cannot see. At rest the strain depends on sigma and
        d_eps_L only through sigma/D + d_eps_L xi_s, so the conditioning pins that sum; a
        prior on d_eps_L from the start would split the initial sigma error between the
        two by their prior variances (a wrong correction on a nominal wire). Released
        along v = e_eps - (d eps/d eps_L)/(d eps/d sigma) e_sigma = e_eps - xi_s D e_sigma,
        the sum stays what the conditioning found and the actuation decides the split."""
        self.eps_L_released = True
        i = self.idx["eps_L"]
        x = self._kf.x
        p = self.params
        # the direction the rest could not see (the state is still the rest's here)
        s = float(x[I_S])
        xs, xt = rest_fractions(p, s)
        rest = Memory.at(p, self.t_inf, s, xs, xt, rest_strain(p, s, xs, xt))
        _, de_ds, _, _, _ = strain_partials(p, s, self.t_inf, xs, xt, rest)
        v = np.zeros(self.n)
        v[i] = 1.0
        v[I_S] = -xs / de_ds
        self._kf.P = self._kf.P + self._p0_eps * np.outer(v, v)
        self.Q[i, i] = self.Q_none[i, i] = self._q_eps
        self._v_eps = v

    # ---- the corrected measurement model ---------------------------------------------
    def _corr(self, x: Sequence[float], name: str) -> float:
        i = self.idx.get(name)
        return 0.0 if i is None else float(x[i])

    def measurement(self, x: Sequence[float], mem: Memory) -> tuple[float, np.ndarray]:
        """Strain channel: the base y = eps(x) (+ noise state) plus d_eps_L xi_s."""
        y, H = super().measurement(x, mem)
        i = self.idx.get("eps_L")
        if i is not None:
            c = float(x[i])
            xs = float(x[I_XS])
            y += c * xs
            H[0, I_XS] += c
            H[0, i] = xs
        return y, H

    def resistance_measurement(self, x: Sequence[float],
                               mem: Memory) -> tuple[float, np.ndarray]:
        """Resistance channel: R = (1 + k_rho) R_el(eps + d_eps_L xi_s, xi) [ohm] and its
        exact Jacobian (1 x N) (module docstring)."""
        p = self.params
        T1, xs, xt, s = float(x[I_T1]), float(x[I_XS]), float(x[I_XT]), float(x[I_S])
        eps, de_ds, de_dT, de_dxs, de_dxt = strain_partials(p, s, T1, xs, xt, mem)
        c = self._corr(x, "eps_L")
        k = self._corr(x, "rho")
        eps_c = eps + c * xs
        r, dr_de, dr_dxi = resistance_partials(p, eps_c, xs + xt)
        g = 1.0 + k
        H = np.zeros((1, self.n))
        H[0, I_T1] = g * dr_de * de_dT
        H[0, I_XS] = g * (dr_de * (de_dxs + c) + dr_dxi)
        H[0, I_XT] = g * (dr_de * de_dxt + dr_dxi)
        H[0, I_S] = g * dr_de * de_ds
        if "eps_L" in self.idx:
            H[0, self.idx["eps_L"]] = g * dr_de * xs
        if "rho" in self.idx:
            H[0, self.idx["rho"]] = r
        return g * r, H

    def outputs(self, x: Sequence[float], mem: Memory) -> tuple[list[float], np.ndarray]:
        """The nine reported quantities with the corrections applied (strain eps_c =
        eps + d_eps_L xi_s, r_el = (1 + k_rho) R_el(eps_c, xi)) and their exact Jacobian."""
        vals, G = super().outputs(x, mem)
        if not self.idx:
            return vals, G
        p = self.params
        xs = float(x[I_XS])
        c = self._corr(x, "eps_L")
        k = self._corr(x, "rho")
        i = self.idx.get("eps_L")
        if i is not None:
            vals[5] += c * xs
            G[5, I_XS] += c
            G[5, i] = xs
        r, dr_de, dr_dxi = resistance_partials(p, vals[5], vals[4])
        g = 1.0 + k
        G[6] = g * dr_de * G[5]
        G[6, I_XS] += g * dr_dxi
        G[6, I_XT] += g * dr_dxi
        vals[6] = g * r
        j = self.idx.get("rho")
        if j is not None:
            G[6, j] = r
        return vals, G

    # ---- the filter ------------------------------------------------------------------
    def step(self, voltage: float, strain_measured: float, zone: int | None = None,
             resistance: float = math.nan,
             resistance_variance: float = math.nan) -> AdaptiveEstimate:
        """One tick of :meth:`StateEstimator.step` with an optional resistance sample
        [ohm] and its variance [ohm^2] (NaN: none; ignored unless ``use_resistance``)."""
        r = float(resistance)
        v = float(resistance_variance)
        ok = (self.use_resistance and math.isfinite(r) and r > 0.0 and math.isfinite(v)
              and v >= 0.0)
        self._pending_r = (r, v) if ok else (math.nan, math.nan)
        try:
            return super().step(voltage, strain_measured, zone)
        finally:
            self._pending_r = (math.nan, math.nan)

    def _predict(self, voltage: float, zone: int | None) -> None:
        """:meth:`StateEstimator._predict`, then which corrections this tick's update may
        move (observability gates, module docstring) and the variance caps."""
        super()._predict(voltage, zone)
        kf = self._kf
        obs = self._observable
        F = kf.F
        # a law moves a fraction on this step: T1 is tied to xi by the kinetics
        moving = bool(F[I_XS, I_T1] != 0.0 or F[I_XT, I_T1] != 0.0)
        if "dT" in obs:
            obs["dT"] = moving
        if "T_inf" in obs:
            obs["T_inf"] = moving
        for a in ("c2", "P_in"):  # the thermal scales: while T1 is tied to xi
            if a in obs:
                obs[a] = moving
        if "dT_A" in obs or "dT_M" in obs:
            # each law's offset only while that law moves a fraction (heating through
            # the austenite window / cooling through zone b or c)
            heating = KINETICS[self.prediction_zone] == ZONE_AUSTENITE
            if "dT_A" in obs:
                obs["dT_A"] = moving and heating
            if "dT_M" in obs:
                obs["dT_M"] = moving and not heating
        if "eps_L" in obs:
            x = kf.x
            obs["eps_L"] = moving and float(x[I_XS]) + float(x[I_XT]) <= self.eps_L_xi_max
        if "rho" in obs:
            obs["rho"] = True
        P = kf.P
        for a, j in self.idx.items():
            cap = self._var_cap[a]
            if P[j, j] > cap:
                f = math.sqrt(cap / P[j, j])
                P[j, :] *= f
                P[:, j] *= f

    def _gate(self, K: np.ndarray, nis: float, channel: str) -> np.ndarray:
        """The gain with the corrections' entries zeroed where they are not observable
        on this tick, and all of them when the innovation is an outlier (``nis`` above
        ``innovation_gate``): the Schmidt ("consider") update, P stays consistent
        through the Joseph form."""
        if not self.idx:
            return K
        out = not nis <= self.innovation_gate
        off = [a for a in self.idx if out or not self._observable.get(a, False)]
        if not off:
            return K
        K = K.copy()
        for a in off:
            j = self.idx[a]
            if a == "eps_L" and self._v_eps is not None:
                # drop the update along the released direction v (the rest-unseen
                # split of sigma and d_eps_L), not only its eps_L entry: sigma keeps
                # the rest's sum until the split is observable
                K -= K[j] * self._v_eps
            K[j] = 0.0
        return K

    def _update(self, y: float) -> tuple[float, float]:
        if (not self.eps_L_released and "eps_L" in self.idx
                and not self.at_initial_rest):
            self._release_eps_L()
        innov, S = super()._update(y)
        r_m, r_var = self._pending_r
        if math.isfinite(r_m):
            kf = self._kf
            r_pred, H = self.resistance_measurement(kf.x, self.memory)
            R = r_var + self.r_resistance_model
            P = kf.P
            PHt = P @ H[0]
            S_r = float(H[0] @ PHt) + R
            d = r_m - r_pred
            K = self._gate(PHt / S_r, d * d / S_r, "resistance")
            kf.x = kf.x + K * d
            A = self._I - K[:, None] * H
            kf.P = A @ P @ A.T + (K[:, None] * K) * R
            self._r_result = (d, S_r, d * d / S_r)
        else:
            self._r_result = (math.nan, math.nan, math.nan)
        return innov, S

    def _guard(self) -> None:
        """The bounds of the corrections as a projection (:meth:`_constrain`, as the
        fractions' bounds): a plain clamp would leave the states correlated with the
        correction where the update pushed them (the correction pinned at its bound while
        sigma and T1 take the rest of every update: the runaway seen on eps_L +3 % and
        rho_M +5 %). Then the base guard, then a clamp of what rounding leaves."""
        for a, i in self.idx.items():
            lo, hi = self.bounds[a]
            v = float(self._kf.x[i])
            if v > hi or v < lo:
                self._constrain((i,), hi if v > hi else lo, _BOUND_R)
        super()._guard()
        x = self._kf.x
        for a, i in self.idx.items():
            lo, hi = self.bounds[a]
            x[i] = min(max(float(x[i]), lo), hi)

    _estimate_type = AdaptiveEstimate

    def _estimate_extras(self, nis: float, stale: bool) -> dict[str, Any]:
        """The issue-14 fields of :class:`AdaptiveEstimate` (base fields: the filter's)."""
        d, S_r, nis_r = self._r_result if not stale else (math.nan,) * 3
        self._r_result = (math.nan, math.nan, math.nan)
        if stale:
            mism = tuple(ch for ch, m in self.monitors.items() if m.alarm)
        else:
            ms = self.monitors["strain"].add(nis)
            mr = self.monitors["resistance"].add(nis_r)
            mism = ("strain",) * ms + ("resistance",) * mr
        extra: dict[str, Any] = {"nis_strain": nis, "nis_resistance": nis_r,
                                 "innovation_resistance": d,
                                 "innovation_variance_resistance": S_r, "mismatch": mism}
        if self.idx:
            x, P = self._kf.x, self._kf.P
            for a, i in self.idx.items():  # AdaptiveEstimate's <name>_correction[_std]
                if i < len(x):
                    key = f"{a}_correction"
                    extra[key] = float(x[i])
                    extra[key + "_std"] = math.sqrt(max(float(P[i, i]), 0.0))
        return extra

    def _snapshot(self):
        i = self.idx.get("eps_L")
        q = (self.Q[i, i], self.Q_none[i, i]) if i is not None else None
        return (super()._snapshot(), [(m.outside_run, m.alarm) for m in
                                      self.monitors.values()], self.eps_L_released, q,
                dict(self._observable), self._v_eps)

    def _restore(self, snap) -> None:
        base, mons, self.eps_L_released, q, self._observable, self._v_eps = snap
        if q is not None:
            i = self.idx["eps_L"]
            self.Q[i, i], self.Q_none[i, i] = q
        super()._restore(base)
        for m, (run, alarm) in zip(self.monitors.values(), mons):
            m.outside_run, m.alarm = run, alarm

    def mismatch_reasons(self) -> list[str]:
        """One sentence per channel in alarm (for /diagnostics)."""
        return [m.reason(self.dt) for m in self.monitors.values() if m.alarm]


__all__ = ["ADAPTABLE", "AdaptiveEstimate", "AdaptiveEstimator", "NisMonitor",
           "chi2_mean_bounds"]
