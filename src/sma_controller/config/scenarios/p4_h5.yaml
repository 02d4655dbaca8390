# P4 closed-loop estimator test (MODEL.md section 10, thesis 8.2.1), h = 5 W/(m^2 K):
# the fixed PID on random steps in 1..3 % strain, 120 s each, after 120 s of conditioning,
# correct initial values. h = 35: -p plant.h=35.0 -p estimator.h0=35.0.
# Offline: python -m sma_controller.experiments.protocols_ekf p4 --h 5 --out DIR
scenario:
  name: p4_h5
  description: "P4: fixed PID on random steps 1..3 %, 120 s each, h = 5"
  protocol: p4
  case: p4_h5
  duration: 720.0         # [s] 120 s delay + 5 steps of 120 s
  clock: lockstep
  controller: fixed
  report:
    transient: 0.0
common:
  sample_time: 0.005
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 200.0
  h: 5.0
  noise_seed: 1
estimator:
  sigma0: 200.0
  h0: 5.0
  # initial variances of P3, P4, P6 (protocols_ekf.P0_CORRECT): 0.01 for sigma and h, the
  # library's defaults for the other states (as StateEstimator(p0={...}) offline); the
  # bring-up expands the mapping into ekf_node's full p0 list
  p0: {sigma: 0.01, h: 0.01}
  use_zone: false
zone_selector: {}
controller: {}
reference:
  kind: random
  step_length: 120.0      # [s]
  low: 0.01
  high: 0.03
  delay: 120.0
  seed: 1                 # the offline runner seeds the steps with the case's seed
