# Internal state of the controller for recording, topic "controller/status".
# Gains are per unit strain error: u = kp e + ki integral + kd de/dt, in volts.

# Stamp = tick time (tick * t_s).
std_msgs/Header header

uint64 tick               # [tick count] tick index k
string controller         # "variable" (zone-scheduled PID) or "fixed" (fixed-gain PID)
uint8 zone                # [zone code] control zone, as ControlZone.ZONE_*
float64 reference         # [dimensionless fraction, 0.01 = 1 %] reference strain eps_ref
float64 strain            # [dimensionless fraction, 0.01 = 1 %] strain used by the controller
float64 error             # [dimensionless fraction] e = reference - strain
float64 kp                # [V] proportional gain (volts per unit strain error)
float64 ki                # [V/s] integral gain (volts per unit strain error per second)
float64 kd                # [V s] derivative gain (volt-seconds per unit strain error)
float64 integral          # [s] integral of e dt (strain fraction times seconds)
float64 integral_term     # [V] the integrator state: accumulated ki e dt, clamped
float64 voltage           # [V] commanded voltage after clamping to 0 .. V_SAT
float64 power             # [W] electrical power of the commanded voltage
bool saturated            # true when the output was clamped to 0 or V_SAT
