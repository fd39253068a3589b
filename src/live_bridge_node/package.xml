<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>live_bridge_node</name>
  <version>0.1.0</version>
  <description>Live view: a passive listener that serves every topic of the graph, as raw CDR with the bag's ros2msg schemas, to the Foxglove app over WebSocket (foxglove-sdk).</description>
  <maintainer email="maintainers@engine-mpc.dev">engine-mpc maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>engine_common</exec_depend>
  <exec_depend>ros_tools</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
