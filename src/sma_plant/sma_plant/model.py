"""The actuator model: a NiTiCu wire coated with silicone rubber (no rclpy).

This module is the single place where the physics is written (``MODEL.md`` sections 1-7):

* :class:`Parameters`: the material, geometry and thermal parameters (MODEL.md section 2),
* :func:`strain`, :func:`strain_partials`: the constitutive law (thesis eq. 2.9, MODEL.md 4),
* :func:`resistance`, :func:`resistance_partials`: the electrical resistance (thesis eq. 5.31),
* :func:`plant_zone`: the transformation zones 0-5 with the corrected conditions (MODEL.md 5),
* :func:`fractions`: the continuous kinetics of every zone with their exact derivatives,
* :class:`LawMemory`, :func:`forward_fractions`: the return-point memory (MODEL.md 6),
* :func:`thermal_rates`: the two-node thermal model with exact latent heat (eqs. 5.29-5.35),
* :class:`Actuator`: the simulated plant that integrates all of the above at 200 Hz.

The estimator (``sma_ekf.filter``) calls these functions; it does not copy them.

Units everywhere (MODEL.md section 1): temperatures in degC, stresses and moduli in MPa,
Clausius-Clapeyron slopes in MPa/degC, strain as a dimensionless fraction (0.01 = 1 %),
h in W/(m^2 K), volts, ohms, watts, joules, metres and kilograms.
"""

from __future__ import annotations

import math
import random
from dataclasses import asdict, dataclass, field, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any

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

_PI = math.pi
_HALF_PI = 0.5 * math.pi


class ParameterError(ValueError):
    """A parameter value is invalid; the message names the field and the reason."""


# --------------------------------------------------------------------------------------
# Parameters (MODEL.md section 2)


