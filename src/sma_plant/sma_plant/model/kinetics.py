"""Transformation zones and kinetics with their memory (MODEL.md sections 5-6): plant
zones, the cosine laws, the fraction update. (Part of the ``sma_plant.model`` package.)
"""

from __future__ import annotations

import math
from typing import Any

from sma_plant.model.parameters import Parameters, _PI

# --------------------------------------------------------------------------------------
# Zone codes of the plant (MODEL.md section 5). They equal sma_msgs/ActuatorState.ZONE_*.
ZONE_NONE = 0
ZONE_AUSTENITE = 1
ZONE_STRESS_MARTENSITE = 2
ZONE_THERMAL_MARTENSITE = 3
ZONE_CONSTANT_STRESS_MARTENSITE = 4
ZONE_OVERLAP_COOLING_LOADING = 5  # 5'
ZONE_OVERLAP_HEATING_LOADING = 6  # 5''
ZONE_OVERLAP_COOLING_UNLOADING = 7  # 5'''

ZONE_NAMES = {
    ZONE_NONE: "0 none",
    ZONE_AUSTENITE: "1 austenite",
    ZONE_STRESS_MARTENSITE: "2 stress-induced martensite",
    ZONE_THERMAL_MARTENSITE: "3 thermal martensite",
    ZONE_CONSTANT_STRESS_MARTENSITE: "4 constant-stress martensite",
    ZONE_OVERLAP_COOLING_LOADING: "5' overlap, cooling and loading",
    ZONE_OVERLAP_HEATING_LOADING: "5'' overlap, heating and loading",
    ZONE_OVERLAP_COOLING_UNLOADING: "5''' overlap, cooling and unloading",
}


# --------------------------------------------------------------------------------------
# Zone-entry memory (MODEL.md section 6)


class Memory:
    """Values stored at a zone change (thesis 5.3.4): the subscript-i variables (a law's
    anchor, MODEL.md 6; which zone change a law takes them from is the memory rule).

    ``T1`` [degC], ``T_aust`` [degC], ``sigma`` [MPa], ``sigma_mart`` [MPa],
    ``xi_s``, ``xi_t`` [fraction], ``eps`` [fraction].
    """

    __slots__ = ("T1", "T_aust", "sigma", "sigma_mart", "xi_s", "xi_t", "eps")

    def __init__(self, T1: float, T_aust: float, sigma: float, sigma_mart: float,
                 xi_s: float, xi_t: float, eps: float) -> None:
        self.T1 = T1
        self.T_aust = T_aust
        self.sigma = sigma
        self.sigma_mart = sigma_mart
        self.xi_s = xi_s
        self.xi_t = xi_t
        self.eps = eps

    @classmethod
    def at(cls, p: Parameters, T1: float, sigma: float, xi_s: float, xi_t: float,
           eps: float) -> Memory:
        """Memory of the state (T1, sigma, xi_s, xi_t, eps)."""
        return cls(T1, T1 - sigma / p.C_A, sigma, sigma - p.C_M * (T1 - p.M_S), xi_s, xi_t, eps)

    def copy(self) -> Memory:
        return Memory(self.T1, self.T_aust, self.sigma, self.sigma_mart,
                      self.xi_s, self.xi_t, self.eps)

    def as_tuple(self) -> tuple[float, ...]:
        return (self.T1, self.T_aust, self.sigma, self.sigma_mart, self.xi_s, self.xi_t, self.eps)

    def __repr__(self) -> str:
        vals = ", ".join(f"{k}={getattr(self, k):.6g}" for k in self.__slots__)
        return f"Memory({vals})"


# --------------------------------------------------------------------------------------
# Zones (MODEL.md section 5, corrected conditions)


