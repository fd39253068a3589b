<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>engine_mpc</name>
  <version>0.1.0</version>
  <description>The engine-mpc application: the umbrella command, the closed-loop comparison (run, compare), the pipeline (reproduce), the bench registry, and the launch and config files of the graphs.</description>
  <maintainer email="maintainers@engine-mpc.dev">engine-mpc maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>engine_common</exec_depend>
  <exec_depend>ros_tools</exec_depend>
  <exec_depend>engine_interfaces</exec_depend>
  <exec_depend>engine_sim_node</exec_depend>
  <exec_depend>engine_lstm</exec_depend>
  <exec_depend>benchmark_ecu_node</exec_depend>
  <exec_depend>nmpc_node</exec_depend>
  <exec_depend>imitation_node</exec_depend>
  <exec_depend>lpv_mpc_node</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
