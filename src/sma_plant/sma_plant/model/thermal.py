"""Thermal model (MODEL.md section 3): heat flows, temperature rates and steady
temperatures. (Part of the ``sma_plant.model`` package.)
"""

from __future__ import annotations

from sma_plant.model.parameters import Parameters

# --------------------------------------------------------------------------------------
# Thermal model (MODEL.md section 3, thesis eqs. 5.29-5.35)


def heat_flows(p: Parameters, V: float, T1: float, T2: float, r_el: float, h: float,
               t_inf: float, coated: bool) -> tuple[float, float, float]:
    """(P_in, Q_12, Q_amb) [W]: Joule power V^2/R_el, wire-to-coating conduction
    (T1 - T2)/R_t1 and heat lost to the ambient (T2 - T_inf)/R_t2(h).

    For the naked wire Q_12 is the wire's own convection (T1 - T_inf)/R_w(h) and equals
    Q_amb.
    """
    p_in = V * V / r_el
    if coated:
        return p_in, (T1 - T2) / p.R_t1, (T2 - t_inf) / p.R_t2(h)
    q = (T1 - t_inf) / p.R_w(h)
    return p_in, q, q


def thermal_rates(p: Parameters, V: float, T1: float, T2: float, r_el: float, h: float,
                  t_inf: float, coated: bool, dxi_dT1: float = 0.0, dxi_dsigma: float = 0.0,
                  dsigma_dt: float = 0.0) -> tuple[float, float]:
    """(dT1/dt, dT2/dt) [degC/s]: eqs. 5.29-5.30 with the exact latent heat (MODEL.md 3).

    m1 c1 dT1/dt = V^2/R_el - (T1 - T2)/R_t1 + m1 L_h dxi/dt, with
    dxi/dt = (dxi/dT1) dT1/dt + (dxi/dsigma) dsigma/dt inside a zone, hence
    dT1/dt = (P_in - Q_12 + m1 L_h (dxi/dsigma) dsigma/dt) / (m1 c1 - m1 L_h dxi/dT1);
    m2 c2 dT2/dt = (T1 - T2)/R_t1 - (T2 - T_inf)/R_t2(h). Naked wire: one node, dT2 = 0.
    """
    p_in, q12, q_amb = heat_flows(p, V, T1, T2, r_el, h, t_inf, coated)
    m1lh = p.m1Lh
    dT1 = (p_in - q12 + m1lh * dxi_dsigma * dsigma_dt) / (p.m1c1 - m1lh * dxi_dT1)
    dT2 = (q12 - q_amb) / p.m2c2 if coated else 0.0
    return dT1, dT2


def steady_temperatures(p: Parameters, power: float, h: float, t_inf: float,
                        coated: bool = True) -> tuple[float, float]:
    """Analytic steady state (T1, T2) [degC] of the lumped model for a constant power [W]
    with no transformation: the thermal resistances in series."""
    if coated:
        t2 = t_inf + power * p.R_t2(h)
        return t2 + power * p.R_t1, t2
    return t_inf + power * p.R_w(h), t_inf