def plant_zone(p: Parameters, T1: float, sigma: float, dT1: float, dsigma: float,
               xi_s: float, xi_t: float) -> int:
    """Transformation zone of the plant, MODEL.md section 5 (thesis 5.1.3 corrected).

    ``dT1`` [degC/s] and ``dsigma`` [MPa/s] are the rates (only their signs and the signs of
    dT_aust = dT1 - dsigma/C_A and dsigma_mart = dsigma - C_M dT1 matter). The zones are
    tested in the order 1, 2, 3, 4, 5; the first whose condition holds is returned.
    """
    xi = xi_s + xi_t
    t_aust = T1 - sigma / p.C_A
    if p.A_S < t_aust < p.A_F and dT1 - dsigma / p.C_A > 0.0 and xi > 0.0:
        return ZONE_AUSTENITE
    if T1 > p.M_S:
        s_mart = sigma - p.C_M * (T1 - p.M_S)
        if (p.sigma_S_cr < s_mart < p.sigma_F_cr and dsigma - p.C_M * dT1 > 0.0
                and xi_s < 1.0):
            return ZONE_STRESS_MARTENSITE
        return ZONE_NONE
    if p.M_F < T1 < p.M_S:
        if sigma < p.sigma_S_cr:
            return ZONE_THERMAL_MARTENSITE if dT1 < 0.0 else ZONE_NONE
        if p.sigma_S_cr < sigma < p.sigma_F_cr:
            if dsigma > 0.0:
                return ZONE_OVERLAP_COOLING_LOADING if dT1 < 0.0 else ZONE_OVERLAP_HEATING_LOADING
            if dT1 < 0.0:
                return ZONE_OVERLAP_COOLING_UNLOADING
        return ZONE_NONE
    if T1 < p.M_F and p.sigma_S_cr < sigma < p.sigma_F_cr and dsigma > 0.0:
        return ZONE_CONSTANT_STRESS_MARTENSITE
    return ZONE_NONE


def _cos_progress(x: float, x_entry: float, x_finish: float,
                  increasing: bool) -> tuple[float, float, float]:
    """Progress of a cosine law from the entry point to the finish line.

    Returns (c, s, dr_dx): c = cos(pi r), s = d(cos(pi r))/dr = -pi sin(pi r), and
    dr/dx, where r = (x - x_finish) / (x_entry - x_finish) runs from 1 at entry to 0 at
    the finish. ``increasing`` says in which direction x moves towards the finish line.
    r is clamped to [0, 1]; outside that range the derivatives are zero, and when the
    entry lies on or past the finish line there is nothing to transform (c = -1: the
    law stays at its entry value). The cosine laws of MODEL.md section 5 are all
    ``mid + half * cos(pi r)`` in this variable; for zone 1 the thesis argument
    a_A (T_aust - T_aust_i) = pi (1 - r) gives the same law.
    """
    span = x_entry - x_finish
    if (span >= 0.0) if increasing else (span <= 0.0):
        return -1.0, 0.0, 0.0
    r = (x - x_finish) / span
    if r >= 1.0:
        return -1.0, 0.0, 0.0
    if r <= 0.0:
        return 1.0, 0.0, 0.0
    a = _PI * r
    return math.cos(a), -_PI * math.sin(a), 1.0 / span


