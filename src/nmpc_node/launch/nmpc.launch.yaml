# The LSTM-NMPC's part of the closed-loop graph (controller:=nmpc): its state estimator and the
# NMPC, on the paper's model.
# Its own args take the values of a file that includes it (closed_loop.launch.yaml), or of the
# command line; alone it starts this controller only.
launch:
- arg: {name: artifact, default: "", description: "LSTM model artifact of the estimator and the NMPC (empty: the committed model)"}
- arg: {name: respawn, default: "false", description: "restart the nodes when they die"}
- arg: {name: respawn_delay, default: "0", description: "seconds between a node's death and its restart"}

- node:
    pkg: nmpc_node
    exec: state_estimator_node
    name: state_estimator_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(var artifact)"}

- node:
    pkg: nmpc_node
    exec: nmpc_node
    name: nmpc_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(var artifact)"}
