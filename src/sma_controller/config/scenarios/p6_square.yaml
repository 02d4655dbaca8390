# P6, square reference (MODEL.md section 10, thesis 9.2, figure 94): the variable
# (zone-scheduled) and the fixed PID on the same plant, estimator and reference: square
# 1..3 % strain, period 60 s, 20 s at 3 %, h = 35 W/(m^2 K), 200 MPa, after 120 s of
# parameter conditioning at 0 V. One run per controller (--controller variable|fixed).
# Offline equivalent: python -m sma_controller.experiment p6 --reference square --out DIR
#   python -m sma_controller.bringup p6_square --controller variable --record /tmp/p6v
#   python -m sma_controller.bringup p6_square --controller fixed --record /tmp/p6f
#   python -m sma_controller.report /tmp/p6v /tmp/p6f --out /tmp/p6/report
# (make demo does exactly this). Units: MODEL.md section 1. Floats need a decimal point
# or an exponent (ROS parameters are typed).
scenario:
  name: p6_square
  description: "P6 square: variable vs fixed PID, square 1..3 %, period 60 s, 20 s at 3 %, h = 35"
  protocol: p6
  case: square            # sma_controller.experiments.protocols_control case name
  duration: 420.0         # [s] 120 s conditioning + 5 periods of 60 s
  clock: lockstep
  controller: variable
common:
  sample_time: 0.005      # [s] t_s
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 200.0            # [MPa]
  h: 35.0                 # [W/(m^2 K)]
  noise_seed: 1           # both controllers see the same noise sequence
estimator:
  sigma0: 200.0           # [MPa] correct initial values (P6)
  h0: 35.0                # [W/(m^2 K)]
  # initial variances of P3, P4, P6 (protocols_ekf.P0_CORRECT): 0.01 for sigma and h, the
  # library's defaults for the other states (as StateEstimator(p0={...}) offline); the
  # bring-up expands the mapping into ekf_node's full p0 list
  p0: {sigma: 0.01, h: 0.01}
  use_zone: false         # the estimator picks its own zone, as the offline loop does
zone_selector:            # the P6 tuning's hold settings (the rest: zone_selector.yaml)
  hold_after_cooling: true
  error_deadband: 5.0e-4  # [strain fraction]
controller:               # the P6 tuning of the variable PID (protocols_control.P6_GAINS,
                          # P6_OPTIONS), explicit: controller.yaml's defaults are issue 15's
  variable:
    a_kp: -5000.0         # [V]
    hold_margin: 0.5      # [degC]
    error_source: estimate          # sma_controller.control.pid.VariablePidOptions (P6_OPTIONS)
    approach: true
    approach_tolerance: 2.0e-05     # [strain fraction]
    contraction_overshoot: 6.0e-04  # [strain fraction] the library default (issue 15; P6 tuning: 8e-4)
reference:
  kind: square
  period: 60.0            # [s]
  time_high: 20.0         # [s]
  low: 0.01               # [strain fraction]
  high: 0.03
  delay: 120.0            # [s]
