# Parameters of zone_selector_node (sma_controller), MODEL.md section 9. Load with:
#   ros2 run sma_controller zone_selector_node --ros-args --params-file $(ros2 pkg prefix sma_controller)/share/sma_controller/config/zone_selector.yaml
# Units: MODEL.md section 1. All but sample_time, qos_depth and executor can be changed at run time
# (the selector's filters and hold are kept).
/**:
  ros__parameters:
    derivative_cutoff_hz: 50.0     # [Hz] low-pass on the rates of T1 and sigma (thesis 7.5)
    hold_s: 0.1                    # [s] zone hold after a sign change of the strain rate (thesis 7.5)
    xi_tolerance: 0.01             # [fraction] zones f, g: xi within this of 0 or 1 (< 0.5)
    strain_rate_cutoff_hz: 1.0     # [Hz] low-pass on the measured strain rate (hold trigger)
    strain_rate_deadband: 0.002    # [1/s] Schmitt trigger half-width on the strain rate sign
    use_estimator_zone: true       # use the estimator's transformation zone (else computed here)
    # P6 tuning (sma_controller.experiments.protocols_control docstring); MODEL.md 9 / thesis values:
    # hold_after_cooling: false, error_deadband: 0.0, heat_when_too_long: false, leave_hold_beyond: 0.0,
    # hold_after_free_heating: false, hold_after_free_cooling: false
    # (sma_controller.control.zones.THESIS_ZONE_SELECTOR)
    hold_after_cooling: true       # extension: zone h also after a cooling reaches the reference
    error_deadband: 0.0005         # [strain fraction] error band treated as zero (0: MODEL.md table)
    heat_when_too_long: true       # extension (issue 15): b/c with e < -error_deadband gives d (false: MODEL.md, P6)
    # off by default; on in the "recovery" tuning (leave_hold_beyond 0.001, hold_after_free_heating true; README)
    leave_hold_beyond: 0.0         # [strain fraction] extension (issue 15): h is left when e < -this (0: never)
    hold_after_free_heating: false # extension (issue 15): d goes on to e = 0 and enters h (false: d becomes e in the deadband)
    hold_after_free_cooling: true  # extension (issue 15): h also entered from e when an elongation reaches r (trim_contract_hold tuning, the default; limits tuning: false)
    sample_time: 0.005             # [s] tick period t_s = the selector's dt (model.t_s is not used)
    qos_depth: 10                  # history depth of the loop topics (read-only)
    executor: events               # events | single | lean (read-only)
    model:
      parameter_set: thesis        # thesis (Table 4) | dsc (Table 1); model.<field> overrides it
