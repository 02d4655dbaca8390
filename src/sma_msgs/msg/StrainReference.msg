# Strain reference from the reference generator, topic "reference".

# Stamp = time the reference value applies from.
std_msgs/Header header

uint64 tick               # [tick count] tick k this reference value belongs to (1 tick = t_s)
float64 strain            # [dimensionless fraction, 0.01 = 1 %] reference strain eps_ref
uint32 step_index         # [count] increments on every change of the reference value
bool active               # false during the initial (conditioning) delay: controllers output 0 V
