# One strain sample of the SMA actuator, published once per tick (MODEL.md section 7).
# Published by the simulated plant or by the hardware driver on topic "strain".

# Stamp = tick time (tick * t_s); frame_id names the actuator.
std_msgs/Header header

uint64 tick               # [tick count] tick index k; 1 tick = sample time t_s (0.005 s)
float64 strain            # [dimensionless fraction, 0.01 = 1 %] measured strain eps(k)
float64 voltage_applied   # [V] voltage the plant/driver held over the last tick [k-1, k)
float64 current           # [A] measured wire current; NaN when not measured
float64 resistance        # [ohm] measured wire resistance V/I (self-sensing); NaN when not measured
float64 resistance_variance  # [ohm^2] variance of resistance (sma_plant.self_sensing noise model); NaN when not measured
