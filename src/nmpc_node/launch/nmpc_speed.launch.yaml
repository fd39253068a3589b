# The default LSTM-NMPC's part of the closed-loop graph (controller:=nmpc_speed): the
# estimator and the NMPC on the speed-aware model.
# Its own args take the values of a file that includes it (closed_loop.launch.yaml), or of the
# command line; alone it starts this controller only.
launch:
- arg: {name: speed_artifact, default: "", description: "LSTM model of the speed-aware NMPC (empty: the committed speed-aware model)"}
- arg: {name: respawn, default: "false", description: "restart the nodes when they die"}
- arg: {name: respawn_delay, default: "0", description: "seconds between a node's death and its restart"}

- node:
    pkg: nmpc_node
    exec: state_estimator_node
    name: state_estimator_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(eval \"'$(var speed_artifact)' or 'speed_aware'\")"}

- node:
    pkg: nmpc_node
    exec: nmpc_speed_node
    name: nmpc_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(eval \"'$(var speed_artifact)' or 'speed_aware'\")"}
