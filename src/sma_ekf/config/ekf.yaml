# Parameters of ekf_node (sma_ekf). Load with:
#   ros2 run sma_ekf ekf_node --ros-args --params-file $(ros2 pkg prefix sma_ekf)/share/sma_ekf/config/ekf.yaml
# Units: MODEL.md section 1 (degC, MPa, W/(m^2 K), V, s; strain as a fraction).
/**:
  ros__parameters:
    clock: realtime            # realtime (latest zone) | lockstep (wait for zone(k-1))
    sample_time: 0.005         # [s]
    sigma0: 200.0              # [MPa] initial load estimate
    h0: 15.0                   # [W/(m^2 K)] initial convection estimate
    t_inf: 25.0                # [degC] ambient temperature = initial T1, T2
    conditioning_delay: 120.0  # [s] 0 V before actuation (thesis 8.3.5); enforced by the reference
    # q: [...]                 # process noise per step, order T1, T2, xi_s, xi_t, sigma, h, noise
    # p0: [...]                # initial covariance, same order (diagonal: 7 values, full: 49)
    r: 0.0                     # [strain^2] white measurement noise (0 = tuned default)
    noise_variance: 5.0e-8     # [strain^2] strain noise before the low-pass (MODEL.md 7)
    noise_cutoff_hz: 10.0      # [Hz] noise low-pass (0 = white noise model)
    discretisation: heun       # heun (the plant's scheme) | euler (thesis)
    underweighting: 3.0        # beta of the measurement underweighting (0 = plain EKF update)
    underweighting_ratio: 0.1  # S_x / S_n above which it applies
    use_zone: false            # true: predict with the zone selector's zone(k-1); false: own zone
    voltage_source: applied    # applied (StrainMeasurement.voltage_applied) | command (voltage_cmd)
    strain_timeout: 0.05       # [s] realtime: coast when strain is missing this long
    strain_max_abs: 0.2        # strain samples beyond this magnitude are rejected
    nis_window: 2000           # [ticks] window of the NIS consistency figure
    use_resistance: true       # fuse StrainMeasurement.resistance when a sample carries it
    r_resistance_model: 1.0e-8 # [ohm^2] model variance added to each resistance sample
    adapt: [""]                # parameter corrections: eps_L, rho, dT or dT_A + dT_M, T_inf ([""] = none; see README)
    mismatch_window: 200       # [samples] window of the per-channel NIS mismatch test
    mismatch_hold: 10.0        # [s] WARN when a channel's windowed NIS stays inconsistent this long
    qos_depth: 10
    executor: events
    model:
      parameter_set: thesis    # must match the plant (or the real wire's identified set)
      memory: return_point     # MODEL.md 6: return_point (resume a law's anchor, forward only) | zone_entry (thesis rule) | return_point_crossing (issue 14)
