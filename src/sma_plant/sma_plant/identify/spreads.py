"""The spreads of a wire's parameters that a datasheet and an identification leave open
(issue 14; no rclpy): the priors of the in-situ calibration
(:mod:`sma_plant.identify.insitu`), the Monte Carlo wires of the robustness benchmark and
the unknowns of the estimator's information bound (``sma_controller.experiments``).
(Part of the ``sma_plant.identify`` package.)

:data:`SPREADS`: name -> (parameters moved together (MODEL.md 2 names), ``"abs"`` [their
unit] or ``"rel"`` [fraction], 1-sigma, source). :func:`moved` applies an offset of one
spread, :func:`wire` a set of offsets in units of their 1-sigma.
"""

from __future__ import annotations

from collections.abc import Mapping

from sma_plant.model import Parameters

#: the spreads: name -> (parameters moved together, "abs"/"rel", 1-sigma, source). The
#: robustness benchmark's Monte Carlo draws them normal, truncated at 2 sigma; its grid
#: steps are their 2 sigma.
SPREADS: dict[str, tuple[tuple[str, ...], str, float, str]] = {
    "A_S_A_F": (("A_S", "A_F"), "abs", 0.75,
                "identification of the transformation temperatures from strain-temperature "
                "curves: the window moves as a whole (one offset); 2 sigma = 1.5 degC, the "
                "issue's grid step (thesis Tables 1 vs 4: DSC and the curve fit differ by "
                "up to 4.9 degC, i.e. an unidentified wire is far worse)"),
    "M_S_M_F": (("M_S", "M_F"), "abs", 0.75, "as A_S/A_F, independent offset"),
    "C_A_C_M": (("C_A", "C_M"), "rel", 0.025,
                "Clausius-Clapeyron slopes from curves at 3-5 loads (flexinol: 50-200 MPa): "
                "2 sigma = 5 % (Tables 1 vs 4: 5 % and 3 %)"),
    "eps_L": (("eps_L",), "rel", 0.015,
              "recoverable strain: the identification fits it with a per-curve strain "
              "offset; the fit residual on the five flexinol curves is 0.10-0.15 % strain "
              "RMS (README), i.e. 2.5-4 % of eps_L; 2 sigma = 3 %"),
    "D_A": (("D_A",), "rel", 0.025,
            "moduli: constant-stress curves see them only weakly (identify.py docstring); "
            "tensile-test scatter, 2 sigma = 5 %"),
    "D_M": (("D_M",), "rel", 0.025, "as D_A"),
    "c2": (("c2",), "rel", 0.05,
           "silicone specific heat: datasheets of silicone rubbers give 1.1-1.5 kJ/(kg K); "
           "2 sigma = 10 %"),
    "density_si": (("density_si",), "rel", 0.025,
                   "silicone density (fillers), 2 sigma = 5 %"),
    "L_h": (("L_h",), "rel", 0.05, "latent heat from DSC: 2 sigma = 10 %"),
    "rho_A": (("rho_A",), "rel", 0.025,
              "resistivity: wire-to-wire resistance per length of a datasheet (nominal "
              "value, tolerance not given) taken as 2 sigma = 5 %"),
    "rho_M": (("rho_M",), "rel", 0.025, "as rho_A, independent"),
    "k_Si": (("k_si",), "rel", 0.05, "silicone conductivity, 2 sigma = 10 %"),
    "d_wire": (("d_wire",), "rel", 0.01, "wire diameter tolerance, 2 sigma = 2 %"),
    "T_inf": (("T_inf",), "abs", 1.5, "room temperature not measured: 2 sigma = 3 degC"),
}


def moved(base: Parameters, names: tuple[str, ...], kind: str, step: float) -> dict:
    """The overrides of ``base`` that move the parameters ``names`` by ``step``: added
    (``kind`` "abs", their unit) or relative (``"rel"``, a fraction)."""
    v = base.to_dict()
    return {n: v[n] + step if kind == "abs" else v[n] * (1.0 + step) for n in names}


def wire(base: Parameters, z: Mapping[str, float]) -> Parameters:
    """``base`` with each spread ``name`` of ``z`` moved by z[name] of its 1-sigma."""
    over: dict[str, float] = {}
    for name, zi in z.items():
        keys, kind, std, _src = SPREADS[name]
        over.update(moved(base, keys, kind, float(zi) * std))
    return Parameters.from_dict(over, base)


def offsets(base: Parameters, wire_params: Parameters) -> dict[str, float]:
    """The spreads' offsets of ``wire_params`` from ``base`` in units of their 1-sigma
    (the first parameter of each spread; the inverse of :func:`wire`)."""
    b, w = base.to_dict(), wire_params.to_dict()
    out = {}
    for name, (keys, kind, std, _src) in SPREADS.items():
        k = keys[0]
        d = w[k] - b[k] if kind == "abs" else w[k] / b[k] - 1.0
        out[name] = d / std
    return out


__all__ = ["SPREADS", "moved", "offsets", "wire"]
