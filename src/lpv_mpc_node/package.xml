<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_mpc_node</name>
  <version>0.1.0</version>
  <description>LPV-MPC: an LPV-ARX model of the engine identified from the ESM data, and an MPC that solves the NMPC's problem on it, frozen at the current load, as one convex QP per cycle.</description>
  <maintainer email="maintainers@engine-mpc.dev">engine-mpc maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>engine_interfaces</exec_depend>
  <exec_depend>engine_common</exec_depend>
  <exec_depend>engine_lstm</exec_depend>
  <exec_depend>engine_sim_node</exec_depend>
  <exec_depend>nmpc_node</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
