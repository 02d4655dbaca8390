# Output of the extended Kalman filter, topic "estimate" (MODEL.md section 8).

# Estimator zones (MODEL.md section 8).
uint8 EST_ZONE_NONE = 0   # no transformation
uint8 EST_ZONE_A = 1      # a: austenite transformation (heating)
uint8 EST_ZONE_B = 2      # b: stress-induced martensite (cooling)
uint8 EST_ZONE_C = 3      # c: thermal martensite (plant zone 3 merged with 5''')

# Stamp = tick time (tick * t_s) of the strain sample used in the update.
std_msgs/Header header

uint64 tick               # [tick count] tick index k of the strain sample used in the update
float64 t1                # [degC] estimated wire temperature T1
float64 t2                # [degC] estimated coating temperature T2
float64 xi_s              # [dimensionless fraction, 0..1] estimated stress-induced martensite
float64 xi_t              # [dimensionless fraction, 0..1] estimated thermal martensite
float64 xi                # [dimensionless fraction, 0..1] estimated total martensite
float64 strain            # [dimensionless fraction, 0.01 = 1 %] estimated strain
float64 r_el              # [ohm] estimated electrical resistance
float64 sigma             # [MPa] estimated stress
float64 h                 # [W/(m^2 K)] estimated convection coefficient

# 9x9 estimate covariance P, row-major, in the state order
# [t1, t2, xi_s, xi_t, xi, strain, r_el, sigma, h]; entry (i, j) = P[9 i + j].
float64[81] covariance    # [unit(i) * unit(j)] units of the two states of entry (i, j)

uint8 estimator_zone      # [zone code] estimator zone, one of EST_ZONE_* above
float64 innovation        # [dimensionless fraction] measured minus predicted strain
float64 nis               # [dimensionless] normalised innovation squared
bool stale                # true when no new strain sample arrived for this estimate

# Self-sensing and parameter adaptation (issue 14, sma_ekf.filter.adaptive, ekf_node parameter
# adapt); each correction NaN when not estimated (not in adapt).
float64 nis_resistance    # [dimensionless] NIS of the resistance channel; NaN without a sample
float64 eps_l_correction  # [dimensionless fraction] estimated plant eps_L minus the model's
float64 rho_correction    # [dimensionless] estimated common relative resistivity correction
float64 dt_correction     # [degC] estimated common offset of A_S, A_F, M_S, M_F (plant minus model)
uint8 mismatch            # [bit mask] windowed NIS test in alarm: 1 strain, 2 resistance
# Appended after mismatch (the fields above keep their places); with adapt dT_A / dT_M
# (instead of dT: dt_correction then NaN) and T_inf.
float64 dt_a_correction   # [degC] estimated offset of A_S, A_F (plant minus model)
float64 dt_m_correction   # [degC] estimated offset of M_S, M_F (plant minus model)
float64 t_inf_correction  # [degC] estimated ambient offset: plant's ambient minus ekf t_inf
# Standard deviation of each correction above (square root of its filter variance), same
# unit as the correction; NaN when that correction is not estimated.
float64 eps_l_correction_std  # [dimensionless fraction] std of eps_l_correction
float64 rho_correction_std    # [dimensionless] std of rho_correction
float64 dt_correction_std     # [degC] std of dt_correction
float64 dt_a_correction_std   # [degC] std of dt_a_correction
float64 dt_m_correction_std   # [degC] std of dt_m_correction
float64 t_inf_correction_std  # [degC] std of t_inf_correction
# Appended after the stds above (the fields above keep their places): with adapt c2 and
# P_in, the thermal scales (issue 14), each NaN when not estimated.
float64 c2_correction         # [dimensionless] estimated relative error of the coating's heat capacity m2 c2 (plant / model - 1)
float64 p_in_correction       # [dimensionless] estimated relative error of the Joule heat V^2/R_el the wire takes up (plant / model - 1)
float64 c2_correction_std     # [dimensionless] std of c2_correction
float64 p_in_correction_std   # [dimensionless] std of p_in_correction
