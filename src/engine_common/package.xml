<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>engine_common</name>
  <version>0.1.0</version>
  <description>The ground layer every node shares: topic names, QoS, units, limits, message helpers, the lockstep protocol, node and controller scaffolding, the closed-loop graph builder and process runner, metrics and the bag format (reader and writer). The ROS tools (launch, topic, node, param, bag; the recorder and replayer nodes) are the ros_tools package.</description>
  <maintainer email="maintainers@engine-mpc.dev">engine-mpc maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>engine_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-mcap-ros2-support</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
