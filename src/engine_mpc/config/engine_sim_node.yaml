# Plant parameters (engine_sim_node --help lists them all). Use with
#   engine_sim_node --ros-args --params-file ros_ws/config/engine_sim_node.yaml
/**/engine_sim_node:
  ros__parameters:
    mode: lockstep              # or realtime
    real_time_factor: 1.0
    lockstep_timeout_s: 0.0     # 0: wait forever (reproducible); > 0: hold, count a miss
    resend_period_s: 1.0
    startup_timeout_s: 30.0
    expected_roles: [reference, controller]   # lockstep roles the plant waits for
    command_source: fixed
    initial_fq_mg: 46.0
    initial_soi_cad_atdc: 2.0
    initial_vgt_pct: 85.0
    initial_speed_rpm: 1500.0
    noise_seed: -1              # -1: no measurement noise
