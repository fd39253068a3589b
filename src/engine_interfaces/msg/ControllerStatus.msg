# Per-cycle status of a controller (NMPC, imitation, ECU).
uint8 OK=0
uint8 WARN=1
uint8 ERROR=2
std_msgs/Header header
uint32 cycle                    # cycle of the command this status belongs to
string controller
uint8 status
string reason
float64 solve_time_ms           # controller compute time for this cycle
uint32 iterations
float64 cost
float64 slack
float64 predicted_torque_nm
float64 predicted_nox_ppm
bool clipped                    # the output was clipped to the actuator bounds
bool held                       # the last good (or safe) command was sent instead
string calibration              # identity (hash) of the model / map the controller runs on