def fractions(p: Parameters, zone: int, T1: float, sigma: float,
              mem: Memory) -> tuple[float, float, float, float, float, float]:
    """Martensite fractions of a zone and their exact derivatives (MODEL.md section 5).

    Returns ``(xi_s, xi_t, dxi_s/dT1, dxi_t/dT1, dxi_s/dsigma, dxi_t/dsigma)``, with the
    derivatives in 1/degC and 1/MPa, the memory ``mem`` held constant. Every law equals
    the memory at zone entry (continuity) and is clamped at its finish line. A final
    projection keeps 0 <= xi_s, xi_t and xi_s + xi_t <= 1 (it is inactive at entry).

    Zone 1 (eqs. 5.2-5.4, corrected argument): xi = xi_i/2 (cos(a_A (T_aust - T_aust_i)) + 1),
    a_A = pi / (A_F - T_aust_i); xi_s, xi_t scale with xi.
    Zone 2 (5.5-5.6): xi_s = (1 + xi_si)/2 + (1 - xi_si)/2 cos(a_M (sigma_mart - sigma_F_cr)),
    a_M = pi / (sigma_mart_i - sigma_F_cr); xi_t = xi_ti (1 - xi_s)/(1 - xi_si).
    Zones 3 and 5''' (5.7-5.10, 5.21-5.24): thermal martensite towards M_F, with the
    two-way effect on the increment: a share chi of it is detwinned.
    Zone 4 (5.11-5.12) and 5' / 5'' (5.13-5.20) as written in MODEL.md section 5.
    """
    xs_i = mem.xi_s
    xt_i = mem.xi_t
    if zone == ZONE_NONE:
        return xs_i, xt_i, 0.0, 0.0, 0.0, 0.0

    if zone == ZONE_AUSTENITE:
        xi_i = xs_i + xt_i
        if xi_i <= 0.0:
            return xs_i, xt_i, 0.0, 0.0, 0.0, 0.0
        # r = 1 at entry (T_aust_i), 0 at A_F
        c, s, drdx = _cos_progress(T1 - sigma / p.C_A, mem.T_aust, p.A_F, True)
        # xi = xi_i/2 (1 - cos(pi r))  [= xi_i/2 (cos(pi (1 - r)) + 1)]
        g = 0.5 * (1.0 - c)
        dg = -0.5 * s * drdx  # d g / d T_aust
        xs = xs_i * g
        xt = xt_i * g
        return xs, xt, xs_i * dg, xt_i * dg, -xs_i * dg / p.C_A, -xt_i * dg / p.C_A

    if zone == ZONE_STRESS_MARTENSITE:
        s_mart = sigma - p.C_M * (T1 - p.M_S)
        c, s, drdx = _cos_progress(s_mart, mem.sigma_mart, p.sigma_F_cr, True)
        rem = 1.0 - xs_i
        xs = 0.5 * (1.0 + xs_i) + 0.5 * rem * c
        dxs = 0.5 * rem * s * drdx  # d xi_s / d sigma_mart
        if rem > 1e-12:
            k = xt_i / rem
            xt = k * (1.0 - xs)
        else:
            k = 0.0
            xt = xt_i
        dxs_dT = -p.C_M * dxs
        return _project(xs, xt, dxs_dT, -k * dxs_dT, dxs, -k * dxs)

    if zone == ZONE_THERMAL_MARTENSITE or zone == ZONE_OVERLAP_COOLING_UNLOADING:
        c, s, drdx = _cos_progress(T1, mem.T1, p.M_F, False)
        rem = 1.0 - xs_i
        xtp = 0.5 * (rem + xt_i) + 0.5 * (rem - xt_i) * c
        dd = 0.5 * (rem - xt_i) * s * drdx  # d xi_T' / d T1
        d = xtp - xt_i
        chi = p.chi
        return _project(xs_i + chi * d, xt_i + (1.0 - chi) * d,
                        chi * dd, (1.0 - chi) * dd, 0.0, 0.0)

    # Zones 4, 5', 5'': detwinning with the stress towards sigma_F_cr (eqs. 5.11, 5.13, 5.17)
    c, s, drdx = _cos_progress(sigma, mem.sigma, p.sigma_F_cr, True)
    rem = 1.0 - xs_i
    xsp = 0.5 * (1.0 + xs_i) + 0.5 * rem * c
    dxsp = 0.5 * rem * s * drdx  # d xi_s' / d sigma
    if zone == ZONE_OVERLAP_COOLING_LOADING:
        # 5': thermal martensite forms in what the detwinning leaves (eq. 5.14 with xi_s')
        cT, sT, drdT = _cos_progress(T1, mem.T1, p.M_F, False)
        free = 1.0 - xsp
        xtp = 0.5 * (free + xt_i) + 0.5 * (free - xt_i) * cT
        dxtp_dT = 0.5 * (free - xt_i) * sT * drdT
        dxtp_dxsp = -0.5 - 0.5 * cT
        d = xtp - xt_i
        if d < 0.0:
            # Implementer's choice (MODEL.md is silent): when detwinning has left less
            # room than the twinned martensite at entry, xi_T' falls below xi_Ti. That
            # fall is twinned martensite converted by the stress, not new martensite, so
            # the two-way split (which applies to martensite formed since entry) does not
            # apply to it: xi_s = xi_s', xi_t = xi_T' (continuous with d = 0).
            return _project(xsp, xtp, 0.0, dxtp_dT, dxsp, dxtp_dxsp * dxsp)
        chi = p.chi
        dd_ds = dxtp_dxsp * dxsp
        return _project(xsp + chi * d, xt_i + (1.0 - chi) * d,
                        chi * dxtp_dT, (1.0 - chi) * dxtp_dT,
                        dxsp + chi * dd_ds, (1.0 - chi) * dd_ds)
    # Zones 4 and 5'': the twinned fraction is converted in proportion (eqs. 5.12, 5.18)
    k = xt_i / rem if rem > 1e-12 else 0.0
    xt = k * (1.0 - xsp) if rem > 1e-12 else xt_i
    return _project(xsp, xt, 0.0, 0.0, dxsp, -k * dxsp)


