"""Constitutive law (MODEL.md section 4): modulus, strain and its partials, rest fractions
and rest strain, the wire's electrical resistance. (Part of the ``sma_plant.model``
package.)
"""

from __future__ import annotations

import math

from sma_plant.model.parameters import Parameters, _PI
from sma_plant.model.kinetics import Memory

# --------------------------------------------------------------------------------------
# Constitutive law and resistance


def modulus(p: Parameters, xi: float) -> float:
    """Young's modulus D(xi) = D_A + xi (D_M - D_A) [MPa] (thesis 2.3.1)."""
    return p.D_A + xi * (p.D_M - p.D_A)


def strain(p: Parameters, sigma: float, T1: float, xi_s: float, xi_t: float,
           mem: Memory) -> float:
    """Strain [fraction] from the constitutive law, thesis eq. 2.9 (MODEL.md section 4).

    eps = [sigma - sigma_i + D(xi_i) eps_i - Omega(xi) xi_S + Omega(xi_i) xi_Si
           - Theta (T1 - T1_i)] / D(xi),  Omega(xi) = -eps_L D(xi),  xi = xi_S + xi_T.
    """
    dD = p.D_M - p.D_A
    D = p.D_A + (xi_s + xi_t) * dD
    Di = p.D_A + (mem.xi_s + mem.xi_t) * dD
    num = (sigma - mem.sigma + Di * mem.eps + p.eps_L * (D * xi_s - Di * mem.xi_s)
           - p.Theta * (T1 - mem.T1))
    return num / D


def strain_partials(p: Parameters, sigma: float, T1: float, xi_s: float, xi_t: float,
                    mem: Memory) -> tuple[float, float, float, float, float]:
    """eps and its partial derivatives (d/dsigma [1/MPa], d/dT1 [1/degC], d/dxi_s, d/dxi_t).

    Exact derivatives of :func:`strain` with the zone memory held constant.
    """
    eps = strain(p, sigma, T1, xi_s, xi_t, mem)
    dD = p.D_M - p.D_A
    D = p.D_A + (xi_s + xi_t) * dD
    common = (p.eps_L * xi_s - eps) * dD / D
    return eps, 1.0 / D, -p.Theta / D, p.eps_L + common, common


def rest_fractions(p: Parameters, sigma: float) -> tuple[float, float]:
    """(xi_s, xi_t) of the fully martensitic rest state at load ``sigma`` (MODEL.md 6).

    Twinned below sigma_S_cr, fully detwinned above sigma_F_cr, and in between the
    detwinned share follows the same cosine law as the stress-induced kinetics (Brinson),
    so the rest state is continuous in sigma.
    """
    if sigma <= p.sigma_S_cr:
        xs = 0.0
    elif sigma >= p.sigma_F_cr:
        xs = 1.0
    else:
        r = (sigma - p.sigma_S_cr) / (p.sigma_F_cr - p.sigma_S_cr)
        xs = 0.5 - 0.5 * math.cos(_PI * r)
    return xs, 1.0 - xs


def rest_strain(p: Parameters, sigma: float, xi_s: float, xi_t: float) -> float:
    """Strain of a rest state [fraction]: eq. 2.9 from the stress-free, twinned state.

    With sigma_i = 0, eps_i = 0, xi_Si = 0 and T1 = T1_i the law gives
    eps = sigma / D(xi) + eps_L xi_S (5.55 % at 200 MPa with Table 4).
    """
    return sigma / modulus(p, xi_s + xi_t) + p.eps_L * xi_s


def resistance(p: Parameters, eps: float, xi: float) -> float:
    """Electrical resistance [ohm], thesis eq. 5.31.

    R_el = L0 (1 + eps) / (A0 (1 - nu eps)^2) * (rho_A + xi (rho_M - rho_A)).
    """
    c = 1.0 - p.nu * eps
    return p.geometry_factor * (1.0 + eps) / (c * c) * (p.rho_A + xi * (p.rho_M - p.rho_A))


def resistance_partials(p: Parameters, eps: float, xi: float) -> tuple[float, float, float]:
    """R_el [ohm] and its derivatives d/deps [ohm], d/dxi [ohm] (eq. 5.31)."""
    c = 1.0 - p.nu * eps
    geo = p.geometry_factor * (1.0 + eps) / (c * c)
    rho = p.rho_A + xi * (p.rho_M - p.rho_A)
    r = geo * rho
    return r, r * (1.0 / (1.0 + eps) + 2.0 * p.nu / c), geo * (p.rho_M - p.rho_A)
