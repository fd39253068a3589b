# Closed-loop comparison graph: plant, reference player, ONE primary controller (ecu | lpv |
# nmpc | imitation | fixed; nmpc brings its state estimator), the benchmark ECU beside it as the live
# fallback, the command supervisor (the one publisher of /engine/command) and the bag recorder,
# in lockstep (mode:=realtime for a wall-clock plant). It is the graph that
# engine_common.loopgraph builds for `engine-mpc run` (a test holds the two equal); it runs the
# same with `ros2 launch` on a full ROS 2 install:
#   engine-mpc launch ros_ws/launch/closed_loop.launch.yaml controller:=nmpc profile:=paper_1500 bag:=bags/paper_1500_nmpc
# The plant starts settled at the initial_* values; `engine-mpc run` passes the benchmark ECU's
# map command at the profile's row 0, the same start for every controller. Adding a controller:
# its name in the controller arg's `choice`, its node block below, its roles in `roles`, if it uses one its preview in `previews`, and
# any topic besides its command that must stay alive in `watch` (docs/design.md, "Adding a
# controller"). Command authority: the plant and the supervisor get the run's key from
# ENGINE_MPC_COMMAND_KEY (engine-mpc launch makes one per launch and hands it to them in a pipe
# instead; under ros2 launch export one, e.g. `export ENGINE_MPC_COMMAND_KEY=$(openssl rand -hex 32)`).
launch:
- arg: {name: controller, default: ecu, description: "ecu | lpv | nmpc | nmpc_speed | imitation | imitation_speed | fixed", choice: [{value: ecu}, {value: lpv}, {value: nmpc}, {value: nmpc_speed}, {value: imitation}, {value: imitation_speed}, {value: fixed}]}
- arg: {name: profile, default: paper_1500, description: "reference profile (built-in name or CSV file)"}
- arg: {name: cycles, default: "0", description: "cycles to run (0: the whole profile)"}
- arg: {name: bag, default: "bags/", description: "bag folder to create (ending in /: a new rosbag2_<time> in it)"}
- arg: {name: speed_rpm, default: "1500.0", description: "initial speed (the profile's row 0)"}
- arg: {name: fq_mg, default: "44.0", description: "initial steady state: FQ [mg]"}
- arg: {name: soi_cad_atdc, default: "4.0", description: "initial steady state: SOI [CAD aTDC]"}
- arg: {name: vgt_pct, default: "85.0", description: "initial steady state: VGT [%]"}
- arg: {name: artifact, default: "", description: "LSTM model artifact of the estimator and the NMPC (empty: the committed model)"}
- arg: {name: speed_artifact, default: "", description: "LSTM model of the speed-aware NMPC (controller nmpc_speed; empty: the committed speed-aware model)"}
- arg: {name: policy, default: "", description: "imitation policy artifact (empty: the committed policy)"}
- arg: {name: speed_policy, default: "", description: "policy of the speed-aware clone (controller imitation_speed; empty: the committed one)"}
- arg: {name: maps_file, default: "", description: "benchmark ECU map file (empty: the committed maps)"}
- arg: {name: lpv_model, default: "", description: "LPV model of the LPV-MPC (empty: the committed model)"}
- arg: {name: preview, default: "4", description: "reference preview for the NMPC and the LPV-MPC (horizon 5 - 1)"}
- arg: {name: mode, default: lockstep, description: "lockstep | realtime (the plant's clock)"}
- arg: {name: real_time_factor, default: "1.0", description: "realtime: sim seconds per wall second"}
- arg: {name: respawn, default: "false", description: "restart the primary controller's nodes when they die"}
- arg: {name: respawn_delay, default: "0", description: "seconds between a node's death and its restart"}
- arg: {name: live, default: "false", description: "serve the graph to Foxglove (live_bridge on ws://live_host:live_port)"}
- arg: {name: live_host, default: "127.0.0.1", description: "live view: address to serve on (0.0.0.0 exposes the graph to the network)"}
- arg: {name: live_port, default: "8765", description: "live view: WebSocket port"}

- let: {name: is_ecu, value: "$(eval \"'$(var controller)' == 'ecu'\")"}
- let: {name: is_lpv, value: "$(eval \"'$(var controller)' == 'lpv'\")"}
- let: {name: is_nmpc, value: "$(eval \"'$(var controller)' == 'nmpc'\")"}
- let: {name: is_nmpc_speed, value: "$(eval \"'$(var controller)' == 'nmpc_speed'\")"}
- let: {name: is_imitation, value: "$(eval \"'$(var controller)' == 'imitation'\")"}
- let: {name: is_imitation_speed, value: "$(eval \"'$(var controller)' == 'imitation_speed'\")"}
- let: {name: is_fixed, value: "$(eval \"'$(var controller)' == 'fixed'\")"}
# the reference preview each controller uses beyond k+1 (others: none)
- let: {name: previews, value: "{'nmpc': $(var preview), 'nmpc_speed': $(var preview), 'lpv': $(var preview)}"}
# the lockstep roles of the controller's nodes: the plant waits for them (and for the ECU's)
- let: {name: roles, value: "$(eval \"{'ecu': ['controller'], 'lpv': ['controller'], 'nmpc': ['estimator', 'controller'], 'nmpc_speed': ['estimator', 'controller'], 'imitation': ['controller'], 'imitation_speed': ['controller'], 'fixed': ['controller']}['$(var controller)']\")"}
# topics besides its command whose publishers must stay alive for the controller to count alive
- let: {name: watch, value: "{'nmpc': ['/nmpc/state'], 'nmpc_speed': ['/nmpc/state']}"}
# the benchmark ECU is the fallback of every other controller
- let: {name: fallback, value: "$(eval \"'' if '$(var controller)' == 'ecu' else 'ecu'\")"}

