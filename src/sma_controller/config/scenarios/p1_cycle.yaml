# P1 model cycle (MODEL.md section 10, thesis 5.4.1): a 0.8 V step for 100 s, then
# cooling; full austenite and back. 200 MPa, h = 15 W/(m^2 K). Open loop: the
# open_loop_node takes the controller's place; the estimator runs alongside (no zone
# selector, no reference). Offline: python -m sma_controller.experiment p1 --out DIR
# (its metrics are computed from the plant alone; the report of this graph run gives a
# summary and an overview plot).
scenario:
  name: p1_cycle
  description: "P1: 0.8 V for 100 s, then cooling (open loop)"
  protocol: p1
  duration: 300.0         # [s] heating + cooling (the offline default)
  clock: lockstep
  graph: [plant, estimator, open_loop]
common:
  sample_time: 0.005
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 200.0            # [MPa]
  h: 15.0                 # [W/(m^2 K)]
  noise_seed: 1
estimator:
  sigma0: 200.0
  h0: 15.0
  use_zone: false         # no zone selector in this graph
open_loop:
  pulses: [0.0, 100.0]    # [s] on over [0, 100)
  level: 0.8              # [V]
