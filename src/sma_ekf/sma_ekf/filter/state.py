"""The filter's state layout, units, default covariances and numerical constants. (Part of
the ``sma_ekf.filter`` package.)
"""

from __future__ import annotations



# --------------------------------------------------------------------------------------
# State layout

#: the filter's own state, in this order (Q and P0 are given in it)
INTERNAL_STATE = ("T1", "T2", "xi_s", "xi_t", "sigma", "h", "noise")
#: the nine reported quantities (MODEL.md 8), order of Estimate.covariance
REPORTED_STATE = ("T1", "T2", "xi_s", "xi_t", "xi", "strain", "r_el", "sigma", "h")
#: units of INTERNAL_STATE (MODEL.md section 1)
INTERNAL_UNITS = ("degC", "degC", "1", "1", "MPa", "W/(m^2 K)", "1")

I_T1, I_T2, I_XS, I_XT, I_S, I_H, I_N = range(7)

#: default process noise per step of t_s (variances, units of INTERNAL_UNITS squared);
#: the noise entry is replaced by the noise model's alpha^2 var(w). See ``tuning`` notes.
DEFAULT_Q = {
    "T1": 1e-5,  # (3.2e-3 degC)^2 per step: zone-timing and latent-heat mismatch
    "T2": 1e-6,  # (1e-3 degC)^2 per step
    "xi_s": 1e-9,  # (3e-5)^2 per step in a transformation zone only
    "xi_t": 1e-9,
    "sigma": 1e-8,  # MPa^2 per step: 0.1 MPa over 100 s as a random walk
    "h": 1e-6,  # (W/(m^2 K))^2 per step
    "noise": 0.0,
}
#: default process noise per step in zone none, away from the transformation zones
#: (``StateEstimator(q_none=...)``): there the model is exact and the fractions do not move
DEFAULT_Q_NONE = {
    "T1": 1e-8,
    "T2": 1e-8,
    "xi_s": 0.0,
    "xi_t": 0.0,
    "sigma": 1e-8,
    "h": 1e-6,
    "noise": 0.0,
}
#: default initial covariance (units of INTERNAL_UNITS squared)
DEFAULT_P0 = {
    "T1": 1e-4,  # (0.01 degC)^2 around T_inf: the wire starts at the (known) ambient
    "T2": 1e-4,
    "xi_s": 1e-10,  # rest state known (fully detwinned above sigma_F_cr)
    "xi_t": 1e-10,
    "sigma": 400.0,  # (20 MPa)^2: the wrong initial loads of P5
    "h": 225.0,  # (15 W/(m^2 K))^2: the wrong initial h of P5
    "noise": 0.0,  # replaced by the stationary noise variance
}
#: measurement underweighting (StateEstimator._underweighted_r): beta and the ratio S_x / S_n
#: above which it applies; beta 0 = the plain EKF update
DEFAULT_UNDERWEIGHTING = 3.0
DEFAULT_UNDERWEIGHTING_RATIO = 0.1
#: white part of the measurement noise [strain^2] when the coloured noise is a state
DEFAULT_R_WHITE = 1e-12

# Steps of the central differences of the fractions' first derivatives (second
# derivatives of the kinetic laws, see the module docstring).
_D2_STEP_T = 1e-4  # [degC]
_D2_STEP_S = 1e-3  # [MPa]


# Initial rest phase (StateEstimator._project_rest): difference step of rest_fractions
# [MPa] and the variance floor kept on the fractions there (positive definiteness).
_REST_FD_STEP = 1e-3
_REST_FRACTION_FLOOR = 1e-14

# Variance of the pseudo-measurement that puts the fractions on an active bound
# (StateEstimator._constrain) [1].
_BOUND_R = 1e-14
_PROJECT_LOWER_BOUNDS = True

# The covariance is symmetrised on every step and its diagonal checked; a full Cholesky
# test (and eigenvalue repair if it fails) runs every this many steps.
_PD_CHECK_EVERY = 50
