rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 11854311182
  starting_time:
    nanoseconds_since_epoch: 1798158058264662465
  message_count: 10355
  topics_with_message_count:
    - topic_metadata:
        name: /controller/imitation_speed/command
        type: engine_interfaces/msg/ActuatorCommand
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 1
              nsec: 0
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_6e48a3f54fb0f09cadf089a671bcf84bf39f726fc0a12ba21d96ca629916da4a
      message_count: 1476
    - topic_metadata:
        name: /ecu/status
        type: engine_interfaces/msg/ControllerStatus
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_f16b2a3063867b38363e0e3fd193f91bdca1968b0f3664c6c051c219ac987c94
      message_count: 1476
    - topic_metadata:
        name: /engine/command
        type: engine_interfaces/msg/ActuatorCommand
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 1
              nsec: 0
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_6e48a3f54fb0f09cadf089a671bcf84bf39f726fc0a12ba21d96ca629916da4a
      message_count: 1476
    - topic_metadata:
        name: /engine/measurement
        type: engine_interfaces/msg/EngineMeasurement
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_4eb380f596a7ad9214f204764ebdac19db1ee83e66e85de3e1773bc88562f787
      message_count: 1477
    - topic_metadata:
        name: /engine/run_status
        type: engine_interfaces/msg/RunStatus
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_860271e0e51640199563177ce1ccbaf87277d8645021b8e795a857f9bd0f80ee
      message_count: 3
    - topic_metadata:
        name: /imitation_speed/status
        type: engine_interfaces/msg/ControllerStatus
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_f16b2a3063867b38363e0e3fd193f91bdca1968b0f3664c6c051c219ac987c94
      message_count: 1476
    - topic_metadata:
        name: /lockstep/ready
        type: engine_interfaces/msg/NodeReady
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_cf68d20855c348e343b74bc7e3707a2f78b414996e6dced961c068689e1a94be
      message_count: 6
    - topic_metadata:
        name: /reference
        type: engine_interfaces/msg/TorqueReference
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_f20cb836ea5c813dd197cb4261aa585485eab2bc770f5d88b7b7e49f87f6162d
      message_count: 1476
    - topic_metadata:
        name: /supervisor/status
        type: engine_interfaces/msg/SupervisorStatus
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 1
              nsec: 0
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_1fed53f1d14fac9f920f8da6fd0fb9f05cfacd4a072204f9d5404b2a045d2579
      message_count: 13
    - topic_metadata:
        name: /controller/ecu/command
        type: engine_interfaces/msg/ActuatorCommand
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 1
              nsec: 0
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_6e48a3f54fb0f09cadf089a671bcf84bf39f726fc0a12ba21d96ca629916da4a
      message_count: 1476
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - unseen_sweep_imitation_speed_0.mcap
  files:
    - path: unseen_sweep_imitation_speed_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1798158058264662465
      duration:
        nanoseconds: 11854311182
      message_count: 10355
  custom_data:
    numerics.scheme: "1"
    numerics.pmath: 05231368ecd6
    numerics.sources: 0e62b24f4451
    numerics.isa: x86-64-v3
    numerics.flags: "-O3 -march=x86-64-v3 -ffp-contract=off -fno-fast-math"
    numerics.compiler: "gcc (Debian 12.2.0-14+deb12u1) 12.2.0"
    numerics.cpu: AMD EPYC
    numerics.cpu_simd: sse4_2 avx fma avx2 avx512f avx512dq avx512bw avx512vl avx512_vnni avx512_bf16
    numerics.machine: x86_64
    numerics.glibc: glibc 2.36
    numerics.python: "3.11.7"
    numerics.numpy: "2.4.6"
    numerics.casadi: "3.8.2"
    numerics.subnormals: kept
    numerics.env.OPENBLAS_CORETYPE: Haswell
  ros_distro: jazzy
