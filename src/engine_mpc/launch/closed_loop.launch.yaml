# Closed-loop comparison graph: plant, reference player, ONE primary controller (any registered
# controller: `engine-mpc run --help` lists them; nmpc brings its state estimator), the benchmark
# ECU beside it as the live fallback, the command supervisor (the one publisher of
# /engine/command) and the bag recorder, in lockstep (mode:=realtime for a wall-clock plant). It
# is the graph that engine_common.loopgraph builds for `engine-mpc run` (a test holds the two
# equal); it runs the same with `ros2 launch` on a full ROS 2 install:
#   engine-mpc launch ros_ws/launch/closed_loop.launch.yaml controller:=nmpc profile:=paper_1500 bag:=bags/paper_1500_nmpc
# The plant starts settled at the initial_* values; `engine-mpc run` passes the benchmark ECU's
# map command at the profile's row 0, the same start for every controller.
# This file names no controller: each controller's package ships the launch file of its own
# nodes (share/<package>/launch/<controller>.launch.yaml, with its options as args, e.g.
# artifact:=, policy:=, maps_file:=), and what the graph needs to know of it (its file, the
# roles the plant waits for, its preview, what the supervisor watches and the bag records) comes
# from the controller's registered spec, engine_common.loopgraph.for_launch (docs/design.md,
# "Adding a controller"). Command authority: the plant and the supervisor get the run's key from
# ENGINE_MPC_COMMAND_KEY (engine-mpc launch makes one per launch and hands it to them in a pipe
# instead; under ros2 launch export one, e.g. `export ENGINE_MPC_COMMAND_KEY=$(openssl rand -hex 32)`).
launch:
- arg: {name: controller, default: ecu, description: "the primary controller: a registered one (ecu, lpv, nmpc, nmpc_speed, imitation, ...)"}
- arg: {name: profile, default: paper_1500, description: "reference profile (built-in name or CSV file)"}
- arg: {name: cycles, default: "0", description: "cycles to run (0: the whole profile)"}
- arg: {name: bag, default: "bags/", description: "bag folder to create (ending in /: a new rosbag2_<time> in it)"}
- arg: {name: speed_rpm, default: "1500.0", description: "initial speed (the profile's row 0)"}
- arg: {name: fq_mg, default: "44.0", description: "initial steady state: FQ [mg]"}
- arg: {name: soi_cad_atdc, default: "4.0", description: "initial steady state: SOI [CAD aTDC]"}
- arg: {name: vgt_pct, default: "85.0", description: "initial steady state: VGT [%]"}
- arg: {name: preview, default: "", description: "reference preview beyond k+1 (empty: the controller's own, 4 for the NMPC and the LPV-MPC)"}
- arg: {name: mode, default: lockstep, description: "lockstep | realtime (the plant's clock)"}
- arg: {name: real_time_factor, default: "1.0", description: "realtime: sim seconds per wall second"}
- arg: {name: respawn, default: "false", description: "restart the primary controller's nodes when they die"}
- arg: {name: respawn_delay, default: "0", description: "seconds between a node's death and its restart"}
- arg: {name: live, default: "false", description: "serve the graph to Foxglove (live_bridge on ws://live_host:live_port)"}
- arg: {name: live_host, default: "127.0.0.1", description: "live view: address to serve on (0.0.0.0 exposes the graph to the network)"}
- arg: {name: live_port, default: "8765", description: "live view: WebSocket port"}

# the controller's facts, from its registered spec (a dict; an unknown name fails here, naming
# the registered ones)
- let: {name: graph, value: "$(eval \"importlib.import_module('engine_common.loopgraph').for_launch('$(var controller)')\" importlib)"}

- node:
    pkg: engine_sim_node
    exec: engine_sim_node
    name: engine_sim_node
    on_exit: shutdown
    env:
    - {name: ENGINE_MPC_COMMAND_KEY, value: "$(env ENGINE_MPC_COMMAND_KEY)"}
    param:
    - {name: expected_roles, value: "$(eval \"$(var graph)['roles']\")"}
    - {name: command_source, value: ""}
    - {name: supervisor, value: command_supervisor}
    - {name: initial_fq_mg, value: $(var fq_mg)}
    - {name: initial_soi_cad_atdc, value: $(var soi_cad_atdc)}
    - {name: initial_vgt_pct, value: $(var vgt_pct)}
    - {name: initial_speed_rpm, value: $(var speed_rpm)}
    - {name: mode, value: $(var mode)}
    - {name: real_time_factor, value: $(var real_time_factor)}

- node:
    pkg: engine_sim_node
    exec: reference_node
    name: reference_node
    param:
    - {name: profile, value: $(var profile)}
    - {name: cycles, value: $(var cycles)}
    - {name: preview, value: "$(eval \"int('$(var preview)') if '$(var preview)' else $(var graph)['preview']\")"}

# the primary controller's nodes, from its package
- include:
    file: "$(eval \"$(var graph)['fragment']\")"

# the benchmark ECU as the live fallback of any other controller (never respawned)
- include:
    file: "$(eval \"$(var graph)['fallback_fragment']\")"
    if: "$(eval \"bool($(var graph)['fallback'])\")"
    arg:
    - {name: respawn, value: "false"}

- node:
    pkg: supervisor_node
    exec: command_supervisor
    name: command_supervisor
    env:
    - {name: ENGINE_MPC_COMMAND_KEY, value: "$(env ENGINE_MPC_COMMAND_KEY)"}
    param:
    - {name: primary, value: $(var controller)}
    - {name: fallback, value: "$(eval \"$(var graph)['fallback']\")"}
    - {name: primary_topics, value: "$(eval \"$(var graph)['primary_topics']\")"}
    - {name: fallback_topics, value: "$(eval \"$(var graph)['fallback_topics']\")"}
    - {name: mode, value: $(var mode)}
    - {name: real_time_factor, value: $(var real_time_factor)}

- node:
    pkg: ros_tools
    exec: bag_recorder
    name: bag_recorder
    # killed, it is respawned and continues the bag in a new file; a lockstep plant waits
    respawn: "true"
    respawn_delay: "0.5"
    param:
    - {name: output, value: $(var bag)}
    - {name: topics, value: "$(eval \"$(var graph)['recorded']\")"}

# the live view (live:=true): a passive listener, no lockstep role, nothing waits for it
- node:
    pkg: live_bridge_node
    exec: live_bridge
    name: live_bridge
    if: $(var live)
    param:
    - {name: host, value: "$(var live_host)"}
    - {name: port, value: $(var live_port)}
