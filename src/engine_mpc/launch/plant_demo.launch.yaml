# Plant demo graph: engine simulation model, reference player, fixed-command controller and the
# bag recorder, in lockstep. Runs with `engine-mpc launch` here and with `ros2 launch` on a full
# ROS 2 install:
#   engine-mpc launch ros_ws/launch/plant_demo.launch.yaml cycles:=300 bag:=bags/demo1
launch:
- arg: {name: profile, default: paper_1500, description: "reference profile (name or CSV)"}
- arg: {name: cycles, default: "0", description: "cycles to run (0: the whole profile)"}
- arg: {name: speed_rpm, default: "1500.0", description: "initial speed (the profile's first)"}
- arg: {name: fq_mg, default: "46.0"}
- arg: {name: soi_cad_atdc, default: "2.0"}
- arg: {name: vgt_pct, default: "85.0"}
- arg: {name: bag, default: "bags/", description: "bag folder to create (ending in /: a new rosbag2_<time> in it)"}
- arg: {name: record, default: "true", description: "run the bag recorder"}

- node:
    pkg: engine_sim_node
    exec: engine_sim_node
    name: engine_sim_node
    on_exit: shutdown
    param:
    - {from: $(dirname)/../config/engine_sim_node.yaml}
    - {name: expected_roles, value: "$(eval \"['reference', 'controller'] + (['recorder'] if '$(var record)' == 'true' else [])\")"}
    - {name: initial_fq_mg, value: $(var fq_mg)}
    - {name: initial_soi_cad_atdc, value: $(var soi_cad_atdc)}
    - {name: initial_vgt_pct, value: $(var vgt_pct)}
    - {name: initial_speed_rpm, value: $(var speed_rpm)}
    - {name: command_source, value: fixed}

- node:
    pkg: engine_sim_node
    exec: reference_node
    name: reference_node
    param:
    - {name: profile, value: $(var profile)}
    - {name: cycles, value: $(var cycles)}

- node:
    pkg: engine_sim_node
    exec: fixed_command_node
    name: fixed_command_node
    param:
    - {name: fq_mg, value: $(var fq_mg)}
    - {name: soi_cad_atdc, value: $(var soi_cad_atdc)}
    - {name: vgt_pct, value: $(var vgt_pct)}
    - {name: source, value: fixed}

- node:
    pkg: ros_tools
    exec: bag_recorder
    name: bag_recorder
    if: $(var record)
    param:
    - {name: output, value: $(var bag)}
    - name: topics
      value: [/engine/measurement, /reference, /engine/command, /engine/run_status,
              /diagnostics, /lockstep/ready]
