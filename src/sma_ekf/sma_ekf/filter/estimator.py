"""The StateEstimator (EKF step, predict, Jacobians) and its Estimate. (Part of the
``sma_ekf.filter`` package.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from sma_plant.model import (
    DEFAULT_MEMORY,
    FRACTION_CHANGE_TOL,
    MEMORY_RETURN_POINT_CROSSING,
    NOISE_CUTOFF_HZ,
    NOISE_VARIANCE,
    REACH_TOL,
    RETURN_POINT_RULES,
    ZONE_AUSTENITE,
    ZONE_NONE,
    ZONE_STRESS_MARTENSITE,
    LawMemory,
    Memory,
    Parameters,
    check_memory,
    forward_fractions,
    fractions,
    heat_flows,
    law_drivers,
    lowpass_alpha,
    resistance_partials,
    rest_fractions,
    rest_strain,
    strain_partials,
)

from sma_ekf.filter.zones import EST_ZONES, EST_ZONE_NONE, KINETICS, estimator_zone
from sma_ekf.filter.state import (
    DEFAULT_P0,
    DEFAULT_Q,
    DEFAULT_Q_NONE,
    DEFAULT_R_WHITE,
    DEFAULT_UNDERWEIGHTING,
    DEFAULT_UNDERWEIGHTING_RATIO,
    INTERNAL_STATE,
    I_H,
    I_N,
    I_S,
    I_T1,
    I_T2,
    I_XS,
    I_XT,
    REPORTED_STATE,
    _BOUND_R,
    _D2_STEP_S,
    _D2_STEP_T,
    _PD_CHECK_EVERY,
    _PROJECT_LOWER_BOUNDS,
    _REST_FD_STEP,
    _REST_FRACTION_FLOOR,
)

class EstimatorDivergence(RuntimeError):
    """A step produced a non-finite state or covariance; the previous estimate was kept."""


@dataclass(frozen=True, slots=True)
class Estimate:
    """One estimate (MODEL.md 8). T1, T2 [degC]; xi_s, xi_t, xi [fraction]; strain
    [fraction] (the estimated true strain, without the measurement noise); r_el [ohm];
    sigma [MPa]; h [W/(m^2 K)]; zone: the estimator zone of this posterior (0..3);
    prediction_zone: the zone used to predict to this tick; covariance: 9x9 in the order
    ``REPORTED_STATE``; innovation [strain] = measured - predicted (noise state
    included); innovation_variance S [strain^2]; nis = innovation^2 / S (NaN, with the
    innovation, when ``stale``: a predict-only step); tick: number of steps taken.
    """

    T1: float
    T2: float
    xi_s: float
    xi_t: float
    xi: float
    strain: float
    r_el: float
    sigma: float
    h: float
    zone: int
    prediction_zone: int
    covariance: np.ndarray
    innovation: float
    innovation_variance: float
    nis: float
    stale: bool
    tick: int

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (covariance as a nested list)."""
        d = {k: getattr(self, k) for k in self.__slots__}
        d["covariance"] = self.covariance.tolist()
        return d

    @property
    def std(self) -> dict[str, float]:
        """Standard deviations of the nine quantities (sqrt of the covariance diagonal)."""
        return {n: math.sqrt(max(v, 0.0)) for n, v in
                zip(REPORTED_STATE, np.diag(self.covariance))}


def _matrix(value: Any, defaults: Mapping[str, float], n: int, name: str) -> np.ndarray:
    """An n x n covariance from None (defaults), a mapping of state names to variances,
    a length-n diagonal, an n x n matrix or a flat length-n^2 array."""
    names = INTERNAL_STATE[:n]
    if value is None:
        return np.diag([float(defaults[k]) for k in names])
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ValueError(f"{name}: unknown state name(s) {unknown}; known: {names}")
        d = {k: float(defaults[k]) for k in names}
        d.update({k: float(v) for k, v in value.items()})
        m = np.diag([d[k] for k in names])
    else:
        a = np.asarray(value, dtype=float)
        if a.ndim == 1 and a.size == n:
            m = np.diag(a)
        elif a.size == n * n and a.ndim in (1, 2):
            m = a.reshape(n, n)
        else:
            raise ValueError(f"{name}: expected {n} (diagonal) or {n * n} (full) values in "
                             f"the order {names}, got shape {a.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: values must be finite")
    if not np.allclose(m, m.T, rtol=1e-12, atol=0.0):
        raise ValueError(f"{name}: must be symmetric")
    if np.any(np.diag(m) < 0.0) or np.min(np.linalg.eigvalsh(m)) < -1e-12 * max(
            1.0, float(np.max(np.abs(m)))):
        raise ValueError(f"{name}: must be positive semi-definite")
    return m


def _check_number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}: must be a finite number, got {value!r}")
    return v


def _fractions_moved(xs: float, xt: float, fr0: Sequence[float], fr: Sequence[float],
                     dT1: Sequence[float]) -> tuple[float, float, list[float], list[float]]:
    """xi_s, xi_t after T1 moved from the point of ``fr0`` to the point of ``fr`` (both
    :func:`sma_plant.model.fractions` of the zone's law: values, d/dT1, d/dsigma), as
    increments of the law on the state's fractions (MODEL.md section 8), and their gradient
    rows over (T1, T2, xi_s, xi_t, sigma, h, dT) through ``dT1``, the gradient of the new
    T1. dT is the offset of the transformation temperatures: the laws are evaluated at
    T1 - dT (:meth:`StateEstimator._transition`), so d/d(dT) adds -d/dT1 at both points."""
    rs = [fr[2] * g for g in dT1]
    rs[0] -= fr0[2]
    rs[2] += 1.0
    rs[4] += fr[4] - fr0[4]
    rs[6] += fr0[2] - fr[2]
    rt = [fr[3] * g for g in dT1]
    rt[0] -= fr0[3]
    rt[3] += 1.0
    rt[4] += fr[5] - fr0[5]
    rt[6] += fr0[3] - fr[3]
    return xs + (fr[0] - fr0[0]), xt + (fr[1] - fr0[1]), rs, rt


