# Lockstep start-up handshake: every node of a graph announces itself on a latched topic once it
# sees the publishers it needs.
std_msgs/Header header
string node                     # fully qualified node name
string role                     # plant, reference, estimator, controller, recorder, ...
bool ready
string[] waiting_for            # topics it still waits for (empty when ready)