def _project(xs: float, xt: float, dxs_dT: float, dxt_dT: float, dxs_ds: float,
             dxt_ds: float) -> tuple[float, float, float, float, float, float]:
    """Keep 0 <= xi_s, xi_t <= 1 and xi_s + xi_t <= 1 (stress-induced share has priority)."""
    if xs > 1.0:
        xs, dxs_dT, dxs_ds = 1.0, 0.0, 0.0
    elif xs < 0.0:
        xs, dxs_dT, dxs_ds = 0.0, 0.0, 0.0
    if xt < 0.0:
        xt, dxt_dT, dxt_ds = 0.0, 0.0, 0.0
    if xs + xt > 1.0:
        xt, dxt_dT, dxt_ds = 1.0 - xs, -dxs_dT, -dxs_ds
    return xs, xt, dxs_dT, dxt_dT, dxs_ds, dxt_ds


# --------------------------------------------------------------------------------------
# Memory rules (MODEL.md section 6, revised): return-point memory (default) and the
# thesis's zone-entry rule

#: MODEL.md 6 (default): each law resumes its anchor unless another law transformed
#: meanwhile, and moves its fraction forward only
MEMORY_RETURN_POINT = "return_point"
#: thesis 5.3.4: every anchor renewed at every zone change (kept for thesis parity)
MEMORY_ZONE_ENTRY = "zone_entry"
#: MODEL.md 6's return-point rule with a law that is entered across its window's start
#: anchored at that start, not at the first step inside the window (issue 14): the law
#: then no longer depends on where a step boundary falls (:func:`window_start_anchor`)
MEMORY_RETURN_POINT_CROSSING = "return_point_crossing"
MEMORY_RULES = (MEMORY_RETURN_POINT, MEMORY_ZONE_ENTRY, MEMORY_RETURN_POINT_CROSSING)
#: the rules with per-law anchors (:class:`LawMemory`, :func:`forward_fractions`)
RETURN_POINT_RULES = (MEMORY_RETURN_POINT, MEMORY_RETURN_POINT_CROSSING)
DEFAULT_MEMORY = MEMORY_RETURN_POINT

#: a law "changed a fraction" when |delta xi_s| + |delta xi_t| exceeds this (MODEL.md 6)
FRACTION_CHANGE_TOL = 1e-12
#: a driving variable this close behind the law's reach [degC or MPa] still counts as
#: advancing for the latent heat (rounding of T_aust / sigma_mart between two steps)
REACH_TOL = 1e-9

#: the kinetics law of each plant zone: 3 and 5''' are the same law (one anchor)
LAW_OF_ZONE = {
    ZONE_AUSTENITE: ZONE_AUSTENITE,
    ZONE_STRESS_MARTENSITE: ZONE_STRESS_MARTENSITE,
    ZONE_THERMAL_MARTENSITE: ZONE_THERMAL_MARTENSITE,
    ZONE_OVERLAP_COOLING_UNLOADING: ZONE_THERMAL_MARTENSITE,
    ZONE_CONSTANT_STRESS_MARTENSITE: ZONE_CONSTANT_STRESS_MARTENSITE,
    ZONE_OVERLAP_COOLING_LOADING: ZONE_OVERLAP_COOLING_LOADING,
    ZONE_OVERLAP_HEATING_LOADING: ZONE_OVERLAP_HEATING_LOADING,
}

_NO_REACH = -math.inf


