<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The project's Fast DDS profile under ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (every graph the
  tools start, every test): fastdds.xml's, with localhost-only discovery configured here.

  Under that range rmw_fastrtps (Jazzy) appends a shared-memory transport and a UDP transport of
  its own to whatever the profile sets, so fastdds.xml's "UDP only" did not hold. With shared
  memory, a peer stopped (SIGSTOP, a debugger, a stalled host) while its listener held its
  port's lock held every writer that sent to it: the plant's event thread waited for that lock
  inside a heartbeat to the stopped recorder, holding the measurement writer's mutex, and the
  plant's next publish waited with it, for as long as the recorder was stopped (a 2 s stall of
  the recorder: 1.86 s of the real-time loop lost). engine_common.dds.init therefore hands rclpy
  the range as SUBNET (rmw_fastrtps then leaves the profile alone) and this profile does here
  what rmw_fastrtps does for LOCALHOST: no multicast listening, a unicast locator, and 127.0.0.1
  as the initial peer, announced to on the first 32 participant ports (its maxInitialPeersRange
  for LOCALHOST).

  Keep the writer and reader profiles equal to fastdds.xml's (tests/unit/test_dds.py checks).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>engine_mpc_udp</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>32</maxInitialPeersRange>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="engine_mpc_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
        <metatrafficUnicastLocatorList>
          <locator><udpv4/></locator>
        </metatrafficUnicastLocatorList>
        <initialPeersList>
          <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
        </initialPeersList>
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
