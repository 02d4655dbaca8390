# Control zone chosen by the zone selector, topic "zone" (MODEL.md section 9).

# Control zones (MODEL.md section 9).
uint8 ZONE_UNKNOWN = 0
uint8 ZONE_A_AUSTENITE_HEATING = 1           # a: estimator zone a
uint8 ZONE_B_STRESS_MARTENSITE_COOLING = 2   # b: estimator zone b
uint8 ZONE_C_THERMAL_MARTENSITE_COOLING = 3  # c: estimator zone c
uint8 ZONE_D_FREE_HEATING = 4                # d: no transformation, e < 0, xi > 0
uint8 ZONE_E_FREE_COOLING = 5                # e: no transformation, e > 0, xi < 1
uint8 ZONE_F_FULL_AUSTENITE = 6              # f: xi = 0 and e < 0
uint8 ZONE_G_FULL_MARTENSITE = 7             # g: xi = 1 and e > 0
uint8 ZONE_H_AUSTENITE_HOLDING = 8           # h: entered from a when e reaches 0

# Stamp = tick time (tick * t_s).
std_msgs/Header header

uint64 tick               # [tick count] tick index k
uint8 zone                # [zone code] control zone, one of ZONE_* above
uint8 transformation_zone # [zone code] estimator zone 0..3, as EstimatedState.EST_ZONE_*
bool held                 # true while the 0.1 s hold after a strain-rate sign change keeps the zone
