# Actuator command for engine cycle `cycle`.
# Lockstep: a controller answers measurement k with command k+1.
std_msgs/Header header          # stamp in sim time
uint32 cycle                    # engine cycle this command is for
float64 fq_mg                   # main injection quantity [mg/cycle/cylinder]
float64 soi_cad_atdc            # main start of injection [CAD after TDC], positive = retarded
float64 vgt_pct                 # VGT rate [%], 100 = vanes most closed
string source                   # controller that produced it (ecu, nmpc, imitation, fixed, ...)
# Version 2 adds the tag below (version 1 bags decode by their own schema, docs/design.md).
string auth_tag                 # HMAC-SHA256 (hex, 32 digits) of cycle, values and source under
                                # the run's command key; the plant applies only what verifies
# Version 3 adds the controller's own verdict on this command, so that the supervisor decides on
# the command alone (ControllerStatus keeps the detail: solve time, iterations, cost, ...). The
# supervisor's /engine/command carries its own decision's level and reason.
uint8 status                    # ControllerStatus.OK / WARN / ERROR (one definition of levels)
bool held                       # the last good (or safe) command, sent instead of a fresh answer
string reason                   # why the status is not OK ('' when it is)
