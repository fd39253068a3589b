# The fixed-command node's part of the closed-loop graph (controller:=fixed), supervised: it
# talks to the plant directly unless remapped to its own controller topic, as here.
# Its own args take the values of a file that includes it (closed_loop.launch.yaml), or of the
# command line; alone it starts this controller only.
launch:
- arg: {name: respawn, default: "false", description: "restart the node when it dies"}
- arg: {name: respawn_delay, default: "0", description: "seconds between its death and its restart"}

- node:
    pkg: engine_sim_node
    exec: fixed_command_node
    name: fixed_command_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    remap:
    - {from: /engine/command, to: /controller/fixed/command}