@dataclass(frozen=True)
class Parameters:
    """Model parameters. Defaults: thesis Table 4 (optimised) + Tables 2, 3 + section 1.6.3.

    Field names follow MODEL.md section 2. Derived quantities (areas, masses, thermal
    resistances) are computed properties so that they can never disagree with the fields.
    """

    # Transformation temperatures [degC] (Table 4)
    M_F: float = 32.08
    M_S: float = 47.0
    A_S: float = 49.4
    A_F: float = 56.6
    # Maximum recoverable strain [fraction]
    eps_L: float = 0.03953
    # Young's moduli of austenite and martensite [MPa]
    D_A: float = 37000.0
    D_M: float = 12500.0
    # Critical stresses of detwinning start / finish [MPa]
    sigma_S_cr: float = 36.7
    sigma_F_cr: float = 136.7
    # Clausius-Clapeyron slopes [MPa/degC]
    C_A: float = 7.4
    C_M: float = 6.7
    # Thermoelastic coefficient [MPa/degC]
    Theta: float = 0.55
    # Two-way retransformation fraction [-]
    chi: float = 0.8
    # NiTi density [kg/m^3]
    density_niti: float = 6540.0
    # Electrical resistivities of austenite / martensite [ohm m]
    rho_A: float = 1.0e-6
    rho_M: float = 0.8e-6
    # NiTi specific heat [J/(kg K)] and latent heat [J/kg]
    c1: float = 836.8
    L_h: float = 24184.0
    # Poisson ratio [-]
    nu: float = 0.33
    # Silicone density [kg/m^3], specific heat [J/(kg K)], conductivity [W/(m K)]
    density_si: float = 1100.0
    c2: float = 1300.0
    k_si: float = 0.2
    # Geometry [m]: wire length, wire diameter, coating thickness
    L0: float = 0.10
    d_wire: float = 0.65e-3
    t_coat: float = 1.0e-3
    # Ambient temperature [degC]
    T_inf: float = 25.0
    # Supply saturation [V] and sample time [s]
    V_SAT: float = 1.0
    t_s: float = 0.005
    # Nominal load [MPa], convection coefficient nominal / range [W/(m^2 K)]
    sigma_nominal: float = 200.0
    h_nominal: float = 15.0
    h_min: float = 5.0
    h_max: float = 35.0

    def __post_init__(self) -> None:
        self.validate()

    # ---- named parameter sets ----------------------------------------------------
    @classmethod
    def thesis(cls) -> Parameters:
        """Thesis Table 4 (the optimised values used for every result): the default."""
        return cls()

    @classmethod
    def dsc(cls) -> Parameters:
        """Thesis Table 1: the un-optimised values from DSC, tensile and recovery tests."""
        return cls(
            M_F=28.88, M_S=42.90, A_S=44.47, A_F=56.84, eps_L=0.055,
            D_A=59780.0, D_M=17920.0, sigma_S_cr=30.0, sigma_F_cr=180.0, C_A=7.0, C_M=6.5,
        )

    @classmethod
    def named(cls, name: str) -> Parameters:
        """``'thesis'`` (Table 4) or ``'dsc'`` (Table 1)."""
        sets = {"thesis": cls.thesis, "table4": cls.thesis, "dsc": cls.dsc, "table1": cls.dsc}
        try:
            return sets[name.lower()]()
        except KeyError:
            raise ParameterError(
                f"unknown parameter set {name!r}; known: thesis, dsc") from None

    # ---- (de)serialisation -----------------------------------------------------------
    def to_dict(self) -> dict[str, float]:
        """All fields as a plain dict of floats (derived quantities excluded)."""
        return {k: float(v) for k, v in asdict(self).items()}

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_dict(cls, values: dict[str, Any], base: Parameters | None = None) -> Parameters:
        """Parameters from a mapping of field names; fields not given keep ``base``'s value.

        Unknown keys are refused (a typo must not silently fall back to a default).
        """
        names = set(cls.field_names())
        unknown = sorted(set(values) - names)
        if unknown:
            raise ParameterError(f"unknown model parameter(s): {', '.join(unknown)}")
        clean: dict[str, float] = {}
        for k, v in values.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ParameterError(f"{k}: expected a number, got {v!r}")
            clean[k] = float(v)
        return replace(base or cls(), **clean)

    @classmethod
    def from_yaml(cls, path: str | Path) -> Parameters:
        """Load a YAML file.

        Accepted layouts: a flat mapping of fields; ``{model: {...}}``, with an optional
        ``parameter_set: dsc`` (inside ``model`` or beside it) as the base; the flattened
        form ``model.A_S: ...``; or a ROS 2 parameter file
        ``{<node or /**>: {ros__parameters: {model: {...}}}}`` as written by
        ``sma_plant.identify`` and loaded by ``plant_node``.
        """
        import yaml

        with open(path, encoding="utf-8") as fh:
            doc = yaml.safe_load(fh) or {}
        if not isinstance(doc, dict):
            raise ParameterError(f"{path}: expected a mapping at the top level")
        return cls.from_mapping(doc)

    @classmethod
    def from_mapping(cls, doc: dict[str, Any]) -> Parameters:
        """See :meth:`from_yaml`; ``doc`` is the already parsed document."""
        # ROS parameter file: a single node key holding ros__parameters.
        for value in doc.values():
            if isinstance(value, dict) and "ros__parameters" in value:
                return cls.from_mapping(value["ros__parameters"])
        dotted = {k[len("model."):]: v for k, v in doc.items() if k.startswith("model.")}
        if dotted:  # flattened ROS form: model.A_S: 49.4, model.parameter_set: dsc
            rest = {k: v for k, v in doc.items() if not k.startswith("model.")}
            nested = dict(rest.get("model") or {})
            nested.update(dotted)
            return cls.from_mapping({"model": nested})
        model_doc = doc.get("model")
        if isinstance(model_doc, dict) and "parameter_set" in model_doc:
            model_doc = dict(model_doc)
            base = cls.named(model_doc.pop("parameter_set"))
            return cls.from_dict(model_doc, base)
        base = cls.named(doc["parameter_set"]) if "parameter_set" in doc else None
        if "model" in doc:
            model = doc["model"]
            if not isinstance(model, dict):
                raise ParameterError("'model' must be a mapping of parameter names")
            return cls.from_dict(model, base)
        flat = {k: v for k, v in doc.items() if k != "parameter_set"}
        return cls.from_dict(flat, base)

    def to_yaml(self, path: str | Path, node_name: str = "/**") -> None:
        """Write a ROS 2 parameter file (``model.<field>`` under ``node_name``)."""
        import yaml

        doc = {node_name: {"ros__parameters": {"model": self.to_dict()}}}
        with open(path, "w", encoding="utf-8") as fh:
            yaml.safe_dump(doc, fh, sort_keys=False)

    # ---- validation --------------------------------------------------------------
    def validate(self) -> None:
        """Raise :class:`ParameterError` naming the first bad field and why."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ParameterError(f"{f.name}: must be a finite number, got {v!r}")
        positive = (
            "eps_L", "D_A", "D_M", "C_A", "C_M", "density_niti", "rho_A", "rho_M", "c1",
            "density_si", "c2", "k_si", "L0", "d_wire", "V_SAT", "t_s", "h_nominal",
            "h_min", "h_max",
        )
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ParameterError(f"{name}: must be > 0, got {getattr(self, name)}")
        nonneg = ("L_h", "t_coat", "sigma_S_cr")
        for name in nonneg:
            if getattr(self, name) < 0.0:
                raise ParameterError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not self.A_S < self.A_F:
            raise ParameterError(f"A_S: must be < A_F (A_S={self.A_S}, A_F={self.A_F})")
        if not self.M_F < self.M_S:
            raise ParameterError(f"M_F: must be < M_S (M_F={self.M_F}, M_S={self.M_S})")
        if not self.sigma_S_cr < self.sigma_F_cr:
            raise ParameterError(
                f"sigma_S_cr: must be < sigma_F_cr ({self.sigma_S_cr} >= {self.sigma_F_cr})")
        if not 0.0 <= self.chi <= 1.0:
            raise ParameterError(f"chi: must be in [0, 1], got {self.chi}")
        if not 0.0 <= self.nu < 0.5:
            raise ParameterError(f"nu: must be in [0, 0.5), got {self.nu}")
        if not self.eps_L < 0.2:
            raise ParameterError(f"eps_L: is a fraction (0.04 = 4 %), got {self.eps_L}")
        if not self.h_min <= self.h_nominal <= self.h_max:
            raise ParameterError(
                f"h_nominal: must lie in [h_min, h_max] = [{self.h_min}, {self.h_max}]")

    # ---- derived quantities (MODEL.md section 2, "check your code against these") ------
    @cached_property
    def a1(self) -> float:
        """Wire radius [m]."""
        return 0.5 * self.d_wire

    @cached_property
    def a2(self) -> float:
        """Outer radius of the coating [m]."""
        return self.a1 + self.t_coat

    @cached_property
    def A0(self) -> float:
        """Wire cross-section [m^2] (3.318e-7 for the thesis wire)."""
        return _PI * self.a1 * self.a1

    @cached_property
    def m1(self) -> float:
        """Wire mass [kg] (2.170e-4)."""
        return self.density_niti * self.A0 * self.L0

    @cached_property
    def m2(self) -> float:
        """Coating mass [kg] (5.702e-4)."""
        return self.density_si * _PI * (self.a2 ** 2 - self.a1 ** 2) * self.L0

    @cached_property
    def m1c1(self) -> float:
        """Wire heat capacity [J/K] (0.1816)."""
        return self.m1 * self.c1

    @cached_property
    def m2c2(self) -> float:
        """Coating heat capacity [J/K] (0.7413)."""
        return self.m2 * self.c2

    @cached_property
    def m1Lh(self) -> float:
        """Latent heat of the whole wire [J] per unit of martensite fraction."""
        return self.m1 * self.L_h

    @cached_property
    def R_t1(self) -> float:
        """Conduction resistance of the coating [K/W], eqs. 5.32, 5.34 (11.18)."""
        if self.t_coat <= 0.0:
            return 0.0
        return math.log(self.a2 / self.a1) / (2.0 * _PI * self.k_si * self.L0)

    def R_t2(self, h: float) -> float:
        """Convection resistance of the coated wire [K/W], eqs. 5.33, 5.35 (80.08 at h=15)."""
        return 1.0 / (2.0 * _PI * self.a2 * h * self.L0)

    def R_w(self, h: float) -> float:
        """Convection resistance of the naked wire [K/W] (MODEL.md section 3)."""
        return 1.0 / (2.0 * _PI * self.a1 * h * self.L0)

    @cached_property
    def geometry_factor(self) -> float:
        """L0 / A0 [1/m]: resistance per unit resistivity at zero strain."""
        return self.L0 / self.A0

    def t_aust(self, T1: float, sigma: float) -> float:
        """Austenitic temperature T_aust = T1 - sigma / C_A [degC] (thesis eq. 7.12)."""
        return T1 - sigma / self.C_A

    def sigma_mart(self, T1: float, sigma: float) -> float:
        """Martensitic stress sigma_mart = sigma - C_M (T1 - M_S) [MPa] (eq. 7.13, with C_M)."""
        return sigma - self.C_M * (T1 - self.M_S)

    def austenite_window(self, sigma: float) -> tuple[float, float]:
        """Wire temperatures [degC] where zone 1 starts and finishes at load ``sigma``."""
        return self.A_S + sigma / self.C_A, self.A_F + sigma / self.C_A

    def martensite_window(self, sigma: float) -> tuple[float, float]:
        """Wire temperatures [degC] where zone 2 starts and finishes on cooling at ``sigma``.

        Only meaningful for ``sigma > sigma_S_cr``; the finish is clipped to M_S below
        ``sigma_F_cr`` (there the rest of the transformation is zone 5'''/3).
        """
        start = self.M_S + (sigma - self.sigma_S_cr) / self.C_M
        finish = self.M_S + (sigma - self.sigma_F_cr) / self.C_M
        return start, max(finish, self.M_S)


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
MEMORY_RULES = (MEMORY_RETURN_POINT, MEMORY_ZONE_ENTRY)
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

    __slots__ = ("anchors", "stamps", "seq", "law", "anchor", "reach")

    def __init__(self) -> None:
        self.anchors: dict[int, tuple[Memory, tuple[float, float]]] = {}
        self.stamps: dict[int, int] = {}
        self.seq = 0
        self.law: int | None = None  # the active law (None in zone 0)
        self.anchor: Memory | None = None
        self.reach: tuple[float, float] = (_NO_REACH, _NO_REACH)

    def copy(self) -> LawMemory:
        m = LawMemory()
        m.anchors = dict(self.anchors)
        m.stamps = dict(self.stamps)
        m.seq, m.law, m.anchor, m.reach = self.seq, self.law, self.anchor, self.reach
        return m

    def candidate(self, p: Parameters, zone: int, entry: Memory
                  ) -> tuple[Memory, tuple[float, float]]:
        """(anchor, reach) that :meth:`activate` would give ``zone`` at the state
        ``entry`` (a Memory of the current state), without changing anything."""
        law = LAW_OF_ZONE.get(zone)
        if law is not None and law == self.law:
            return self.anchor, self.reach
        got = self.anchors.get(law)
        if got is not None and self.stamps.get(law) == self.seq:
            return got
        return entry, law_drivers(p, zone, entry.T1, entry.sigma)

    def activate(self, p: Parameters, zone: int, entry: Memory) -> None:
        """Zone change to ``zone`` at the state ``entry``: the old law is stored (its
        stamp is the current ``seq``), the new one resumes or renews (class docstring)."""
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
            got = (entry, law_drivers(p, zone, entry.T1, entry.sigma))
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
        alpha = 1.0 - math.exp(-2.0 * _PI * self.cutoff_hz * dt)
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
    every anchor renewed at every zone change; bitwise the model before issue 12). On
    both rules ``memory`` (the attribute) is the constitutive law's reference, renewed at
    every zone change (its expression is conserved, so the strain does not depend on it);
    ``kinetics_memory`` is the anchor the active law runs from.
    Voltages outside [0, V_SAT] or non-finite are refused with ValueError: clamping is
    the caller's (node's) job, so that it can report it.
    """

    def __init__(self, params: Parameters | None = None, sigma: float = 200.0,
                 h: float = 15.0, coated: bool = True, t_inf: float | None = 25.0,
                 noise: bool = True, noise_seed: int | None = None,
                 noise_variance: float = 5e-8, noise_cutoff_hz: float = 10.0,
                 internal_dt: float = 0.005, load_substep: float = 0.5,
                 memory: str = DEFAULT_MEMORY) -> None:
        self.params = params or Parameters.thesis()
        p = self.params
        self.memory_rule = check_memory(memory)
        self._rp = memory == MEMORY_RETURN_POINT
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
        self.laws = LawMemory()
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
                anc, reach = laws.candidate(p, zone, cand)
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
                laws.activate(p, zone, mem)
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
