# P6, random steps (MODEL.md section 10, thesis 9.2, figure 95): variable vs fixed PID on
# random steps in 1..3 % strain, 60 s each, h = 20 W/(m^2 K), 200 MPa, 120 s conditioning.
# One run per controller; report both bags together (see p6_square.yaml).
# Offline: python -m sma_controller.experiment p6 --reference random --out DIR
scenario:
  name: p6_random
  description: "P6 random: variable vs fixed PID, random steps 1..3 %, 60 s each, h = 20"
  protocol: p6
  case: random
  duration: 600.0         # [s] 120 s + 8 steps of 60 s
  clock: lockstep
  controller: variable
common:
  sample_time: 0.005
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 200.0
  h: 20.0
  noise_seed: 1
estimator:
  sigma0: 200.0
  h0: 20.0
  # initial variances of P3, P4, P6 (protocols_ekf.P0_CORRECT): 0.01 for sigma and h, the
  # library's defaults for the other states (as StateEstimator(p0={...}) offline); the
  # bring-up expands the mapping into ekf_node's full p0 list
  p0: {sigma: 0.01, h: 0.01}
  use_zone: false
zone_selector:
  hold_after_cooling: true
  error_deadband: 5.0e-4
controller:
  variable:
    a_kp: -5000.0
    hold_margin: 0.5
    error_source: estimate          # sma_controller.control.pid.VariablePidOptions (P6_OPTIONS)
    approach: true
    approach_tolerance: 2.0e-05     # [strain fraction]
    contraction_overshoot: 6.0e-04  # [strain fraction] the library default (issue 15; P6 tuning: 8e-4)
reference:
  kind: random
  step_length: 60.0
  low: 0.01
  high: 0.03
  delay: 120.0
  seed: 1
