# A user-written scenario (copy it, edit it, run it):
#   python -m sma_controller.bringup path/to/my_scenario.yaml --record runs/mine
#   python -m sma_controller.report runs/mine --out runs/mine/report
# Every section below is optional except 'scenario'. A node section holds that node's ROS
# parameters (the same names as src/<pkg>/config/<node>.yaml; nested maps or dotted keys,
# e.g. model: {A_S: 50.0} or model.A_S: 50.0). 'common' goes to every node (only the
# nodes that declare a parameter use it). The bring-up adds clock, use_sim_time, the
# plant's duration and the controller's kind from the command line. Units: MODEL.md
# section 1 (strain as a FRACTION: 0.025 = 2.5 %). Floats need a decimal point or an
# exponent: ROS parameters are typed and 200 is an integer.
#
# This one: a heavier load that steps during the run, a draughty room (h rises), the
# estimator started 15 MPa and 5 W/(m^2 K) off with 30 s of conditioning, the variable
# PID on a slow square between 1.5 % and 2.5 %.
scenario:
  name: example_user
  description: "user example: load step 220 -> 240 MPa, h 15 -> 25, square 1.5..2.5 %"
  protocol: ""            # no offline protocol: the report gives a summary and a plot
  duration: 300.0         # [s] simulated (--duration overrides)
  clock: lockstep         # lockstep | realtime (--clock overrides)
  controller: variable    # variable | fixed (--controller overrides)
  graph: [plant, estimator, zone_selector, controller, reference]   # the default
common:
  sample_time: 0.005      # [s]
  model:
    parameter_set: thesis # thesis (Table 4) | dsc (Table 1); every node must agree
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:
  sigma: 220.0            # [MPa] load before the first step of load_profile
  load_profile: [150.0, 240.0]     # [s, MPa, ...] 240 MPa from t = 150 s
  h: 15.0                 # [W/(m^2 K)]
  h_profile: [200.0, 25.0]         # [s, W/(m^2 K), ...]
  t_inf: 25.0             # [degC]
  noise_seed: 7
estimator:
  sigma0: 205.0           # [MPa] initial estimate (truth 220)
  h0: 10.0                # [W/(m^2 K)] initial estimate (truth 15)
  conditioning_delay: 30.0
  use_zone: false
zone_selector: {}
controller:
  variable:
    t_max: 105.0          # [degC] T_MAX
reference:
  kind: square            # square | random | constant | csv (csv_path: a file of t, value rows)
  period: 80.0            # [s]
  time_high: 40.0         # [s]
  low: 0.015
  high: 0.025
  delay: 30.0             # [s] 0 V conditioning before the reference starts
