# Plant run status: latched, published at start-up and at the end of a run.
std_msgs/Header header
uint32 cycle                    # last cycle published
bool done
uint32 cycles                   # number of measurements published, initial one included
uint32 misses                   # lockstep timeouts or real-time deadline misses
uint32 rejected                 # rejected commands
bool reproducible               # false once a timeout forced a hold
string mode                     # lockstep | realtime
string reason
# Version 2: the command supervisor's account (0 without a supervisor)
uint32 fallback_cycles          # cycles whose applied command came from the fallback controller
uint32 switches                 # changes of the supervisor's active source
# Version 3: the run's outcome, and the plant's own overruns counted apart from the misses
string outcome                  # running | done | degraded | aborted (engine_common.outcome)
uint32 overruns                 # real time: cycles the plant itself stepped late (its own stall)
