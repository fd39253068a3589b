# The imitative LSTM-NMPC's part of the closed-loop graph (controller:=imitation).
# Its own args take the values of a file that includes it (closed_loop.launch.yaml), or of the
# command line; alone it starts this controller only.
launch:
- arg: {name: policy, default: "", description: "imitation policy artifact (empty: the committed policy)"}
- arg: {name: respawn, default: "false", description: "restart the node when it dies"}
- arg: {name: respawn_delay, default: "0", description: "seconds between its death and its restart"}

- node:
    pkg: imitation_node
    exec: imitation_node
    name: imitation_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: policy, value: "$(var policy)"}