def check_memory(value: Any) -> str:
    """The memory rule name ``value`` if it is one of :data:`MEMORY_RULES`, else
    ValueError naming the allowed values."""
    if not isinstance(value, str) or value not in MEMORY_RULES:
        raise ValueError(
            f"memory: expected one of {', '.join(MEMORY_RULES)}, got {value!r}")
    return value


def law_drivers(p: Parameters, zone: int, T1: float, sigma: float) -> tuple[float, float]:
    """The driving variable(s) of a zone's law, signed so that the law advances as they
    grow (MODEL.md 6, forward only): zone 1 T_aust [degC]; zone 2 sigma_mart [MPa];
    zones 3 / 5''' -T1 [degC]; zones 4 / 5'' sigma [MPa]; zone 5' (sigma, -T1): its
    detwinning and its thermal law each on their own variable. The second entry is -inf
    for the single-driver laws."""
    if zone == ZONE_AUSTENITE:
        return T1 - sigma / p.C_A, _NO_REACH
    if zone == ZONE_STRESS_MARTENSITE:
        return sigma - p.C_M * (T1 - p.M_S), _NO_REACH
    if zone == ZONE_THERMAL_MARTENSITE or zone == ZONE_OVERLAP_COOLING_UNLOADING:
        return -T1, _NO_REACH
    if zone == ZONE_OVERLAP_COOLING_LOADING:
        return sigma, -T1
    if zone == ZONE_NONE:
        return _NO_REACH, _NO_REACH
    return sigma, _NO_REACH


def window_start_anchor(p: Parameters, law: int, entry: Memory, before_T1: float,
                        before_sigma: float) -> Memory:
    """The anchor of a law renewed at the state ``entry`` when its driving variable(s)
    (:func:`law_drivers`) crossed the start of the law's window between the state
    (``before_T1`` [degC], ``before_sigma`` [MPa]) at the start of the previous step and
    ``entry`` (``memory = return_point_crossing``, issue 14): ``entry`` with that driver
    moved back to the window's start (zone 1: T_aust = A_S; zone 2: sigma_mart =
    sigma_S_cr; the thermal law of zones 3 and 5''': T1 = M_S; zones 4, 5', 5'': sigma =
    sigma_S_cr; 5' also T1 = M_S), the fractions unchanged (nothing transforms outside
    the window). ``law``: a :data:`LAW_OF_ZONE` code.

    Why: the zone is decided at the start of each step, so a law entered by crossing
    its window's start is otherwise anchored up to one step's change of its driver
    inside the window, and every cosine law of MODEL.md 5 runs from its anchor to its
    finish: the whole transformation curve then depends on where a step boundary falls
    (measured: jumps of 3e-5 in the strain, 25-50 in a calibration's chi^2, for 0.05
    prior standard deviations of the wire's parameters). At the window's start the laws
    have zero slope, so the catch-up on the first step inside is second order in that
    overshoot. Returns ``entry`` itself when no driver crossed its start."""
    T1, sigma = entry.T1, entry.sigma
    moved = False
    if law == ZONE_AUSTENITE:
        if before_T1 - before_sigma / p.C_A <= p.A_S < entry.T_aust:
            T1, moved = p.A_S + sigma / p.C_A, True
    elif law == ZONE_STRESS_MARTENSITE:
        if before_sigma - p.C_M * (before_T1 - p.M_S) <= p.sigma_S_cr < entry.sigma_mart:
            T1, moved = p.M_S + (sigma - p.sigma_S_cr) / p.C_M, True
    else:
        if law in (ZONE_THERMAL_MARTENSITE, ZONE_OVERLAP_COOLING_LOADING) and (
                before_T1 >= p.M_S > entry.T1):
            T1, moved = p.M_S, True
        if law in (ZONE_CONSTANT_STRESS_MARTENSITE, ZONE_OVERLAP_COOLING_LOADING,
                   ZONE_OVERLAP_HEATING_LOADING) and before_sigma <= p.sigma_S_cr < sigma:
            sigma, moved = p.sigma_S_cr, True
    if not moved:
        return entry
    m = Memory.at(p, T1, sigma, entry.xi_s, entry.xi_t, entry.eps)
    if law == ZONE_AUSTENITE:
        m.T_aust = p.A_S  # exactly, not through T1's rounding
    elif law == ZONE_STRESS_MARTENSITE:
        m.sigma_mart = p.sigma_S_cr
    return m