class StateEstimator:
    """Extended Kalman filter of the coated SMA wire (MODEL.md 8), see the module docstring.

    Arguments: ``params`` (model :class:`~sma_plant.model.Parameters`, thesis Table 4 by
    default); ``sigma0`` [MPa], ``h0`` [W/(m^2 K)] the initial estimates of the load and
    convection (the wire starts in the consistent rest state of MODEL.md 6 at ``t_inf``
    [degC] with that load); ``dt`` [s] the sample time; ``q``, ``p0``: process noise per
    step and initial covariance in the order ``INTERNAL_STATE`` (None: defaults; a
    mapping name -> variance overrides single diagonal entries; or a length-N diagonal,
    an N x N matrix or N^2 values, N = 7 with the noise state, 6 without); ``r`` the
    white measurement noise variance [strain^2] (default 1e-12 with the coloured noise
    state, else the noise variance); ``noise_variance`` [strain^2], ``noise_cutoff_hz``
    [Hz] the measurement noise model of MODEL.md 7 (``noise_cutoff_hz=None``: white
    noise, no noise state); ``discretisation`` ``'heun'`` or ``'euler'``;
    ``q`` applies in the transformation zones and for ``zone_noise_hold`` [s] after the
    last one, ``q_none`` (same forms) otherwise (see the tuning notes of the module);
    ``h_floor`` [W/(m^2 K)] the smallest h the estimate may take;
    ``use_filterpy_update``: run filterpy's general update instead of the scalar one;
    ``memory``: the memory rule of MODEL.md 6 on the estimate's own trajectory
    (``"return_point"``, default, the thesis's ``"zone_entry"``, or
    ``"return_point_crossing"``: the plant's rule of that name), see the module
    docstring; ``underweighting``, ``underweighting_ratio``: beta and the threshold of
    the measurement underweighting (:meth:`_underweighted_r`; beta 0 = the plain EKF
    update of the thesis).
    """

    def __init__(self, params: Parameters | None = None, sigma0: float = 200.0,
                 h0: float = 15.0, t_inf: float = 25.0, dt: float = 0.005,
                 q: Any = None, r: float | None = None, p0: Any = None,
                 noise_variance: float = NOISE_VARIANCE,
                 noise_cutoff_hz: float | None = NOISE_CUTOFF_HZ,
                 discretisation: str = "heun", q_none: Any = None,
                 h_floor: float = 0.5, use_filterpy_update: bool = False,
                 zone_noise_hold: float = 1.0, memory: str = DEFAULT_MEMORY,
                 underweighting: float = DEFAULT_UNDERWEIGHTING,
                 underweighting_ratio: float = DEFAULT_UNDERWEIGHTING_RATIO) -> None:
        self.params = params or Parameters.thesis()
        p = self.params
        self.memory_rule = check_memory(memory)
        self._rp = memory in RETURN_POINT_RULES
        if p.t_coat <= 0.0:
            raise ValueError("StateEstimator models the coated wire (t_coat > 0)")
        sigma0 = _check_number("sigma0", sigma0)
        h0 = _check_number("h0", h0)
        self.t_inf = _check_number("t_inf", t_inf)
        self.dt = _check_number("dt", dt)
        if self.dt <= 0.0:
            raise ValueError(f"dt: must be > 0, got {dt}")
        self.h_floor = _check_number("h_floor", h_floor)
        if self.h_floor <= 0.0:
            raise ValueError(f"h_floor: must be > 0, got {h_floor}")
        if h0 < self.h_floor:
            raise ValueError(f"h0: must be >= h_floor = {self.h_floor}, got {h0}")
        if discretisation not in ("heun", "euler"):
            raise ValueError(f"discretisation: 'heun' or 'euler', got {discretisation!r}")
        self.discretisation = discretisation
        self.use_filterpy_update = bool(use_filterpy_update)
        self.underweighting = _check_number("underweighting", underweighting)
        self.underweighting_ratio = _check_number("underweighting_ratio",
                                                  underweighting_ratio)
        if self.underweighting < 0.0 or self.underweighting_ratio < 0.0:
            raise ValueError("underweighting, underweighting_ratio: must be >= 0, got "
                             f"{underweighting}, {underweighting_ratio}")
        self.zone_noise_hold = _check_number("zone_noise_hold", zone_noise_hold)
        if self.zone_noise_hold < 0.0:
            raise ValueError("zone_noise_hold: must be >= 0")
        nv = _check_number("noise_variance", noise_variance)
        if nv < 0.0:
            raise ValueError("noise_variance: must be >= 0")
        self.noise_variance = nv
        self.coloured = noise_cutoff_hz is not None and nv > 0.0
        if self.coloured:
            fc = _check_number("noise_cutoff_hz", noise_cutoff_hz)
            if fc <= 0.0:
                raise ValueError("noise_cutoff_hz: must be > 0 (or None for white noise)")
            self.noise_cutoff_hz = fc
            alpha = lowpass_alpha(fc, self.dt)
            self.noise_pole = 1.0 - alpha
            self.noise_q = alpha * alpha * nv
            self.noise_stationary = alpha / (2.0 - alpha) * nv
        else:
            self.noise_cutoff_hz = None
            self.noise_pole = 0.0
            self.noise_q = 0.0
            self.noise_stationary = 0.0
        n = 7 if self.coloured else 6
        self.n = n
        self.Q = _matrix(q, DEFAULT_Q, n, "q")
        self.Q_none = _matrix(q_none, DEFAULT_Q_NONE, n, "q_none")
        P0 = _matrix(p0, DEFAULT_P0, n, "p0")
        if self.coloured:
            if q is None or (isinstance(q, Mapping) and "noise" not in q):
                self.Q[I_N, I_N] = self.noise_q
            if q_none is None or (isinstance(q_none, Mapping) and "noise" not in q_none):
                self.Q_none[I_N, I_N] = self.noise_q
            if p0 is None or (isinstance(p0, Mapping) and "noise" not in p0):
                P0[I_N, I_N] = self.noise_stationary
        if r is None:
            r = DEFAULT_R_WHITE if self.coloured else max(nv, DEFAULT_R_WHITE)
        self.R = _check_number("r", r)
        if self.R <= 0.0:
            raise ValueError("r: must be > 0")
        # constants of the model used in the Jacobian
        self._inv_rt1 = 1.0 / p.R_t1
        self._sigma0 = sigma0
        self._h0 = h0
        self._P0 = P0
        self._kf = ExtendedKalmanFilter(dim_x=n, dim_z=1)
        self._kf.R = np.array([[self.R]])
        self._I = np.eye(n)
        #: index of the transformation-temperature offset state (issue 14: set by
        #: sma_ekf.filter.adaptive when it estimates one; None: no offset)
        self.dT_index: int | None = None
        #: or one offset per kinetic law (issue 14, dT_A / dT_M): plant zone code of the
        #: law (``KINETICS[zone]``) -> state index; the austenite law's offset shifts A_S
        #: and A_F, the martensite laws' M_S and M_F (None: the common ``dT_index``)
        self.dT_law_index: dict[int, int] | None = None
        #: index of the ambient-temperature offset state (issue 14; None: t_inf exact)
        self.Tinf_index: int | None = None
        #: index of the relative correction k_c2 of the coating's heat capacity
        #: (m2 c2 (1 + k_c2); issue 14; None: m2 c2 exact)
        self.c2_index: int | None = None
        #: index of the relative correction k_P of the Joule heat the wire takes up
        #: (P_in (1 + k_P); issue 14; None: P_in exact)
        self.P_in_index: int | None = None
        self.reset()

    # ---- set-up ------------------------------------------------------------------------
    def reset(self, sigma0: float | None = None, h0: float | None = None) -> None:
        """Back to the initial rest state (optionally with new sigma0 [MPa], h0)."""
        p = self.params
        if sigma0 is not None:
            self._sigma0 = _check_number("sigma0", sigma0)
        if h0 is not None:
            h0 = _check_number("h0", h0)
            if h0 < self.h_floor:
                raise ValueError(f"h0: must be >= h_floor = {self.h_floor}, got {h0}")
            self._h0 = h0
        s0 = self._sigma0
        xs, xt = rest_fractions(p, s0)
        eps = rest_strain(p, s0, xs, xt)
        x = np.zeros(self.n)
        x[I_T1] = x[I_T2] = self.t_inf
        x[I_XS], x[I_XT] = xs, xt
        x[I_S] = s0
        x[I_H] = self._h0
        self.memory = Memory.at(p, self.t_inf, s0, xs, xt, eps)
        self.kin_memory = self.memory  # the kinetics' anchor (zone-entry rule), T1 - dT
        self.laws = LawMemory(crossing=self.memory_rule == MEMORY_RETURN_POINT_CROSSING)
        #: (T1, sigma) of the estimate at the start of the previous prediction
        #: (return_point_crossing: a law entered across its window's start)
        self._before: tuple[float, float] | None = None
        self._kf.x = x
        self._kf.P = self._P0.copy()
        self.prediction_zone = EST_ZONE_NONE
        self.last_voltage = 0.0
        self.tick = 0
        self._last_transforming_tick: int | None = None
        self._project_rest()
        self.estimate = self._make_estimate(math.nan, math.nan, math.nan, stale=True)

    @property
    def x(self) -> np.ndarray:
        """The internal state (a copy), order ``INTERNAL_STATE``."""
        return self._kf.x.copy()

    @property
    def P(self) -> np.ndarray:
        """The internal covariance (a copy)."""
        return self._kf.P.copy()

    # ---- model pieces ------------------------------------------------------------------
    def _rates(self, V: float, T1: float, T2: float, xs: float, xt: float, s: float,
               h: float, kz: int, mem: Memory, kin: Memory, fr: tuple | None,
               dT: float = 0.0, dTi: float = 0.0, kc2: float | None = None,
               kP: float | None = None):
        """Continuous rates (dT1/dt, dT2/dt) [degC/s] of MODEL.md 3 with the exact latent
        heat and dsigma/dt = 0, and their gradients over (T1, T2, xi_s, xi_t, sigma, h, dT,
        dTi, k_c2, k_P).

        ``kc2`` [1] (None: exact): the relative error of the coating's heat capacity, the
        T2 equation's m2 c2 taken as m2 c2 (1 + kc2) (issue 14); ``kP`` [1] (None: exact):
        the relative error of the Joule heat, P_in = (1 + kP) V^2/R_el in the T1 equation
        (a resistivity or voltage error seen by the heat balance; issue 14).

        ``dTi`` [degC]: the offset of the ambient (the plant's T_inf minus ``t_inf``;
        issue 14): the heat lost to the ambient is (T2 - t_inf - dTi)/R_t2(h).

        ``dT`` [degC]: the offset of the transformation temperatures (A_S, A_F, M_S, M_F
        all + dT; issue 14): the kinetics are the plant's functions at T1 - dT (every
        law and zone condition depends on T1 only through T1 - A_S, T1 - M_S, ...), the
        heat flows at T1.

        ``mem``: the constitutive law's reference; ``kin``: the kinetics law's anchor (the
        same Memory on the zone-entry rule); ``kz``: the law whose latent heat applies
        (ZONE_NONE where none does). ``fr``: the fractions tuple at (T1, sigma) if already
        computed (zone != none).
        """
        p = self.params
        eps, de_ds, de_dT, de_dxs, de_dxt = strain_partials(p, s, T1, xs, xt, mem)
        r, dr_de, dr_dxi = resistance_partials(p, eps, xs + xt)
        t_inf = self.t_inf + dTi
        p_in, q12, q_amb = heat_flows(p, V, T1, T2, r, h, t_inf, True)
        dpin_dr = -V * V / (r * r)
        p_raw = 0.0  # d(P_in)/d(kP)
        if kP is not None:
            p_raw = p_in
            p_in = (1.0 + kP) * p_in
            dpin_dr = (1.0 + kP) * dpin_dr
        num = p_in - q12
        inv_rt1 = self._inv_rt1
        dn_dT1 = dpin_dr * dr_de * de_dT - inv_rt1
        dn_dxs = dpin_dr * (dr_de * de_dxs + dr_dxi)
        dn_dxt = dpin_dr * (dr_de * de_dxt + dr_dxi)
        dn_ds = dpin_dr * dr_de * de_ds
        if kz == ZONE_NONE:
            C = p.m1c1
            k = num / C
            inv = 1.0 / C
            gk = (dn_dT1 * inv, inv_rt1 * inv, dn_dxs * inv, dn_dxt * inv, dn_ds * inv, 0.0,
                  0.0, 0.0, 0.0, p_raw * inv)
        else:
            th = T1 - dT
            if fr is None:
                fr = fractions(p, kz, th, s, kin)
            m1lh = p.m1Lh
            C = p.m1c1 - m1lh * (fr[2] + fr[3])
            k = num / C
            # second derivatives of xi: central differences of the exact first ones
            hT = _D2_STEP_T
            fp = fractions(p, kz, th + hT, s, kin)
            fm = fractions(p, kz, th - hT, s, kin)
            da_dT = ((fp[2] + fp[3]) - (fm[2] + fm[3])) / (2.0 * hT)
            hS = _D2_STEP_S
            fp = fractions(p, kz, th, s + hS, kin)
            fm = fractions(p, kz, th, s - hS, kin)
            da_ds = ((fp[2] + fp[3]) - (fm[2] + fm[3])) / (2.0 * hS)
            inv = 1.0 / C
            # dC/dx = -m1 L_h da/dx ; dk/dx = (dnum/dx - k dC/dx) / C
            gk = ((dn_dT1 + k * m1lh * da_dT) * inv, inv_rt1 * inv, dn_dxs * inv,
                  dn_dxt * inv, (dn_ds + k * m1lh * da_ds) * inv, 0.0,
                  -(k * m1lh * da_dT) * inv, 0.0, 0.0, p_raw * inv)
        m2c2 = p.m2c2
        if kc2 is not None:
            m2c2 = m2c2 * (1.0 + kc2)
        rt2 = p.R_t2(h)
        dT2 = (q12 - q_amb) / m2c2
        # d(dT2)/d(kc2) = -dT2 / (1 + kc2)
        dl_dc2 = 0.0 if kc2 is None else -dT2 / (1.0 + kc2)
        # d(1/R_t2)/dh = 1/(h R_t2(h)) for R_t2 = 1/(2 pi a2 h L0) (MODEL.md 3)
        gl = (inv_rt1 / m2c2, -(inv_rt1 + 1.0 / rt2) / m2c2, 0.0, 0.0, 0.0,
              -(T2 - t_inf) / (h * rt2) / m2c2, 0.0, 1.0 / (rt2 * m2c2), dl_dc2, 0.0)
        return k, dT2, gk, gl, num

    def transition(self, x: Sequence[float], voltage: float, zone: int, mem: Memory,
                   anchor: Memory | None = None, reach: tuple[float, float] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
        """The discrete model f: state at tick k from the state ``x`` at k-1, the voltage
        [V] held over the step and the estimator ``zone`` (0..3) with its memory; returns
        (x_next, F = df/dx) (analytic Jacobian). No process noise, no clamping.

        ``mem`` is the constitutive law's reference (and, on the zone-entry rule, the
        law's anchor unless ``anchor`` is given). On the return-point rule (MODEL.md 6, 8)
        ``anchor`` is the law's own anchor and ``reach`` its reach
        (:func:`sma_plant.model.forward_fractions`): the law moves the fractions by its
        increment over the step, forward only. With a transformation-temperature offset
        state (:attr:`dT_index`, issue 14) the kinetics run at T1 - dT and the anchors
        are in that shifted temperature (:meth:`_rates`)."""
        return self._transition(x, voltage, zone, mem, anchor, reach)[:2]

    def _transition(self, x: Sequence[float], voltage: float, zone: int, mem: Memory,
                    anchor: Memory | None, reach: tuple[float, float] | None):
        """:meth:`transition`, plus the law's new reach and whether it changed a fraction
        (by more than FRACTION_CHANGE_TOL)."""
        p = self.params
        dt = self.dt
        kz = KINETICS[zone]
        xn = np.array(x, dtype=float)
        T1, T2, xs, xt, s, h = xn[:6].tolist()
        idT = self._offset_index(kz)
        dT = 0.0 if idT is None else float(xn[idT])
        iTi = self.Tinf_index
        dTi = 0.0 if iTi is None else float(xn[iTi])
        ic2, iP = self.c2_index, self.P_in_index
        kc2 = None if ic2 is None else float(xn[ic2])
        kP = None if iP is None else float(xn[iP])
        # the correction columns: state index and position in the gradients (6: the
        # offset of this law, 7: the ambient offset, 8: k_c2, 9: k_P)
        extra = [(c, g) for c, g in ((idT, 6), (iTi, 7), (ic2, 8), (iP, 9)) if c is not None]
        V = float(voltage)
        F = self._I.copy()
        rp = reach is not None and kz != ZONE_NONE
        kin = anchor if anchor is not None and kz != ZONE_NONE else mem
        # kz_k: the law whose latent heat enters a rate (none where forward-only holds it)
        kz1 = kz
        if kz == ZONE_NONE:
            fr0 = None
        elif rp:
            # the law at max(driver, reach): its value and (gated) derivatives at the start
            x0 = law_drivers(p, kz, T1 - dT, s)[0]
            r0 = max(reach[0], x0)
            fr0 = forward_fractions(p, kz, T1 - dT, s, kin, reach)[0]
            if x0 < reach[0] - REACH_TOL:
                kz1 = ZONE_NONE
            reach0 = (r0, reach[1])
        else:
            fr0 = fractions(p, kz, T1 - dT, s, kin)
        k1, l1, gk1, gl1, _ = self._rates(V, T1, T2, xs, xt, s, h, kz1, mem, kin, fr0, dT,
                                          dTi, kc2, kP)
        if self.discretisation == "euler":
            T1n = T1 + dt * k1
            T2n = T2 + dt * l1
            dT1n = [dt * g for g in gk1]
            dT1n[0] += 1.0
            dT2n = [dt * g for g in gl1]
            dT2n[1] += 1.0
        else:
            T1p = T1 + dt * k1
            T2p = T2 + dt * l1
            # gradients of the predicted point (rows over T1, T2, xs, xt, s, h)
            dT1p = [dt * g for g in gk1]
            dT1p[0] += 1.0
            dT2p = [dt * g for g in gl1]
            dT2p[1] += 1.0
            kz2 = kz
            if kz == ZONE_NONE:
                frp = None
            elif rp:
                frp, _, ahead = forward_fractions(p, kz, T1p - dT, s, kin, reach0)
                if frp[2] == 0.0 and frp[3] == 0.0 and frp[4] == 0.0 and frp[5] == 0.0:
                    kz2 = ZONE_NONE
                if not ahead:
                    frp = fr0  # behind its reach: no increment
            else:
                frp = fractions(p, kz, T1p - dT, s, kin)
            if frp is None or frp is fr0:
                xs_p, xt_p = xs, xt
                dxsp = (0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
                dxtp = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            else:
                xs_p, xt_p, dxsp, dxtp = _fractions_moved(xs, xt, fr0, frp, dT1p)
            k2, l2, gk2, gl2, _ = self._rates(V, T1p, T2p, xs_p, xt_p, s, h, kz2, mem, kin,
                                              frp, dT, dTi, kc2, kP)
            half = 0.5 * dt
            T1n = T1 + half * (k1 + k2)
            T2n = T2 + half * (l1 + l2)
            # chain rule through the predicted point (its sigma, h, dT, dTi, k_c2, k_P are
            # the state's)
            ng = max([7] + [g + 1 for _c, g in extra])
            dT1n = [0.0] * ng
            dT2n = [0.0] * ng
            for j in range(ng):
                dk2 = (gk2[0] * dT1p[j] + gk2[1] * dT2p[j] + gk2[2] * dxsp[j]
                       + gk2[3] * dxtp[j])
                dl2 = (gl2[0] * dT1p[j] + gl2[1] * dT2p[j] + gl2[2] * dxsp[j]
                       + gl2[3] * dxtp[j])
                if j == 4:
                    dk2 += gk2[4]
                    dl2 += gl2[4]
                elif j == 5:
                    dk2 += gk2[5]
                    dl2 += gl2[5]
                elif j == 6:
                    dk2 += gk2[6]
                elif j == 7:
                    dl2 += gl2[7]
                elif j == 8:
                    dl2 += gl2[8]
                elif j == 9:
                    dk2 += gk2[9]
                dT1n[j] = half * (gk1[j] + dk2)
                dT2n[j] = half * (gl1[j] + dl2)
            dT1n[0] += 1.0
            dT2n[1] += 1.0
        xn[I_T1] = T1n
        xn[I_T2] = T2n
        F[I_T1, :6] = dT1n[:6]
        F[I_T2, :6] = dT2n[:6]
        for c, g in extra:
            F[I_T1, c] = dT1n[g]
            F[I_T2, c] = dT2n[g]
        changed = False
        reach_n = reach
        if kz != ZONE_NONE:
            if rp:
                frn, reach_n, ahead = forward_fractions(p, kz, T1n - dT, s, kin, reach0)
            else:
                frn, ahead = fractions(p, kz, T1n - dT, s, kin), True
            if ahead:
                xn[I_XS], xn[I_XT], rs, rt = _fractions_moved(xs, xt, fr0, frn, dT1n)
                F[I_XS, :6] = rs[:6]
                F[I_XT, :6] = rt[:6]
                for c, g in extra:
                    F[I_XS, c] = rs[g]
                    F[I_XT, c] = rt[g]
                changed = abs(xn[I_XS] - xs) + abs(xn[I_XT] - xt) > FRACTION_CHANGE_TOL
        if self.coloured:
            xn[I_N] = self.noise_pole * x[I_N]
            F[I_N, I_N] = self.noise_pole
        return xn, F, reach_n, changed

    def measurement(self, x: Sequence[float], mem: Memory) -> tuple[float, np.ndarray]:
        """Predicted measurement y = eps(x) (+ the noise state) and its Jacobian H (1 x N)."""
        p = self.params
        eps, de_ds, de_dT, de_dxs, de_dxt = strain_partials(p, float(x[I_S]), float(x[I_T1]),
                                                            float(x[I_XS]), float(x[I_XT]), mem)
        H = np.zeros((1, self.n))
        H[0, I_T1] = de_dT
        H[0, I_XS] = de_dxs
        H[0, I_XT] = de_dxt
        H[0, I_S] = de_ds
        y = eps
        if self.coloured:
            H[0, I_N] = 1.0
            y = eps + float(x[I_N])
        return y, H

    def outputs(self, x: Sequence[float], mem: Memory) -> tuple[list[float], np.ndarray]:
        """The nine reported quantities of the state ``x`` and their Jacobian G (9 x N)."""
        p = self.params
        T1, T2, xs, xt, s, h = np.asarray(x, dtype=float)[:6].tolist()
        eps, de_ds, de_dT, de_dxs, de_dxt = strain_partials(p, s, T1, xs, xt, mem)
        r, dr_de, dr_dxi = resistance_partials(p, eps, xs + xt)
        G = np.zeros((9, self.n))
        G[0, I_T1] = 1.0
        G[1, I_T2] = 1.0
        G[2, I_XS] = 1.0
        G[3, I_XT] = 1.0
        G[4, I_XS] = G[4, I_XT] = 1.0
        G[5, I_T1] = de_dT
        G[5, I_XS] = de_dxs
        G[5, I_XT] = de_dxt
        G[5, I_S] = de_ds
        G[6, I_T1] = dr_de * de_dT
        G[6, I_XS] = dr_de * de_dxs + dr_dxi
        G[6, I_XT] = dr_de * de_dxt + dr_dxi
        G[6, I_S] = dr_de * de_ds
        G[7, I_S] = 1.0
        G[8, I_H] = 1.0
        return [T1, T2, xs, xt, xs + xt, eps, r, s, h], G

    def own_zone(self, x: Sequence[float] | None = None, voltage: float | None = None,
                 mem: Memory | None = None) -> int:
        """The estimator's own zone choice (module docstring) for the state ``x`` (default:
        the current posterior) with ``voltage`` held (default: the last voltage)."""
        if x is None:
            x = self._kf.x
        if voltage is None:
            voltage = self.last_voltage
        if mem is None:
            mem = self.memory
        return self._zone_of(self.outputs(x, mem)[0], voltage, *self._zone_offsets(x),
                             heat=self._heat_scale(x))

    def _offset_index(self, law: int) -> int | None:
        """State index of the transformation-temperature offset of the kinetic ``law``
        (plant zone code): the common ``dT_index``, or the law's own with
        ``dT_law_index`` (None: no offset, also for ZONE_NONE)."""
        if self.dT_law_index is None:
            return self.dT_index
        return self.dT_law_index.get(law)

    def _offset(self, x: Sequence[float], law: int | None = None) -> float:
        """The transformation-temperature offset [degC] of the kinetic ``law`` (plant zone
        code; None: the common one) in the state ``x`` (0 without an offset state)."""
        i = self.dT_index if law is None else self._offset_index(law)
        return 0.0 if i is None else float(x[i])

    def _zone_offsets(self, x: Sequence[float]) -> tuple[float, float | None]:
        """(dT, dT_M) of :meth:`_zone_of`: the common offset and None, or the
        austenite and the martensite laws' offsets."""
        if self.dT_law_index is None:
            return self._offset(x), None
        return self._offset(x, ZONE_AUSTENITE), self._offset(x, ZONE_STRESS_MARTENSITE)

    def _heat_scale(self, x: Sequence[float]) -> float | None:
        """1 + k_P, the scale of the Joule heat in the state ``x`` (None without that
        correction state, :attr:`P_in_index`)."""
        i = self.P_in_index
        return None if i is None else 1.0 + float(x[i])

    def _zone_of(self, vals: list[float], voltage: float, dT: float = 0.0,
                 dT_M: float | None = None, heat: float | None = None) -> int:
        """Own zone from the reported quantities ``vals`` (order REPORTED_STATE); the zone
        conditions with the transformation temperatures shifted by ``dT`` [degC], or with
        A_S, A_F shifted by ``dT`` and M_S, M_F by ``dT_M`` when given. (With dsigma/dt = 0
        only the austenite zone can hold while T1 rises and only the martensite zones
        while it falls, so the zone is :func:`estimator_zone` at T1 - dT when the rate
        is positive and at T1 - dT_M otherwise: exactly the shifted parameters.) ``heat``:
        the Joule heat's scale 1 + k_P (:meth:`_heat_scale`; None: exact), so that the
        sign of the rate is that of the model the prediction integrates."""
        p = self.params
        T1, T2, xs, xt, _, _, r, s, h = vals
        p_in, q12, _ = heat_flows(p, voltage, T1, T2, r, h, self.t_inf, True)
        if heat is not None:
            p_in = heat * p_in
        rate = (p_in - q12) / p.m1c1
        if dT_M is not None and not rate > 0.0:
            dT = dT_M
        return estimator_zone(p, T1 - dT, s, rate, 0.0, xs, xt)

    # ---- the filter --------------------------------------------------------------------
    def _check_zone(self, zone: Any) -> int | None:
        if zone is None:
            return None
        try:
            z = int(zone)
        except (TypeError, ValueError):
            raise ValueError(
                f"zone: expected an estimator zone 0..3 or None, got {zone!r}") from None
        if z not in EST_ZONES or isinstance(zone, bool):
            raise ValueError(f"zone: expected an estimator zone 0..3 or None, got {zone!r}")
        return z

    def _predict(self, voltage: float, zone: int | None) -> None:
        p = self.params
        kf = self._kf
        V = min(max(voltage, 0.0), p.V_SAT)
        x = kf.x
        if zone is None:
            # the posterior's own zone was computed with the last voltage: reuse it
            zone = self.estimate.zone if V == self.last_voltage else self.own_zone(x, V)
        laws = self.laws
        before, self._before = self._before, (float(x[I_T1]), float(x[I_S]))
        if zone != self.prediction_zone:
            # zone change: memory from the last state before the change (MODEL.md 6); on
            # the return-point rule the constitutive reference only, and the law resumes
            # or renews its own anchor from the estimate (MODEL.md 8)
            T1, xs, xt, s = float(x[I_T1]), float(x[I_XS]), float(x[I_XT]), float(x[I_S])
            eps = strain_partials(p, s, T1, xs, xt, self.memory)[0]
            self.memory = Memory.at(p, T1, s, xs, xt, eps)
            # the kinetics' anchor in the shifted temperature T1 - dT (see _rates)
            dT = self._offset(x, KINETICS[zone])
            self.kin_memory = (self.memory if dT == 0.0
                               else Memory.at(p, T1 - dT, s, xs, xt, eps))
            self.prediction_zone = zone
            if self._rp:
                laws.activate(p, KINETICS[zone], self.kin_memory,
                              None if before is None else (before[0] - dT, before[1]))
        if self._rp and zone != EST_ZONE_NONE:
            xn, F, laws.reach, changed = self._transition(x, V, zone, self.memory,
                                                          laws.anchor, laws.reach)
            if changed:
                laws.changed()
        else:
            xn, F = self.transition(x, V, zone, self.memory, self.kin_memory)
        kf.F = F
        kf.x = xn
        if zone != EST_ZONE_NONE:
            self._last_transforming_tick = self.tick
            Q = self.Q
        elif (self._last_transforming_tick is not None
              and (self.tick - self._last_transforming_tick) * self.dt
              <= self.zone_noise_hold + 1e-12):
            Q = self.Q  # just left a zone (or chattering at its edge): fractions uncertain
        else:
            Q = self.Q_none
        kf.Q = Q
        kf.P = F @ kf.P @ F.T + Q
        self.last_voltage = V

    def _constrain(self, idx: tuple[int, ...], target: float, r: float) -> None:
        """Project the estimate on the active bound sum(x[idx]) = target as a pseudo-
        measurement (constrained Kalman filtering, "perfect measurement" with a tiny
        variance ``r``): the correlated states move with it and P shrinks across the
        bound. A plain clamp would drop that part of the update without telling P, and
        repeated clamps bias the estimate along the bound (seen at xi = 1 after a
        completed martensite transformation: xi_s slid into xi_t, dragging T1 and h)."""
        kf = self._kf
        P = kf.P
        if len(idx) == 1:
            i = idx[0]
            PH = P[:, i].copy()
            S = float(PH[i]) + r
            d = target - float(kf.x[i])
        else:
            PH = P[:, idx].sum(axis=1)
            S = float(PH[list(idx)].sum()) + r
            d = target - float(kf.x[list(idx)].sum())
        K = PH / S
        kf.x = kf.x + K * d
        H = np.zeros(self.n)
        H[list(idx)] = 1.0
        A = self._I - K[:, None] * H
        kf.P = A @ P @ A.T + (K[:, None] * K) * r

    def _guard(self) -> None:
        """Keep the fractions in their domain (0 <= xi_s, xi_t, xi_s + xi_t <= 1) by
        projection (:meth:`_constrain`: the estimate legitimately sits on these bounds,
        fully martensitic or austenitic), then clamp what rounding leaves; clamp h to
        h >= h_floor without touching P (a safety floor, not a state the wire sits in: a
        projection would collapse the variance of h and pin it there); keep P symmetric
        positive definite."""
        kf = self._kf
        for _ in range(3):
            x = kf.x
            xs, xt = float(x[I_XS]), float(x[I_XT])
            if xs > 1.0:
                self._constrain((I_XS,), 1.0, _BOUND_R)
            elif xs + xt > 1.0:
                self._constrain((I_XS, I_XT), 1.0, _BOUND_R)
            elif _PROJECT_LOWER_BOUNDS and xs < 0.0:
                self._constrain((I_XS,), 0.0, _BOUND_R)
            elif _PROJECT_LOWER_BOUNDS and xt < 0.0:
                self._constrain((I_XT,), 0.0, _BOUND_R)
            else:
                break
        x = kf.x
        xs = min(max(float(x[I_XS]), 0.0), 1.0)
        xt = max(float(x[I_XT]), 0.0)
        if xs + xt > 1.0:
            xt = 1.0 - xs
        x[I_XS] = xs
        x[I_XT] = xt
        if x[I_H] < self.h_floor:
            x[I_H] = self.h_floor
        P = kf.P
        P = 0.5 * (P + P.T)
        try:
            if float(P.diagonal().min()) <= 0.0 or self.tick % _PD_CHECK_EVERY == 0:
                np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            w, v = np.linalg.eigh(P)
            floor = 1e-15 * max(1.0, float(np.max(np.abs(w))))
            P = (v * np.maximum(w, floor)) @ v.T
            P = 0.5 * (P + P.T)
        kf.P = P

    @property
    def at_initial_rest(self) -> bool:
        """True until the first prediction in a transformation zone: the fractions are
        still those of the initial rest state."""
        return self._last_transforming_tick is None

    def _project_rest(self) -> None:
        """Initial rest phase: the fractions are the rest fractions of the *estimated*
        load, (xi_s, xi_t) = rest_fractions(sigma) (MODEL.md 6), not free states. Project
        the state and covariance onto that relation (x_frac = g(sigma), linearised with a
        central difference of the model's ``rest_fractions``), so that a wrong sigma0
        near or below sigma_F_cr (partly twinned rest state) is corrected with its
        fractions. No-op on the fractions when the rest state is fully detwinned."""
        kf = self._kf
        p = self.params
        s = float(kf.x[I_S])
        xs, xt = rest_fractions(p, s)
        d = _REST_FD_STEP
        a = rest_fractions(p, s + d)
        b = rest_fractions(p, s - d)
        js = (a[0] - b[0]) / (2.0 * d)
        jt = (a[1] - b[1]) / (2.0 * d)
        x = kf.x
        x[I_XS] = xs
        x[I_XT] = xt
        T = self._I.copy()
        T[I_XS, I_XS] = 0.0
        T[I_XT, I_XT] = 0.0
        T[I_XS, I_S] = js
        T[I_XT, I_S] = jt
        P = T @ kf.P @ T.T
        P[I_XS, I_XS] += _REST_FRACTION_FLOOR
        P[I_XT, I_XT] += _REST_FRACTION_FLOOR
        kf.P = P

    def _snapshot(self):
        kf = self._kf
        return (kf.x.copy(), kf.P.copy(), self.memory.copy(), self.prediction_zone,
                self.last_voltage, self.tick, self.estimate, self._last_transforming_tick,
                self.laws.copy(), self.kin_memory, self._before)

    def _restore(self, snap) -> None:
        kf = self._kf
        (kf.x, kf.P, self.memory, self.prediction_zone, self.last_voltage, self.tick,
         self.estimate, self._last_transforming_tick, self.laws, self.kin_memory,
         self._before) = snap

    def step(self, voltage: float, strain_measured: float, zone: int | None = None) -> Estimate:
        """One tick: predict with ``voltage`` [V] (held over the last step; clamped to
        [0, V_SAT]) in ``zone`` (estimator zone 0..3 of the previous tick, or None for
        the estimator's own choice), then update with ``strain_measured`` [fraction].

        Non-finite inputs raise ValueError and change nothing.
        """
        V = _check_number("voltage", voltage)
        y = _check_number("strain_measured", strain_measured)
        return self._advance(V, self._check_zone(zone), y)

    def _update(self, y: float) -> tuple[float, float]:
        """Measurement update with the scalar strain ``y``; returns (innovation, S).

        Joseph form P = (I - K H) P (I - K H)^T + K R K^T. With ``use_filterpy_update``
        filterpy's ``ExtendedKalmanFilter.update`` does it (same equations, general
        matrix code); by default the scalar special case is computed here (S is 1 x 1, no
        matrix inverse), which is 3x faster. Both leave the filterpy object's x, P, K,
        S, y consistent.
        """
        kf = self._kf
        y_pred, H = self.measurement(kf.x, self.memory)
        innov = y - y_pred
        if self.use_filterpy_update:
            # filterpy's gain with the underweighted measurement variance r; its Joseph
            # form then holds K r K^T, of which K (r - R) K^T is not noise: taken out
            r = self._underweighted_r(float(H[0] @ kf.P @ H[0]) + self.R, H[0], kf.P)
            kf.R = np.array([[r]])
            kf.update(np.array([y]), lambda _x: H, lambda _x: np.array([y_pred]))
            kf.R = np.array([[self.R]])
            if r != self.R:
                K = kf.K[:, 0]
                kf.P = kf.P - np.outer(K, K) * (r - self.R)
            return innov, float(kf.S[0, 0]) - r + self.R
        P = kf.P
        PHt = P @ H[0]
        S = float(H[0] @ PHt) + self.R
        r = self._underweighted_r(S, H[0], P)
        K = self._gate(PHt / (S - self.R + r), innov * innov / S, "strain")
        kf.x = kf.x + K * innov
        A = self._I - K[:, None] * H
        kf.P = A @ P @ A.T + (K[:, None] * K) * self.R
        kf.K = K.reshape(-1, 1)
        kf.S = np.array([[S]])
        kf.y = np.array([innov])
        return innov, S

    def _underweighted_r(self, S: float, h: np.ndarray, P: np.ndarray) -> float:
        """The measurement variance the gain is computed with: R, raised by the
        underweighting of a measurement whose predicted variance the state's uncertainty
        dominates (Lear's underweighting, as in Zanetti and D'Souza, "Underweighting
        nonlinear measurements", JGCD 33(5), 2010): R + beta S_x when
        S_x > ``underweighting_ratio`` S_n, with S_x = H_x P_xx H_x^T the part of
        H P H^T from the physical states alone and S_n = S - S_x the rest (R, the noise
        state and its correlation with the states: the measurement's own noise); else
        R. A large prior (sigma's (20 MPa)^2 at the start, h's after a wrong start) meets
        a nonlinear model there, and a full linearised update takes more than the
        linearisation holds: the estimate converges overconfident (in the
        P5 sweep at h 5 started at h 20, h settled 6 standard deviations off and the
        silicone temperature followed). ``underweighting`` = beta (0 = the plain EKF
        update). The Joseph form keeps the true R, so that P is the covariance of the
        update with the smaller gain (it holds for any gain); the reported S (NIS) stays
        H P H^T + R. (With R + beta S_x in the Joseph form too, P came out conservative:
        the 1 s NIS means of P5 case 3 inside their bounds on 84 % of the windows
        instead of 94 %; with the true R 93 %.)"""
        beta = self.underweighting
        if beta <= 0.0:
            return self.R
        if self.coloured:
            hx = h.copy()
            hx[I_N] = 0.0
            s_x = float(hx @ P @ hx)
        else:
            s_x = S - self.R
        s_n = S - s_x
        if s_x > self.underweighting_ratio * s_n:
            return self.R + beta * s_x
        return self.R

    def _gate(self, K: np.ndarray, nis: float, channel: str) -> np.ndarray:
        """The gain actually applied by a scalar update of ``channel`` with this ``nis``
        (the Joseph form keeps P right for any gain). Here K itself; sma_ekf.filter.adaptive
        zeroes the parameter corrections' entries where they are not observable."""
        return K

    def predict_only(self, voltage: float, zone: int | None = None) -> Estimate:
        """Prediction without a measurement (missing strain): the estimate is ``stale``,
        its innovation and NIS are NaN."""
        V = _check_number("voltage", voltage)
        return self._advance(V, self._check_zone(zone), None)

    def _advance(self, V: float, z: int | None, y: float | None) -> Estimate:
        """One tick of :meth:`step` (``y`` the strain [fraction]) or of
        :meth:`predict_only` (``y`` None: no update, a stale estimate with NaN innovation,
        S and NIS), all or nothing: a numerical failure or a non-finite state or
        covariance restores the state before the tick and raises EstimatorDivergence."""
        snap = self._snapshot()
        try:
            self._predict(V, z)
            if y is not None:
                x_prior = self._kf.x.copy()
                innov, S = self._update(y)
                if self._last_transforming_tick is None:
                    self._project_rest()
            self._guard()
            if y is not None and self._rp and self.laws.anchors:
                # the correction moves the laws' reaches with the state (MODEL.md 8)
                self._shift_laws(x_prior, self._kf.x)
            self.tick += 1
            if y is None:
                est = self._make_estimate(math.nan, math.nan, math.nan, stale=True)
            else:
                est = self._make_estimate(innov, S, innov * innov / S, stale=False)
        except (FloatingPointError, ZeroDivisionError, ValueError, OverflowError,
                np.linalg.LinAlgError) as exc:
            self._restore(snap)
            raise EstimatorDivergence(f"estimator step failed: {exc}") from exc
        if not self._finite():
            self._restore(snap)
            raise EstimatorDivergence("non-finite state or covariance; estimate kept")
        self.estimate = est
        return est

    def _shift_laws(self, xa: np.ndarray, xb: np.ndarray) -> None:
        """Move the laws' reaches with the update from ``xa`` to ``xb``
        (:meth:`sma_plant.model.LawMemory.shift`), each law's driver at T1 minus its
        offset: the martensite offset for all, then the austenite law's reach by the
        difference of the two offsets' changes (its driver T1 - sigma/C_A is linear in T1)."""
        laws = self.laws
        la, lm = ZONE_AUSTENITE, ZONE_STRESS_MARTENSITE
        laws.shift(self.params, float(xa[I_T1]) - self._offset(xa, lm), float(xa[I_S]),
                   float(xb[I_T1]) - self._offset(xb, lm), float(xb[I_S]))
        if self.dT_law_index is None:
            return
        d = ((self._offset(xb, lm) - self._offset(xa, lm))
             - (self._offset(xb, la) - self._offset(xa, la)))
        if d == 0.0:
            return
        if laws.law == la:
            laws.reach = (laws.reach[0] + d, laws.reach[1])
        elif la in laws.anchors:
            anchor, reach = laws.anchors[la]
            laws.anchors[la] = (anchor, (reach[0] + d, reach[1]))

    def _finite(self) -> bool:
        kf = self._kf
        # a NaN or inf anywhere makes the sum non-finite
        return math.isfinite(float(kf.x.sum()) + float(kf.P.sum()))

    def _make_estimate(self, innov: float, S: float, nis: float, stale: bool) -> Estimate:
        kf = self._kf
        vals, G = self.outputs(kf.x, self.memory)
        cov = G @ kf.P @ G.T
        cov = 0.5 * (cov + cov.T)
        zone = self._zone_of(vals, self.last_voltage, *self._zone_offsets(kf.x),
                             heat=self._heat_scale(kf.x))
        return self._estimate_type(vals[0], vals[1], vals[2], vals[3], vals[4], vals[5],
                                   vals[6], vals[7], vals[8], zone, self.prediction_zone, cov,
                                   innov, S, nis, stale, self.tick,
                                   **self._estimate_extras(nis, stale))

    #: the estimate's class, and its extra fields (issue 14: sma_ekf.filter.adaptive extends both)
    _estimate_type = Estimate

    def _estimate_extras(self, nis: float, stale: bool) -> dict[str, Any]:
        return {}
