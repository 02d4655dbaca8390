"""State and parameter estimator of the SMA actuator: an extended Kalman filter (no rclpy).

MODEL.md section 8, thesis chapter 7 and appendix A. The estimator's model is the plant
model: every equation is a call to :mod:`sma_plant.model` (``strain_partials``,
``resistance_partials``, ``heat_flows``, ``fractions``, ``plant_zone``, ``Memory``); none
is copied here. Units everywhere: MODEL.md section 1 (degC, MPa, strain as a fraction,
W/(m^2 K), V, ohm).

Design (the choices MODEL.md 8 leaves open, with their reasons):

**State.** Internally the filter carries the *reduced* state

    x = [T1, T2, xi_s, xi_t, sigma, h, n]

(``INTERNAL_STATE``). xi = xi_s + xi_t, the strain eps and R_el are outputs: eps is the
constitutive law (thesis 2.9) of the state with the zone-entry memory, R_el eq. 5.31. The
reported quantities are the nine of MODEL.md 8, in the order
``[T1, T2, xi_s, xi_t, xi, strain, r_el, sigma, h]``, and their 9x9 covariance is
G P G^T with G the exact Jacobian of that output map. Why not integrate eps and R_el as
states (appendix A.13-A.14)? With sigma a random walk (dsigma/dt = 0) the integrated
strain has no dependence on sigma at rest, so sigma would be unobservable during the very
conditioning phase that exists to estimate it (thesis 8.3.5); with the algebraic law the
strain sees sigma/D(xi) directly. The law keeps the invariant
sigma - D eps - Omega xi_S - Theta T1 across every zone change (the memory is taken from
the state and the strain it implies), the same invariant the plant keeps.

``n`` is the coloured measurement noise (MODEL.md 7: white N(0, 5e-8) through a 10 Hz
first-order low-pass). It is modelled exactly as the plant generates it,
n(k+1) = (1 - alpha) n(k) + alpha w(k), alpha = 1 - exp(-2 pi f_c t_s), so the
measurement is y = eps(x) + n + v with a small white v (``r``). Without the augmentation
(``noise_cutoff_hz=None``) the noise is treated as white with R = its variance.

**Discretisation.** ``'heun'`` (default): the plant's own scheme (Heun, one step of
t_s, zone and memory held over the step, exact latent heat of MODEL.md 3), so that from the
true state the prediction equals the plant's step. The fractions are states advanced by
the exact increment of the kinetic law, xi_s(k+1) = xi_s(k) + [f_s(T1(k+1), sigma) -
f_s(T1(k), sigma)], which equals the plant's algebraic fractions when the state lies on
the law and keeps a Kalman correction when it does not. ``'euler'``: forward Euler for
T1 and T2 at t_s (thesis A.9-A.10), same fraction increments.

**Memory (MODEL.md 6, 8; issue 12).** ``memory="return_point"`` (default): the plant's
rule on the estimate's own trajectory, with the plant's code (``LawMemory``,
``forward_fractions``): on a change of the estimator zone the law of the new zone
resumes its anchor and reach when no other law changed a fraction since its last active
step (decided on the estimate), else renews them at the posterior; within a law the
fractions move by the law's increment over the step evaluated at max(driver, reach), so
forward only, with no latent heat while the driver lies behind its reach. The
measurement update moves T1 and sigma (hence the drivers): every reach is moved with
them (``LawMemory.shift``), so that a correction neither consumes nor postpones the
law's progress and the next prediction goes on from the corrected fractions instead of
snapping back onto the anchor's curve. Difference from the plant: the plant splits a
step on which the driver passes its reach at the crossing (``Actuator._heun``); the
estimator does not (its Jacobian would need the crossing time's derivative), which on
such a step puts the latent heat of the whole step at the corrector's rate (about 2e-3
of xi on a reheating after a pause in pure prediction, far less per tick under a dither;
the measurement update corrects it, Q_T1 covers it). ``memory="zone_entry"``: the
thesis rule (every anchor renewed at every zone change), bitwise the filter before
issue 12.

**Random walks.** sigma and h are random walks (thesis A.15-A.16 with process noise).

**Jacobian.** Analytic (chain rule through ``strain_partials``, ``resistance_partials``,
the fractions' exact first derivatives, d(1/R_t2)/dh = 1/(h R_t2(h)), and the Heun
composition). The effective heat capacity m1 c1 - m1 L_h dxi/dT1 of the exact latent heat
needs the *second* derivatives of the kinetic laws, which ``sma_plant.model`` does not
expose: they are central differences of its exact first derivatives (step
``_D2_STEP_T`` / ``_D2_STEP_S``). A test checks the whole Jacobian against central finite
differences of the discrete map in every zone.

**Zones.** Estimator zones (MODEL.md 8): 0 none, 1 a (plant zone 1), 2 b (plant zone 2),
3 c (plant zones 3 and 5''' merged, whose kinetics are the same equations). The zone used
to predict from tick k-1 to k is the one given to :meth:`StateEstimator.step` (the zone
selector's zone of tick k-1, GRAPH.md), or, when ``zone`` is None, the estimator's own
choice by :func:`estimator_zone` on the posterior of tick k-1 with the voltage held over
the step: the plant's rule (``plant_zone`` with dT1 of the sign of the thermal numerator
P_in - Q_12, dsigma = 0) mapped to estimator zones. On a change of that zone the memory
is taken from the posterior before the change (MODEL.md 6). ``Estimate.zone`` is the
estimator's own zone of the new posterior with the last voltage: what the zone selector
reads (``ZoneSelector.update(..., estimator_zone=...)``).

**Tuning (units of MODEL.md 1; Q per step of t_s).** The printed Q and R of thesis A.44-A.46
are in unstated units (and 8x8 for 9 states); these are re-derived. Two process noises:
``q`` inside the transformation zones and for ``zone_noise_hold`` = 1 s after the last one
(chattering at a zone edge), ``q_none`` elsewhere.

* Q_T1 = 1e-5 degC^2, Q_T2 = 1e-6 degC^2 (``q``). The plant and this model are the same
  equations, so the process noise stands for what the estimator cannot reproduce: in
  closed loop the heat balance of a holding wire changes sign with the controller's noise
  almost every tick, and every sign change leaves or re-enters a zone and re-anchors the
  kinetic law (whose slope is zero at entry), so the latent heat taken up by the *wire*
  depends on the exact sequence of zone flips, which an estimated state cannot replay;
  the coating sees it only through T1, hence the smaller Q_T2. Tried on P5 (30 s and
  120 s conditioning) and P3 with Q_T1, Q_T2 from 1e-7 to 1e-4: with Q_T1 below 1e-6 the
  filter is overconfident in T1 during the first actuation and corrects the strain with h
  and sigma instead (h error std 0.4-0.5, sigma bias -0.18 MPa); a larger Q_T2 (1e-5)
  helps the 30 s case a little (h std 0.1 instead of 0.14-0.22) but slows the h
  convergence after the first actuation (P5 case 1: h mean error 0.05 instead of 0.02).
  Away from the zones (``q_none``) the model is exact: Q_T1 = Q_T2 = 1e-8.
* Q_xi_s = Q_xi_t = 1e-9 in ``q``, 0 in ``q_none``: away from the zones the model says
  the fractions do not move, and a fraction random walk there would make sigma
  unobservable (the strain sees sigma/D + eps_L xi_s only as a sum), which is what the
  parameter conditioning relies on.
* Q_sigma = 1e-8 MPa^2 (0.1 MPa of random walk in 100 s), Q_h = 1e-6 (W/(m^2 K))^2
  (0.14 in 100 s), both zones: the load and h are constant in the protocols; the walks
  let the filter forget a wrong start and follow slow drifts. Q_sigma 1e-9..1e-7 gives the
  same P5 figures.
* Noise state: Q_n = alpha^2 * 5e-8, its P0 the stationary variance alpha/(2-alpha) 5e-8
  = 7.8e-9 (std 8.8e-5): the exact model of MODEL.md 7. The white R = 1e-12 strain^2
  (std 1e-6) only keeps S away from 0.
* P0: T1, T2 (0.01 degC)^2: the wire starts at rest at the ambient T_inf, which the model
  takes as known. This matters: at rest the strain sees only sigma - Theta T1 (thesis
  2.9), so the conditioning can determine sigma no better than Theta std(T1); a
  (0.1 degC)^2 prior let T1 and sigma drift together by 0.4 degC / 0.25 MPa at low h (a
  real wire's sigma at rest is as uncertain as its ambient: 0.55 MPa per degC).
  xi_s, xi_t 1e-10 (the rest state, see below); sigma (20 MPa)^2 and h
  (15 W/(m^2 K))^2, the range of the wrong initial values of P5 as one standard
  deviation. A user who knows the initial values passes smaller ones (the P3/P4
  protocols with correct initial values use the thesis's 1e-2 of A.45).
* Initial rest phase: until the first transformation zone the fractions are projected on
  the rest fractions of the estimated load (:meth:`StateEstimator._project_rest`), so
  that a wrong sigma0 below sigma_F_cr (partly twinned rest state: 130 MPa for a 150 MPa
  wire) does not leave a fraction error that the strain would pin on sigma (5.5 MPa bias
  without it).

Consistency is measured, not assumed: on P3-P5 (and the 36-case load / h / wrong-start
sweep of ``sma_controller.experiments.protocols_ekf``) the NIS lies inside the single-sample 95 %
chi^2(1) bounds on 94.9-95.0 % of the ticks, its mean is 1.00, and its 1 s means lie
inside the chi^2(200)/200 bounds on 95-96 % of the windows
(``sma_controller.experiments.protocols_ekf.nis_statistics``).

Alternatives measured on the same runs (P3 h = 5, P4, P5 cases 1-4):

* white noise (``noise_cutoff_hz=None``, R = 5e-8, which is the *long-run* variance of the
  coloured noise, alpha/(2-alpha) 5e-8 (1 + pole)/(1 - pole)): smaller errors (h error
  std 0.016-0.023 instead of 0.04-0.07, T1 zone-1 error 0.05 instead of 0.11 degC; with
  a 30 s conditioning sigma |mean| <= 0.015 MPa, h std <= 0.09) because the large R acts
  as a low-pass on the model mismatch, but S is 6.4 times the real innovation variance:
  NIS mean 0.15, 1 s windows inside their bounds 0 % (single-sample test still 93.6 %).
  Kept as an option; the default is the consistent filter, whose covariance can be
  trusted by the consumers of the estimate.
* ``'euler'``: P5 h error means 0.018-0.026 instead of 0.011-0.018, same otherwise
  (Heun kept: it is the plant's scheme, and the identity test checks it exactly).

**Update.** Joseph form P = (I - K H) P (I - K H)^T + K R K^T, the form filterpy's
``ExtendedKalmanFilter.update`` uses; the filterpy object holds x, P, F, Q, R, K, S, y.
For speed the scalar-measurement case is computed directly (no matrix inverse); with
``use_filterpy_update=True`` filterpy's own update runs instead (same numbers, tested).

**Underweighting** (``underweighting`` beta = 3, ``underweighting_ratio`` 0.1; beta 0 is
the plain EKF update of the thesis). Where the state's share S_x = H_x P_xx H_x^T of the
innovation variance exceeds 0.1 of the rest S_n (the strain noise and its state), the
gain is computed with R + beta S_x instead of R (Lear's underweighting, Zanetti and
D'Souza, JGCD 33(5), 2010), and the Joseph form with the true R gives the covariance of
that smaller gain: a large prior (sigma's (20 MPa)^2 at the start, h after a wrong start)
meets the nonlinear model, and a full linearised update takes more than the
linearisation holds (the estimate converges overconfident). Tuned on the P5 sweep case
200 MPa, h 5 started at h 20 / 220 MPa with noise seeds 2, 3, 5 (figures: README).
Elsewhere S_x << S_n and the update is the plain one. The NIS keeps S = H P H^T + R.

**Consistency and guards.** NIS = innovation^2 / S with S = H P^- H^T + R.
P symmetrised and repaired if it ever loses positive definiteness;
fractions clamped to 0 <= xi_s, xi_t, xi_s + xi_t <= 1; h >= ``h_floor``; non-finite
inputs refused with ValueError before anything is changed; a non-finite result restores
the previous estimate and raises :class:`EstimatorDivergence`.

The package's modules (import from the package; the modules import each other by their full path):

* ``sma_ekf.filter.zones``: Estimator zones and their mapping from the plant's zones.
* ``sma_ekf.filter.state``: The filter's state layout, units, default covariances and
  numerical constants.
* ``sma_ekf.filter.estimator``: The StateEstimator (EKF step, predict, Jacobians) and
  its Estimate.
"""

