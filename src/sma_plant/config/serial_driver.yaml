# Parameters of serial_driver_node (sma_plant): the hardware driver, a drop-in for plant_node.
# Load with:
#   ros2 run sma_plant serial_driver_node --ros-args --params-file $(ros2 pkg prefix sma_plant)/share/sma_plant/config/serial_driver.yaml -p port:=/dev/ttyACM0
# Line protocol: src/sma_plant/PROTOCOL.md. Units: MODEL.md section 1 (V, A, s; strain as a fraction).
/**:
  ros__parameters:
    clock: realtime            # real time only: lockstep is refused (a wire cannot wait)
    port: /dev/ttyACM0         # serial device (the emulator prints its path: python -m sma_plant.emulator)
    baudrate: 921600           # [baud] ignored by USB CDC boards and ptys
    sample_time: 0.005         # [s] expected board sample period (checked against the board's $I)
    watchdog_timeout: 0.03     # [s] 0 V sent when no voltage_cmd arrived for this long
    heartbeat_period: 0.01     # [s] re-send the current command when nothing was sent this long
    reconnect_period: 0.25     # [s] retry opening the port this often while the link is down
    sample_timeout: 0.1        # [s] link reported silent after this long without a valid sample
    current_threshold: 0.001   # [A] resistance = V / I only above max(this, 20 current_noise_std) (else NaN)
    voltage_noise_std: 0.002   # [V] board voltage measurement std (resistance_variance)
    current_noise_std: 0.005   # [A] board current measurement std (resistance_variance)
    strain_max_abs: 0.2        # samples with |strain| beyond this are rejected
    duration: 0.0              # [s] stop after this wall time from the first sample (0 = never)
    start_after_subscribers: 0 # publish nothing until strain has this many subscriptions
    frame_id: sma_wire
    qos_depth: 10
    executor: events           # events | single | lean
    model:
      V_SAT: 1.0               # [V] largest voltage sent (also limited by the board's v_max)
