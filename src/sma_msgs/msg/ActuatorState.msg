# Ground truth of the simulated plant, topic "plant/state" (plant only; MODEL.md 3-6).
# No node downstream of the plant may depend on this message (GRAPH.md, hardware swap).

# Plant transformation zones (MODEL.md section 5).
uint8 ZONE_NONE = 0                        # no transformation: xi_s, xi_t held
uint8 ZONE_AUSTENITE = 1                   # zone 1: martensite -> austenite (heating)
uint8 ZONE_STRESS_MARTENSITE = 2           # zone 2: stress-induced martensite (cooling)
uint8 ZONE_THERMAL_MARTENSITE = 3          # zone 3: thermal martensite, low stress
uint8 ZONE_CONSTANT_STRESS_MARTENSITE = 4  # zone 4: below M_F, loading
uint8 ZONE_OVERLAP_COOLING_LOADING = 5     # zone 5': M_F < T1 < M_S, cooling, loading
uint8 ZONE_OVERLAP_HEATING_LOADING = 6     # zone 5'': M_F < T1 < M_S, heating, loading
uint8 ZONE_OVERLAP_COOLING_UNLOADING = 7   # zone 5''': M_F < T1 < M_S, cooling, unloading

# Stamp = tick time (tick * t_s).
std_msgs/Header header

uint64 tick               # [tick count] tick index k
float64 t1                # [degC] wire (NiTi core) temperature T1
float64 t2                # [degC] coating (silicone) temperature T2
float64 xi_s              # [dimensionless fraction, 0..1] stress-induced (detwinned) martensite
float64 xi_t              # [dimensionless fraction, 0..1] thermal (twinned) martensite
float64 xi                # [dimensionless fraction, 0..1] total martensite xi = xi_s + xi_t
float64 strain            # [dimensionless fraction, 0.01 = 1 %] true strain
float64 strain_measured   # [dimensionless fraction, 0.01 = 1 %] strain with sensor noise
float64 r_el              # [ohm] electrical resistance of the wire
float64 sigma             # [MPa] tensile stress in the wire
float64 h                 # [W/(m^2 K)] convection coefficient at the coating surface
float64 voltage           # [V] voltage held over the last tick
float64 power             # [W] electrical power V^2 / R_el
uint8 zone                # [zone code] plant transformation zone, one of ZONE_* above