from sma_ekf.filter.zones import (
    EST_ZONE_NONE,
    EST_ZONE_A,
    EST_ZONE_B,
    EST_ZONE_C,
    EST_ZONES,
    KINETICS,
    estimator_zone_of_plant_zone,
    estimator_zone,
)
from sma_ekf.filter.state import (
    INTERNAL_STATE,
    REPORTED_STATE,
    INTERNAL_UNITS,
    I_T1,
    I_T2,
    I_XS,
    I_XT,
    I_S,
    I_H,
    I_N,
    DEFAULT_Q,
    DEFAULT_Q_NONE,
    DEFAULT_P0,
    DEFAULT_R_WHITE,
    DEFAULT_UNDERWEIGHTING,
    DEFAULT_UNDERWEIGHTING_RATIO,
)
from sma_ekf.filter.estimator import (
    EstimatorDivergence,
    Estimate,
    StateEstimator,
)

__all__ = [
    "EST_ZONE_NONE",
    "EST_ZONE_A",
    "EST_ZONE_B",
    "EST_ZONE_C",
    "EST_ZONES",
    "KINETICS",
    "estimator_zone_of_plant_zone",
    "estimator_zone",
    "INTERNAL_STATE",
    "REPORTED_STATE",
    "INTERNAL_UNITS",
    "I_T1",
    "I_T2",
    "I_XS",
    "I_XT",
    "I_S",
    "I_H",
    "I_N",
    "DEFAULT_Q",
    "DEFAULT_Q_NONE",
    "DEFAULT_P0",
    "DEFAULT_R_WHITE",
    "DEFAULT_UNDERWEIGHTING",
    "DEFAULT_UNDERWEIGHTING_RATIO",
    "EstimatorDivergence",
    "Estimate",
    "StateEstimator",
]
