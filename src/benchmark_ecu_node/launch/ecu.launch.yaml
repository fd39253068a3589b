# The benchmark ECU's part of the closed-loop graph: the primary (controller:=ecu) or the live
# fallback of any other controller (closed_loop.launch.yaml includes it both ways).
# Its own args take the values of a file that includes it (closed_loop.launch.yaml), or of the
# command line; alone it starts this controller only.
launch:
- arg: {name: maps_file, default: "", description: "benchmark ECU map file (empty: the committed maps)"}
- arg: {name: respawn, default: "false", description: "restart the node when it dies"}
- arg: {name: respawn_delay, default: "0", description: "seconds between its death and its restart"}

- node:
    pkg: benchmark_ecu_node
    exec: benchmark_ecu_node
    name: benchmark_ecu_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: maps_file, value: "$(var maps_file)"}
