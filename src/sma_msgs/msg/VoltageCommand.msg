# Heating voltage command from the controller, topic "voltage_cmd".
# The plant holds it over [k, k+1) (GRAPH.md, tick order).

# Stamp = time of the strain sample this command answers.
std_msgs/Header header

uint64 tick               # [tick count] tick k of the strain sample this command answers
float64 voltage           # [V] commanded voltage, 0 .. V_SAT (V_SAT = 1.0 V by default)