def forward_fractions(p: Parameters, zone: int, T1: float, sigma: float, mem: Memory,
                      reach: tuple[float, float], tol: float = REACH_TOL
                      ) -> tuple[tuple[float, float, float, float, float, float],
                                 tuple[float, float], bool]:
    """The law of ``zone`` from its anchor ``mem``, forward only (MODEL.md 6).

    ``reach``: the furthest values of the law's driving variables (:func:`law_drivers`)
    since its anchor. The law is evaluated at max(driver, reach), i.e. zone 1 never
    raises xi, zones 2 and 4 never lower xi_s, zone 3 never lowers xi_T', and zone 5's
    laws each hold their own fraction; where a driver lies behind its reach (by more
    than ``tol``) the derivatives on that variable are zero (no latent heat).
    Returns (the :func:`fractions` tuple, the new reach, ahead): ``ahead`` is True when a
    driver moved strictly past its reach, i.e. when the law may change a fraction.
    """
    a, b = reach
    if zone == ZONE_AUSTENITE:
        x = T1 - sigma / p.C_A
        if x > a:
            return fractions(p, zone, T1, sigma, mem), (x, b), True
        fr = fractions(p, zone, a + sigma / p.C_A, sigma, mem)
    elif zone == ZONE_STRESS_MARTENSITE:
        x = sigma - p.C_M * (T1 - p.M_S)
        if x > a:
            return fractions(p, zone, T1, sigma, mem), (x, b), True
        fr = fractions(p, zone, p.M_S + (sigma - a) / p.C_M, sigma, mem)
    elif zone == ZONE_THERMAL_MARTENSITE or zone == ZONE_OVERLAP_COOLING_UNLOADING:
        x = -T1
        if x > a:
            return fractions(p, zone, T1, sigma, mem), (x, b), True
        fr = fractions(p, zone, -a, sigma, mem)
    elif zone == ZONE_OVERLAP_COOLING_LOADING:
        s_ahead = sigma > a
        t_ahead = -T1 > b
        fr = fractions(p, zone, T1 if t_ahead else -b, sigma if s_ahead else a, mem)
        if s_ahead and t_ahead:
            return fr, (sigma, -T1), True
        dT = t_ahead or -T1 >= b - tol
        ds = s_ahead or sigma >= a - tol
        fr = (fr[0], fr[1], fr[2] if dT else 0.0, fr[3] if dT else 0.0,
              fr[4] if ds else 0.0, fr[5] if ds else 0.0)
        return fr, (max(sigma, a), max(-T1, b)), s_ahead or t_ahead
    elif zone == ZONE_NONE:
        return fractions(p, zone, T1, sigma, mem), reach, False
    else:
        x = sigma
        if x > a:
            return fractions(p, zone, T1, sigma, mem), (x, b), True
        fr = fractions(p, zone, T1, a, mem)
    if x >= a - tol:
        return fr, reach, False  # on its reach: the derivatives of an advancing step
    return (fr[0], fr[1], 0.0, 0.0, 0.0, 0.0), reach, False


