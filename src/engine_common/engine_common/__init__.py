"""Shared by every package of the graph: topic names, QoS, units, limits, message helpers,
the lockstep protocol and the `engine-mpc` command line."""
