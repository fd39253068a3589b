# Outputs of one engine cycle from the plant.
# Measurement k is cycle k, run with command k at the speed of reference k; k = 0 is the
# initial steady state.
std_msgs/Header header          # stamp in sim time (end of the cycle)
uint32 cycle
float64 speed_rpm               # dynamometer speed this cycle ran at
float64 torque_nm               # brake torque
float64 p_man_pa                # intake manifold pressure, absolute
float64 nox_ppm                 # engine-out NOx as seen by the (lagged) sensor

# Actuator values actually applied this cycle (after clamping / holding)
float64 fq_mg
float64 soi_cad_atdc
float64 vgt_pct

# Further physics
float64 p_exh_pa                # exhaust manifold pressure, absolute
float64 t_man_k                 # intake manifold temperature
float64 t_exh_k                 # exhaust manifold temperature
float64 turbo_speed_rpm
float64 air_lambda              # relative air-fuel ratio
float64 p_max_pa                # peak cylinder pressure
float64 bsfc_g_per_kwh          # main + pilot fuel

# Command handling flags for this cycle
bool clamped                    # the command was out of bounds and was clamped
bool held                       # no valid command: the last valid one was held
bool rejected                   # the command for this cycle was rejected (NaN/inf/stale/duplicate)
string reason                   # why it was clamped / held / rejected, empty when none
uint32 rejected_count           # commands rejected since the start of the run
uint32 miss_count               # lockstep timeouts / real-time deadline misses since the start
string command_source           # source field of the applied command
