# P2 coating effect (MODEL.md section 10, thesis 5.4.4): the wire heated at V_SAT until
# T1 = A_F + sigma / C_A + 4 degC, then left to cool; coated here, h = 20 W/(m^2 K).
# The naked wire and h = 5: -p plant.coated=false, -p plant.h=5.0 -p estimator.h0=5.0.
# The switch-off time is computed before the run on the noise-free plant (the measurement
# noise does not change the temperature), so the open-loop node holds one pulse.
# Offline: python -m sma_controller.experiment p2 --out DIR (heating time, cooling time,
# energy, peak T2 per wire and h); the graph report gives a summary and an overview plot.
scenario:
  name: p2_coating
  description: "P2: coated wire heated to A_F(sigma) + 4 degC at V_SAT, then cooled, h = 20"
  protocol: p2
  duration: 200.0         # [s]
  clock: lockstep
  graph: [plant, estimator, open_loop]
  open_loop_schedule:     # computed by the bring-up (bringup.open_loop_pulses)
    kind: p2_heat
    margin: 4.0           # [degC] above A_F + sigma / C_A
    level: 1.0            # [V]
common:
  sample_time: 0.005
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 200.0
  h: 20.0
  coated: true
  noise_seed: 1
estimator:
  sigma0: 200.0
  h0: 20.0
  use_zone: false
open_loop: {}
