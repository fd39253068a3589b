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

  Discovery: each participant announces itself every 0.5 s (Fast DDS: 3 s). A participant that
  was already up learnt of a newer one only at such an announcement: with 7 publishers starting
  beside a monitor, the monitor saw 3 of them within 0.1 s of their start and the rest 2.3 s
  later; at 0.5 s, all within 0.5 s. A lockstep run of a few hundred cycles takes about a
  second, so at 3 s a monitor started beside the graph (the launcher's own watch among them)
  could hear a run only after it had ended. The traffic: one small message per participant and
  peer every 0.5 s.

  Transport: UDP only, no shared memory. A process stopped (SIGSTOP, a debugger) while its
  listener held its shared-memory port's lock held every writer that sent to it: the real-time
  plant stopped with a stopped recorder. A process killed with SIGKILL may also leave its port
  (and the buffers it held of other processes' segments) to its respawned successor in a broken
  state (suspected, not shown, when a respawned controller heard nothing more in the fault tests). Over the loopback interface UDP costs the ECU's lockstep graph about 15 % more
  per cycle (BENCHMARKS.md, "A stalled peer's shared-memory port"). Under
  ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps adds shared memory to any profile:
  fastdds_localhost.xml, beside this file, is loaded instead.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>engine_mpc_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="engine_mpc_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
      <userTransports><transport_id>engine_mpc_udp</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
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
