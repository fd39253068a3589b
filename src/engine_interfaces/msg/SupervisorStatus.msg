# Per-cycle status of the command supervisor, the one publisher of /engine/command.
uint8 OK=0
uint8 WARN=1
uint8 ERROR=2
std_msgs/Header header
uint32 cycle                    # cycle of the command forwarded
uint8 status                    # OK on the primary, WARN on the fallback, ERROR with no source
string active                   # source of the command forwarded (primary or fallback name)
string primary
string fallback
string reason                   # why the active source is active
bool primary_alive
bool fallback_alive
bool rate_limited               # the forwarded command was rate-limited after a switch
uint32 switch_count             # switches of the active source since the start
uint32 fallback_cycles          # cycles forwarded from the fallback since the start
uint32 good_cycles              # consecutive good primary answers while on the fallback
float64 latency_ms              # last input to forward, this cycle
