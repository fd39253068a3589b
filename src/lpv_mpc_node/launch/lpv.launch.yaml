# The LPV-MPC's part of the closed-loop graph (controller:=lpv).
# Its own args take the values of a file that includes it (closed_loop.launch.yaml), or of the
# command line; alone it starts this controller only.
launch:
- arg: {name: lpv_model, default: "", description: "LPV model of the LPV-MPC (empty: the committed model)"}
- arg: {name: respawn, default: "false", description: "restart the node when it dies"}
- arg: {name: respawn_delay, default: "0", description: "seconds between its death and its restart"}

- node:
    pkg: lpv_mpc_node
    exec: lpv_mpc_node
    name: lpv_mpc_node
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: lpv_model, value: "$(var lpv_model)"}
