# Torque and speed demand for engine cycle `cycle` (published on measurement cycle-1).
std_msgs/Header header
uint32 cycle
float64 torque_ref_nm
float64 speed_rpm
bool final                      # the last reference of the profile
string profile                  # profile name
float64[] torque_ref_preview_nm # demand for cycles cycle+1, cycle+2, ... (may be empty)
float64[] speed_preview_rpm     # dyno speed for cycles cycle+1, cycle+2, ... (same length as the torque preview; version 2)
