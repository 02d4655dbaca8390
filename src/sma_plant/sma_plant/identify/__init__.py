"""Parameter identification from measured strain-temperature curves (no rclpy).

The thesis tuned its model by hand until simulated strain recovery curves at constant
load matched measured ones (thesis 5.4.2, figure 32, Table 4). This module automates it:

* :func:`read_curve` reads one measured curve (one heating and the cooling back at a
  dead load): the flexinol format (header ``Temperature Strain Stress``, whitespace
  separated) or CSV (header ``temperature,strain,stress``, optionally ``time``).
* :class:`KineticsStepper` runs the plant's transformation kinetics quasi-statically at a
  prescribed wire temperature T1 and stress: the zone from :func:`sma_plant.model.plant_zone`,
  the zone-entry memory as in ``Actuator._substep`` (MODEL.md section 6), the fractions
  from :func:`sma_plant.model.fractions` and the strain from :func:`sma_plant.model.strain`.
  No equation is copied here; the thermal model plays no part (quasi-static = infinitely
  slow heating, so T1 is the measured temperature). Memory rule (MODEL.md 6, issue 12):
  the stepper renews the anchor at every zone change (the zone-entry rule). On the paths
  the identification simulates (monotone branches, each zone entered once per branch and
  re-entered only after another law has transformed: a heating after a cooling) the
  return-point rule renews every anchor at the same steps and every law only advances,
  so both rules give the same strains (``test_identify`` checks the stepper against a slow
  ``Actuator`` cycle on both rules); the identification therefore has no memory option.
* :func:`simulate_curve` simulates a curve's heating and cooling branches at its stress,
  :func:`synthesize_curves` generates noisy curves from known parameters (for tests).
* :func:`fit` identifies A_S, A_F, M_S, M_F, C_A, C_M, eps_L, D_A, D_M, sigma_S_cr,
  sigma_F_cr and Theta (any subset, or chi, via ``names``) with
  ``scipy.optimize.least_squares`` (bounded, robust loss, multi-start), and
  :func:`write_outputs` writes ``params.yaml`` (a ROS 2 parameter file that
  ``Parameters.from_yaml`` and ``plant_node`` load), ``fit.json`` and ``overlay.png``
  (thesis figure 32 style).

Command line::

    python -m sma_plant.identify CURVES... --out DIR [--fit NAMES] [--fix NAME=VALUE]
        [--bound NAME=LO:HI] [--base thesis|dsc|FILE.yaml] [--start cycled|rest]
        [--max-points N] [--starts N] [--max-nfev N] [--loss soft_l1] [--f-scale 1e-3]

Parameters not fitted keep the ``--base`` values (thesis Table 4 by default: the thermal,
electrical and geometric fields are not seen by strain-temperature curves).

Choices (MODEL.md leaves them to the implementer; written down here):

* Stress of a curve: the median of the logged stress [MPa] (robust to the logging noise
  of the dead-load cell; the load is nominally constant).
* Strain is measured from the hot (fully austenitic) length, so the model's absolute
  strain is unknown up to a constant per curve: a per-curve offset c is eliminated
  analytically by least squares, c = mean(measured - simulated) over the points used
  (variable projection). The robust loss then acts on the offset-corrected residuals.
* Branches: a curve is split at its (first) maximum temperature into the heating branch
  (up to and including the maximum) and the cooling branch (after it). Each branch is
  simulated along a monotone path through its sorted temperatures, so that measurement
  noise on the temperature cannot make the kinetics leave and re-enter a zone (a re-entry
  restarts the cosine law from the new entry point, MODEL.md section 5, which a real
  slow heating does not do).
* Zone entries are placed exactly on the zone boundaries (the temperatures of
  ``Parameters.austenite_window`` / ``martensite_window``, M_S, M_F are inserted into the
  path, a hair inside the new zone). This is the limit of ``Actuator`` at infinitely slow
  heating, and it makes the simulated strain a continuous (C1 inside a regime) function of
  the transformation temperatures, so that finite-difference Jacobians are meaningful.
* Start state: ``start="cycled"`` (default) starts from the model's rest state
  (MODEL.md section 6) at the curve's lowest heating temperature, runs one unrecorded
  heating and cooling cycle over the curve's temperature range and then the measured
  heating and cooling: a trained wire measured under a dead load starts its heating
  from the state its previous cooling at that load left. ``start="rest"`` starts the
  measured heating directly from the rest state.
* Fitted set: the issue's list plus Theta (see :data:`DEFAULT_FIT`). Constant-stress
  curves with per-curve offsets see the moduli only through (1/D_M - 1/D_A) sigma and
  Theta / D, so D_A and D_M are bounded to NiTi-like ranges; parameters that end on a
  bound are listed in ``fit.json`` (``at_bound``) and warned about. On the five Flexinol
  curves D_M ends on its upper bound and sigma_S_cr on 0: hold them (``--fix``) at
  tensile-test values if you have them.

Units: MODEL.md section 1 (degC, MPa, MPa/degC, strain as a fraction).

The package's modules (import from the package; the modules import each other by their full path):

* ``sma_plant.identify.curves``: Measured curves: the Curve type and the file reader.
* ``sma_plant.identify.simulate``: Simulated curves from a parameter set: the kinetics
  stepper, branch and curve simulation, synthetic data.
* ``sma_plant.identify.fitting``: The fit: parameter coordinates and bounds, residuals,
  shape guess, the least-squares fit and its result.
* ``sma_plant.identify.cli``: ``python -m sma_plant.identify``: outputs, overlay plot
  and the CLI.
* ``sma_plant.identify.spreads``: what an identification leaves open: the parameter
  spreads (issue 14) and the wires they span.
* ``sma_plant.identify.insitu``: the in-situ calibration of a wire from its own
  closed-loop run (MAP fit of sigma, h and the spreads to applied voltage and measured
  strain; issue 14).
"""

from sma_plant.identify.curves import (
    Curve,
    read_curve,
)
from sma_plant.identify.simulate import (
    KineticsStepper,
    boundary_temperatures,
    simulate_branches,
    simulate_curve,
    synthesize_curves,
)
from sma_plant.identify.fitting import (
    DEFAULT_FIT,
    TRANSFORMATION_FIT,
    DEFAULT_BOUNDS,
    CurveFit,
    FitResult,
    residuals,
    evaluate,
    shape_guess,
    fit,
)
from sma_plant.identify.fitting import _Coordinates as _Coordinates
from sma_plant.identify.cli import (
    write_outputs,
    plot_overlay,
    main,
)

__all__ = [
    "Curve",
    "read_curve",
    "KineticsStepper",
    "boundary_temperatures",
    "simulate_branches",
    "simulate_curve",
    "synthesize_curves",
    "DEFAULT_FIT",
    "TRANSFORMATION_FIT",
    "DEFAULT_BOUNDS",
    "CurveFit",
    "FitResult",
    "residuals",
    "evaluate",
    "shape_guess",
    "fit",
    "write_outputs",
    "plot_overlay",
    "main",
]
