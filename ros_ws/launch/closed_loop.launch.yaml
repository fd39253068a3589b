# Closed-loop comparison graph: plant, reference player, ONE controller (ecu | nmpc | imitation)
# and the bag recorder, in lockstep. `engine-mpc run` launches it once per profile and controller;
# it runs the same with `ros2 launch` on a full ROS 2 install:
#   engine-mpc launch ros_ws/launch/closed_loop.launch.yaml controller:=nmpc profile:=paper_1500 bag:=bags/paper_1500_nmpc
# The plant starts settled at initial_*; `engine-mpc run` passes the benchmark ECU's map command
# at the profile's row 0, the same start for every controller.
launch:
- arg: {name: controller, default: ecu, description: "ecu | nmpc | imitation"}
- arg: {name: profile, default: paper_1500, description: "reference profile (built-in name or CSV file)"}
- arg: {name: cycles, default: "0", description: "cycles to run (0: the whole profile)"}
- arg: {name: bag, default: "bags/", description: "bag folder to create (ending in /: a new rosbag2_<time> in it)"}
- arg: {name: speed_rpm, default: "1500.0", description: "initial speed (the profile's row 0)"}
- arg: {name: fq_mg, default: "44.0", description: "initial steady state: FQ [mg]"}
- arg: {name: soi_cad_atdc, default: "4.0", description: "initial steady state: SOI [CAD aTDC]"}
- arg: {name: vgt_pct, default: "85.0", description: "initial steady state: VGT [%]"}
- arg: {name: artifact, default: "$(dirname)/../../src/nmpc_node/nmpc_node/models/lstm", description: "LSTM model artifact (estimator and NMPC)"}
- arg: {name: policy, default: "$(dirname)/../../src/imitation_node/imitation_node/models/policy", description: "imitation policy artifact"}
- arg: {name: maps_file, default: "", description: "benchmark ECU map file (empty: the committed maps)"}
- arg: {name: preview, default: "4", description: "reference preview for the NMPC (horizon 5 - 1)"}

- let: {name: is_ecu, value: "$(eval \"'$(var controller)' == 'ecu'\")"}
- let: {name: is_nmpc, value: "$(eval \"'$(var controller)' == 'nmpc'\")"}
- let: {name: is_imitation, value: "$(eval \"'$(var controller)' == 'imitation'\")"}

- node:
    pkg: engine_sim_node
    exec: engine_sim_node
    name: engine_sim_node
    on_exit: shutdown
    param:
    - {from: $(dirname)/../config/engine_sim_node.yaml}
    - name: expected_nodes
      value: "$(eval \"['reference_node'] + {'ecu': ['benchmark_ecu_node'], 'nmpc': ['state_estimator_node', 'nmpc_node'], 'imitation': ['imitation_node']}['$(var controller)'] + ['bag_recorder']\")"
    - {name: command_source, value: $(var controller)}
    - {name: initial_fq_mg, value: $(var fq_mg)}
    - {name: initial_soi_cad_atdc, value: $(var soi_cad_atdc)}
    - {name: initial_vgt_pct, value: $(var vgt_pct)}
    - {name: initial_speed_rpm, value: $(var speed_rpm)}

- node:
    pkg: engine_sim_node
    exec: reference_node
    name: reference_node
    param:
    - {name: profile, value: $(var profile)}
    - {name: cycles, value: $(var cycles)}
    - {name: preview, value: "$(eval \"$(var preview) if '$(var controller)' == 'nmpc' else 0\")"}

- node:
    pkg: benchmark_ecu_node
    exec: benchmark_ecu_node
    name: benchmark_ecu_node
    if: $(var is_ecu)
    param:
    - {name: maps_file, value: "$(var maps_file)"}

- node:
    pkg: nmpc_node
    exec: state_estimator_node
    name: state_estimator_node
    if: $(var is_nmpc)
    param:
    - {name: artifact, value: "$(var artifact)"}

- node:
    pkg: nmpc_node
    exec: nmpc_node
    name: nmpc_node
    if: $(var is_nmpc)
    param:
    - {name: artifact, value: "$(var artifact)"}

- node:
    pkg: imitation_node
    exec: imitation_node
    name: imitation_node
    if: $(var is_imitation)
    param:
    - {name: policy, value: "$(var policy)"}

- node:
    pkg: engine_common
    exec: bag_recorder
    name: bag_recorder
    param:
    - {name: output, value: $(var bag)}
    - name: topics
      value: "$(eval \"['/engine/measurement', '/reference', '/engine/command', '/engine/run_status', '/clock', '/lockstep/ready'] + {'ecu': ['/ecu/status'], 'nmpc': ['/nmpc/status'], 'imitation': ['/imitation/status']}['$(var controller)']\")"
