# P3 open-loop estimator test (MODEL.md section 10, thesis 8.1.2), h = 15 W/(m^2 K):
# 1 V pulses after 60 s, correct initial values. The pulse train is the offline runner's
# (sma_controller.experiments.protocols_ekf.pulse_schedule: on until T1 >= A_F(sigma) + 5 degC, off
# until 5 degC below the end of the martensite transformation), computed by the bring-up
# for the run's duration. h = 5 or 35: -p plant.h=5.0 -p estimator.h0=5.0.
# Offline: python -m sma_controller.experiments.protocols_ekf p3 --h 15 --out DIR
scenario:
  name: p3_h15
  description: "P3: open-loop 1 V pulse train after 60 s, h = 15, correct initial values"
  protocol: p3
  case: p3_h15
  duration: 600.0
  clock: lockstep
  graph: [plant, estimator, open_loop]
  open_loop_schedule:
    kind: p3_pulses
    start: 60.0           # [s]
  report:
    transient: 0.0        # [s] statistics over the whole run (thesis 8.1)
common:
  sample_time: 0.005
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 200.0
  h: 15.0
  noise_seed: 1
estimator:
  sigma0: 200.0
  h0: 15.0
  # initial variances of P3, P4, P6 (protocols_ekf.P0_CORRECT): 0.01 for sigma and h, the
  # library's defaults for the other states (as StateEstimator(p0={...}) offline); the
  # bring-up expands the mapping into ekf_node's full p0 list
  p0: {sigma: 0.01, h: 0.01}
  use_zone: false
open_loop: {}
