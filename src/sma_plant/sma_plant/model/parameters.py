"""The parameter set of the actuator (MODEL.md sections 1-2: units, thesis defaults), its
checks and YAML form. (Part of the ``sma_plant.model`` package.)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from functools import cached_property
from pathlib import Path
from typing import Any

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
