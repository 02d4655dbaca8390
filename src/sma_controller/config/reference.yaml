# Parameters of reference_node (sma_controller). Load with:
#   ros2 run sma_controller reference_node --ros-args --params-file $(ros2 pkg prefix sma_controller)/share/sma_controller/config/reference.yaml
# Strain is a FRACTION (0.03 = 3 %): values above 0.2 are refused as percent.
# Defaults: protocol P6 square (MODEL.md 10) with the thesis's 120 s initial delay (8.3.5).
# All but sample_time, qos_depth and executor can be changed at run time (the generator is rebuilt).
/**:
  ros__parameters:
    kind: square          # square | random | constant | csv
    period: 60.0          # [s] square: period (> 0)
    time_high: 20.0       # [s] square: time at 'high' at the start of each period (0 < time_high <= period)
    low: 0.01             # [strain fraction] square, random: low value, also the rest value during the delay
    high: 0.03            # [strain fraction] square, random: high value (> low)
    delay: 120.0          # [s] initial delay: reference inactive, controllers give 0 V
    step_length: 120.0    # [s] random: length of each step
    seed: 0               # random: seed of numpy.random.default_rng (>= 0)
    value: 0.02           # [strain fraction] constant: value
    csv_path: ""          # csv: file of 'time [s], value [strain fraction]' rows
    sample_time: 0.005    # [s] tick period t_s: tick k is at t = k * t_s (read-only)
    qos_depth: 10         # history depth of the loop topics (read-only)
    executor: events      # events | single | lean (read-only)
