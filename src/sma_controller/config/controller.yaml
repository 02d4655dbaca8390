# Parameters of controller_node (sma_controller), MODEL.md section 9, thesis 6.2 and 9.1. Load with:
#   ros2 run sma_controller controller_node --ros-args --params-file $(ros2 pkg prefix sma_controller)/share/sma_controller/config/controller.yaml
# Gains are per unit strain error (strain as a fraction) and <= 0: e = eps_ref - eps < 0 asks for heating.
# Everything but sample_time, qos_depth, executor and variable.conditional_integration can be changed
# at run time (validated; bumpless). Switching 'controller' hands the integral term over.
/**:
  ros__parameters:
    controller: variable        # variable (zone-scheduled PID, thesis 9.1) | fixed (reference PID, thesis 6.2)
    # fixed PID (thesis 6.2)
    kp: -200.0                  # [V] proportional gain
    ki: -20.0                   # [V/s] integral gain
    kd: 0.0                     # [V s] derivative gain
    integral_min: -0.08         # [strain s] lower clamp of the integral of e
    integral_max: 0.0           # [strain s] upper clamp of the integral of e
    sample_time: 0.005          # [s] tick period t_s = the controllers' dt (model.t_s is not used)
    qos_depth: 10               # history depth of the loop topics (read-only)
    executor: events            # events | single | lean (read-only)
    # variable PID (thesis 9.1) with the "trim_contract_hold" tuning (issue 15, sma_controller.experiments.protocols_control,
    # the default since session 10): sma_controller.control.pid.VariablePidGains and VariablePidOptions defaults.
    # The "limits" tuning (the defaults before) is the same with hold_ki_trim 0.0, return_after_free_heating false,
    # heat_pending_contraction false and the zone selector's hold_after_free_cooling false; the P6 tuning of issue 5
    # is the limits with contraction_overshoot 8e-4, return_across_zones false, measured_guard 0, measured_clamp 0, hold_ke 2000,
    # hold_deadband 3e-4, hold_short_deadband 3e-4, hold_kc 0. Thesis 9.1 as implemented before the tuning
    # (VariablePidGains.thesis(), VariablePidOptions.thesis()): a_kp -1000.0, hold_margin 2.0,
    # error_source measured, approach false, contraction_overshoot 0.0, return_across_zones false,
    # measured_guard 0.0, measured_clamp 0.0;
    # the zone selector's thesis values are in zone_selector.yaml.
    variable:
      a_kp:                 -5000.0   # [V] zone a: Kp (per unit strain error, <= 0); thesis -1000
      a_ki_high_h:          -200.0    # [V/s] zone a: Ki at h >= h_high
      a_ki_low_h:           -190.0    # [V/s] zone a: Ki at h <= h_low
      a_kd:                 0.0       # [V s] zone a: Kd
      h_low:                5.0       # [W/(m^2 K)] zone a: h of a_ki_low_h
      h_high:               35.0      # [W/(m^2 K)] zone a: h of a_ki_high_h
      t2_cold:              20.0      # [degC] zone a: T2 of t2_factor_cold
      t2_hot:               90.0      # [degC] zone a: T2 of t2_factor_hot
      t2_factor_cold:       3.0       # [-] zone a: gain factor at T2 <= t2_cold
      t2_factor_hot:        1.0       # [-] zone a: gain factor at T2 >= t2_hot
      bc_kp:                -300.0    # [V] zones b, c: Kp
      bc_ki:                -20.0     # [V/s] zones b, c: Ki
      bc_kd:                0.0       # [V s] zones b, c: Kd
      d_kp:                 -10000.0  # [V] zone d: Kp (P only, full voltage)
      e_kp:                 -200.0    # [V] zone e: Kp
      e_ki:                 -20.0     # [V/s] zone e: Ki
      e_kd:                 0.0       # [V s] zone e: Kd
      f_kp:                 -100.0    # [V] zone f: Kp
      f_ki:                 -10.0     # [V/s] zone f: Ki
      g_kp:                 -1000.0   # [V] zone g: Kp on the strain beyond eps_max
      eps_max:              0.06      # [strain fraction] zone g: strain limit eps_MAX (0 < eps_max < 0.2)
      hold_kt:              0.5       # [W/K] zone h: proportional gain on T1
      hold_margin:          0.5       # [degC] zone h: margin above the martensite start on cooling
      hold_cooling_margin:  0.5       # [degC] zone h: margin above the entry T1 after a cooling
      hold_ke:              10000.0   # [degC] zone h: target shift per unit strain error beyond the deadband (P6: 2000)
      hold_deadband:        0.00015   # [strain fraction] zone h: strain error dead zone half-width, wire too long (P6: 3e-4)
      hold_short_deadband:  0.00015   # [strain fraction] zone h: dead zone half-width, wire too short (P6: 3e-4; recovery tuning: 5e-5)
      hold_ki_short:        0.0       # [degC/s] zone h: target falls at this rate per unit strain beyond hold_short_deadband (recovery tuning: 5000)
      hold_kc:              30000.0   # [degC] zone h: target shift per unit strain of creep beyond hold_kc_deadband (P6: 0)
      hold_kc_deadband:     0.00005   # [strain fraction] zone h: dead zone half-width of the creep
      hold_kc_max:          10.0      # [degC] zone h: bound of the creep target shift and of the too-short integral's
      hold_kc_delay:        2.0       # [s] zone h: time after the start of a hold from which its creep is measured
      hold_ki_trim:         3000.0    # [degC/s] zone h: measured trim, target moves at this rate per unit bias-corrected strain error beyond its dead zone (issue 15; limits tuning: 0, off)
      hold_trim_deadband:   0.0003    # [strain fraction] zone h: measured trim dead zone half-width once the move has reached r
      hold_trim_reach:      0.00006   # [strain fraction] zone h: measured trim dead zone half-width until the move has reached r
      hold_trim_max:        15.0      # [degC] zone h: bound of the measured trim's target rise
      hold_trim_max_cool:   3.0       # [degC] zone h: bound of the measured trim's target fall
      hold_trim_cutoff_hz:  0.5       # [Hz] zone h: measured trim reads e + low-pass(measured - estimated error)
      integral_min:         0.0       # [V] lower clamp of the integral term
      integral_max:         1.0       # [V] upper clamp of the integral term
      t_max:                110.0     # [degC] T_MAX: the estimated T1 must not exceed it
      t_max_band:           5.0       # [degC] voltage ceiling falls from V_SAT to 0 over this band below T_MAX
      conditional_integration: true  # anti-windup at the ceiling (read-only)
      # options (extensions of thesis 9.1, P6 tuning)
      error_source:         estimate  # estimate (r - estimated strain) | measured (r - y, thesis 6.2)
      approach:             true      # zone h first finishes the move (ceiling or 0 V); false: thesis
      approach_tolerance:   2.0e-05   # [strain fraction] error at which the approach is complete
      contraction_overshoot: 0.0006   # [strain fraction] a contraction aims at r - this (needs approach; P6: 8e-4)
      return_across_zones:  true      # the finishing elongation stops at r in b/c too (issue 15; P6 tuning: false)
      measured_guard:       1.5e-04   # [strain fraction] approaches also end on the measured error +- this (issue 15; P6: 0)
      measured_clamp:       4.0e-04   # [strain fraction] the error acted on stays within this of the measured error (issue 15; P6: 0)
      measured_cutoff_hz:   2.0       # [Hz] guard and clamp read e + low-pass(measured - estimated error) (issue 15)
      return_after_free_heating: true   # a hold entered from d starts with the return at 0 V, no contraction overshoot (issue 15; limits tuning: false)
      heat_pending_contraction: true   # a contraction not yet at r is heated at the ceiling in b, c, e and h (issue 15; limits tuning: false)
      trim_window_guard: false  # the measured trim does not cool the estimate into its martensite window (issue 15; trim_window tuning: true)
    # calibration excursion (issue 14; README "Calibrating a wire from a recorded bag"): while the reference is NOT
    # active and excursion.start <= k t_s < excursion.start + excursion.duration (k the tick, 1e-9 s tolerance),
    # excursion.voltage open loop, the controller not stepped (the offline ClosedLoop's rest_voltage); 0 V elsewhere
    # before the reference starts. Non-finite inputs (and, variable PID, a bad or stale estimate or zone) still give
    # 0 V. Changeable at run time (duration 0.0 ends it). The bring-up's --excursion S sets start and duration.
    excursion:
      start:    0.0             # [s] start of the excursion in tick time k t_s (>= 0)
      duration: 0.0             # [s] its length (>= 0; 0 = none)
      voltage:  1.0             # [V] its open-loop voltage (0..model.V_SAT; 0 = none)
    model:
      parameter_set: thesis     # thesis (Table 4) | dsc (Table 1); model.<field> overrides it
