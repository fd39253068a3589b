<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ros_tools</name>
  <version>0.1.0</version>
  <description>The project's own ros2 launch (YAML), ros2cli (topic, node, param) and rosbag2 tools (record, play, info, reindex, and the bag_recorder and bag_replayer nodes), compatible with the real ones, for a machine with the ROS 2 wheels and without those tools.</description>
  <maintainer email="maintainers@engine-mpc.dev">engine-mpc maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>engine_common</exec_depend>
  <exec_depend>engine_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
