# Parameters of plant_node (sma_plant). Load with:
#   ros2 run sma_plant plant_node --ros-args --params-file $(ros2 pkg prefix sma_plant)/share/sma_plant/config/plant.yaml
# Units: MODEL.md section 1 (degC, MPa, W/(m^2 K), V, s; strain as a fraction).
/**:
  ros__parameters:
    clock: realtime            # realtime (200 Hz wall loop) | lockstep (publishes /clock)
    sample_time: 0.005         # [s] tick period t_s
    sigma: 200.0               # [MPa] dead load
    h: 15.0                    # [W/(m^2 K)] convection coefficient
    # load_profile: [10.0, 250.0, 60.0, 200.0]  # [s, MPa, ...] load steps (default: constant sigma)
    # h_profile: [30.0, 35.0]  # [s, W/(m^2 K), ...] convection steps (default: constant h)
    coated: true               # silicone coating (false: naked wire)
    t_inf: 25.0                # [degC] ambient temperature
    noise_variance: 5.0e-8     # [strain^2] white noise before the 10 Hz low-pass (MODEL.md 7)
    noise_cutoff_hz: 10.0      # [Hz]
    noise_seed: 1              # -1: random seed
    resistance_voltage_std: 0.002  # [V] self-sensing: simulated voltage measurement std
    resistance_current_std: 0.005  # [A] self-sensing: simulated current measurement std
    resistance_seed: 2         # -1: random seed
    publish_resistance: false  # true: resistance + variance in 'strain' (self-sensing)
    internal_dt: 0.005         # [s] largest internal integration step (Heun)
    watchdog_timeout: 0.035    # [s] realtime: 0 V when no command for this long (kill -> 0 V < 50 ms)
    lockstep_resend_s: 0.5     # [s] lockstep: re-send strain(k) while waiting for its command
    lockstep_clock_every: 1    # [ticks] lockstep: /clock every N ticks (1: each tick; N > 1: coarser ROS time)
    duration: 0.0              # [s] stop after this simulated time (0 = run until stopped)
    publish_state: true        # ground truth on plant/state
    frame_id: sma_wire
    qos_depth: 10
    executor: events           # events | single | lean
    model:
      parameter_set: thesis    # thesis (Table 4) | dsc (Table 1); model.<field> overrides it
      memory: return_point     # MODEL.md 6: return_point (resume a law's anchor, forward only) | zone_entry (thesis rule) | return_point_crossing (issue 14)
