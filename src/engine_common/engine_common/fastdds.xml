<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of the engine-mpc graph (docs/design.md, QoS item 5). Every node and tool
  of the project loads it before it creates its participant (engine_common.dds.configure), unless
  FASTRTPS_DEFAULT_PROFILES_FILE already names a file. The ROS QoS of each topic (reliability,
  history, depth, durability) still comes from the code; this file only sets how soon a reliable
  writer repairs a sample that a reader missed. Fast DDS' defaults suit a network: a heartbeat
  every 3 s. A lockstep graph runs a cycle in milliseconds and a reliable reader delivers in
  order, so one sample dropped for a CPU-starved reader (its shared-memory queue full) held
  every later sample of that topic back for up to 3 s, often past the end of the run. A writer
  sends heartbeats only while it has samples not yet acknowledged: without loss they cost nothing.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="engine_mpc_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="engine_mpc_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
