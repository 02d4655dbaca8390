# P5, case 3 (MODEL.md section 10, thesis 8.3.3): the estimator starts from wrong values of
# h and sigma, h0f = h0 - 10 = 5 W/(m^2 K), sigma0f = sigma0 - 20 = 180 MPa (h0 = 15,
# sigma0 = 200); the fixed PID follows a square reference 1..3 % strain, period 120 s,
# 40 s at 3 %, after 120 s of parameter conditioning at 0 V.
# Offline equivalent: python -m sma_controller.experiment p5 (case p5_case3).
#   python -m sma_controller.bringup p5_case3 --record /tmp/p5c3
#   python -m sma_controller.report /tmp/p5c3 --out /tmp/p5c3/report
# Units: MODEL.md section 1 (strain as a fraction, MPa, W/(m^2 K), s). Floats need a
# decimal point or an exponent: ROS parameters are typed (200 is an integer).
scenario:
  name: p5_case3
  description: "P5 case 3: wrong initial h (5) and sigma (180 MPa), fixed PID, square 1..3 %"
  protocol: p5            # the report computes the metrics and plots of this protocol
  case: p5_case3          # the offline case (sma_controller.experiments.protocols_ekf.p5_cases)
  duration: 600.0         # [s] simulated: 120 s conditioning + 4 periods of 120 s
  clock: lockstep         # default of --clock
  controller: fixed       # P3-P5 use the fixed reference PID (MODEL.md 9)
  # report: {transient: 140.0}  # [s] statistics after the transient; default as the
  #                              # offline runner: 140 s + (reference delay - 120 s)
common:                   # given to every node
  sample_time: 0.005      # [s] t_s
  model:
    memory: return_point  # MODEL.md 6: return_point (default) | zone_entry (thesis); plant and estimator
plant:                    # sma_plant/config/plant.yaml
  sigma: 200.0            # [MPa] dead load sigma0
  h: 15.0                 # [W/(m^2 K)] h0
  noise_seed: 1           # seed of the strain noise (the offline runner's default seed)
estimator:                # sma_ekf ekf_node
  sigma0: 180.0           # [MPa] initial estimate sigma0f = sigma0 - 20
  h0: 5.0                 # [W/(m^2 K)] initial estimate h0f = h0 - 10
  # p0: library defaults: variances 400 MPa^2 (sigma) and 225 (W/(m^2 K))^2 (h)
  use_zone: false         # the estimator picks its own zone, as the offline loop does
                          # (sma_controller.experiments.loop.ESTIMATOR_ZONE_FROM_SELECTOR = False)
zone_selector: {}
controller: {}            # controller: fixed comes from scenario.controller / --controller
reference:                # sma_controller reference_node
  kind: square
  period: 120.0           # [s]
  time_high: 40.0         # [s] at 'high' at the start of each period
  low: 0.01               # [strain fraction] 1 %
  high: 0.03              # [strain fraction] 3 %
  delay: 120.0            # [s] conditioning: controller at 0 V, reference inactive