- node:
    pkg: engine_sim_node
    exec: engine_sim_node
    name: engine_sim_node
    on_exit: shutdown
    env:
    - {name: ENGINE_MPC_COMMAND_KEY, value: "$(env ENGINE_MPC_COMMAND_KEY)"}
    param:
    - {name: expected_roles, value: "$(eval \"['reference'] + $(var roles) + ([] if '$(var controller)' == 'ecu' else ['controller']) + ['supervisor', 'recorder']\")"}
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
    - {name: preview, value: "$(eval \"$(var previews).get('$(var controller)', 0)\")"}

- node:
    pkg: lpv_mpc_node
    exec: lpv_mpc_node
    name: lpv_mpc_node
    if: $(var is_lpv)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: lpv_model, value: "$(var lpv_model)"}

- node:
    pkg: nmpc_node
    exec: state_estimator_node
    name: state_estimator_node
    if: $(var is_nmpc)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(var artifact)"}

- node:
    pkg: nmpc_node
    exec: nmpc_node
    name: nmpc_node
    if: $(var is_nmpc)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(var artifact)"}

# the speed-aware NMPC (controller nmpc_speed): the same nodes on the speed-aware model
- node:
    pkg: nmpc_node
    exec: state_estimator_node
    name: state_estimator_node
    if: $(var is_nmpc_speed)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(eval \"'$(var speed_artifact)' or 'speed_aware'\")"}

- node:
    pkg: nmpc_node
    exec: nmpc_speed_node
    name: nmpc_node
    if: $(var is_nmpc_speed)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: artifact, value: "$(eval \"'$(var speed_artifact)' or 'speed_aware'\")"}

- node:
    pkg: imitation_node
    exec: imitation_node
    name: imitation_node
    if: $(var is_imitation)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: policy, value: "$(var policy)"}

- node:
    pkg: imitation_node
    exec: imitation_speed_node
    name: imitation_node
    if: $(var is_imitation_speed)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    param:
    - {name: policy, value: "$(eval \"'$(var speed_policy)' or 'speed_aware'\")"}

- node:
    pkg: engine_sim_node
    exec: fixed_command_node
    name: fixed_command_node
    if: $(var is_fixed)
    respawn: $(var respawn)
    respawn_delay: $(var respawn_delay)
    # it talks to the plant directly unless remapped to its own controller topic
    remap:
    - {from: /engine/command, to: /controller/fixed/command}

# the benchmark ECU: the primary (controller:=ecu) or the live fallback of any other
- node:
    pkg: benchmark_ecu_node
    exec: benchmark_ecu_node
    name: benchmark_ecu_node
    respawn: "$(eval \"'$(var respawn)' if '$(var controller)' == 'ecu' else 'false'\")"
    respawn_delay: $(var respawn_delay)
    param:
    - {name: maps_file, value: "$(var maps_file)"}

- node:
    pkg: supervisor_node
    exec: command_supervisor
    name: command_supervisor
    env:
    - {name: ENGINE_MPC_COMMAND_KEY, value: "$(env ENGINE_MPC_COMMAND_KEY)"}
    param:
    - {name: primary, value: $(var controller)}
    - {name: fallback, value: "$(var fallback)"}
    - {name: primary_topics, value: "$(eval \"$(var watch).get('$(var controller)', [])\")"}
    - {name: fallback_topics, value: "$(eval \"[]\")"}
    - {name: mode, value: $(var mode)}
    - {name: real_time_factor, value: $(var real_time_factor)}

- node:
    pkg: engine_common
    exec: bag_recorder
    name: bag_recorder
    # killed, it is respawned and continues the bag in a new file; a lockstep plant waits
    respawn: "true"
    respawn_delay: "0.5"
    param:
    - {name: output, value: $(var bag)}
    - name: topics
      value: "$(eval \"['/engine/measurement', '/reference', '/engine/command', '/engine/run_status', '/lockstep/ready', '/$(var controller)/status', '/supervisor/status', '/controller/$(var controller)/command'] + ([] if '$(var controller)' == 'ecu' else ['/ecu/status', '/controller/ecu/command'])\")"

# the live view (live:=true): a passive listener, no lockstep role, nothing waits for it
- node:
    pkg: live_bridge_node
    exec: live_bridge
    name: live_bridge
    if: $(var live)
    param:
    - {name: host, value: "$(var live_host)"}
    - {name: port, value: $(var live_port)}