class LawMemory:
    """The per-law anchors of the return-point rule (MODEL.md 6) and its resume rule.

    ``anchors[law] = (Memory, reach)`` for every law that has been active (law = the
    :data:`LAW_OF_ZONE` code); ``seq`` counts the steps on which a law changed a fraction
    (by more than :data:`FRACTION_CHANGE_TOL`); ``stamps[law]`` is ``seq`` at the law's
    last active step. A law becoming active again resumes its anchor and reach iff
    ``stamps[law] == seq`` (no other law changed a fraction since), else (and on its
    first activation) it renews both at the current state. Used by the plant
    (:class:`Actuator`) and the estimator (``sma_ekf.filter``) on their own trajectories.
    """

    __slots__ = ("anchors", "stamps", "seq", "law", "anchor", "reach", "crossing")

    def __init__(self, crossing: bool = False) -> None:
        #: ``memory = return_point_crossing``: a renewed law whose driver crossed its
        #: window's start since the previous step is anchored at the start
        #: (:func:`window_start_anchor`; needs ``before`` in :meth:`activate`)
        self.crossing = bool(crossing)
        self.anchors: dict[int, tuple[Memory, tuple[float, float]]] = {}
        self.stamps: dict[int, int] = {}
        self.seq = 0
        self.law: int | None = None  # the active law (None in zone 0)
        self.anchor: Memory | None = None
        self.reach: tuple[float, float] = (_NO_REACH, _NO_REACH)

    def copy(self) -> LawMemory:
        m = LawMemory(self.crossing)
        m.anchors = dict(self.anchors)
        m.stamps = dict(self.stamps)
        m.seq, m.law, m.anchor, m.reach = self.seq, self.law, self.anchor, self.reach
        return m

    def _renewed(self, p: Parameters, zone: int, entry: Memory,
                 before: tuple[float, float] | None) -> tuple[Memory, tuple[float, float]]:
        """(anchor, reach) of a law renewed at ``entry``; the reach is the drivers at
        ``entry`` on either rule."""
        anchor = entry
        law = LAW_OF_ZONE.get(zone)
        if self.crossing and before is not None and law is not None:
            anchor = window_start_anchor(p, law, entry, before[0], before[1])
        return anchor, law_drivers(p, zone, entry.T1, entry.sigma)

    def candidate(self, p: Parameters, zone: int, entry: Memory,
                  before: tuple[float, float] | None = None
                  ) -> tuple[Memory, tuple[float, float]]:
        """(anchor, reach) that :meth:`activate` would give ``zone`` at the state
        ``entry`` (a Memory of the current state), without changing anything."""
        law = LAW_OF_ZONE.get(zone)
        if law is not None and law == self.law:
            return self.anchor, self.reach
        got = self.anchors.get(law)
        if got is not None and self.stamps.get(law) == self.seq:
            return got
        return self._renewed(p, zone, entry, before)

    def activate(self, p: Parameters, zone: int, entry: Memory,
                 before: tuple[float, float] | None = None) -> None:
        """Zone change to ``zone`` at the state ``entry``: the old law is stored (its
        stamp is the current ``seq``), the new one resumes or renews (class docstring).
        ``before``: (T1 [degC], sigma [MPa]) at the start of the previous step, used by
        :attr:`crossing` (:func:`window_start_anchor`)."""
        law = LAW_OF_ZONE.get(zone)
        if law == self.law:
            return  # 3 <-> 5''': the same law goes on
        old = self.law
        if old is not None:
            self.anchors[old] = (self.anchor, self.reach)
            self.stamps[old] = self.seq
        if law is None:
            self.law, self.anchor = None, None
            return
        got = self.anchors.get(law)
        if got is None or self.stamps.get(law) != self.seq:
            got = self._renewed(p, zone, entry, before)
            self.anchors[law] = got
        self.law = law
        self.anchor, self.reach = got

    def changed(self) -> None:
        """The active law changed a fraction on this step."""
        self.seq += 1

    def shift(self, p: Parameters, T1a: float, sigma_a: float, T1b: float,
              sigma_b: float) -> None:
        """Move every law's reach by the change of its driving variables when the state
        is moved from (T1a, sigma_a) to (T1b, sigma_b) by something other than the
        kinetics: the estimator's measurement update (MODEL.md 8). The distance between
        a driver and its reach is kept, so that a correction neither consumes nor
        postpones a law's progress (the next prediction applies the law's increment from
        the corrected state, forward only), and a dither is treated as on the plant."""
        def moved(law: int, reach: tuple[float, float]) -> tuple[float, float]:
            xa = law_drivers(p, law, T1a, sigma_a)
            xb = law_drivers(p, law, T1b, sigma_b)
            if law == ZONE_OVERLAP_COOLING_LOADING:
                return reach[0] + (xb[0] - xa[0]), reach[1] + (xb[1] - xa[1])
            return reach[0] + (xb[0] - xa[0]), reach[1]

        for law, (anchor, reach) in self.anchors.items():
            if law != self.law:
                self.anchors[law] = (anchor, moved(law, reach))
        if self.law is not None:
            self.reach = moved(self.law, self.reach)
