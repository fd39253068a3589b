<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>engine_lstm</name>
  <version>0.1.0</version>
  <description>The two-level LSTM engine model shared by the state estimator, the LSTM-NMPC and the imitation controller: architecture, torch (training), numpy and CasADi forms, the artifact, training and evaluation.</description>
  <maintainer email="maintainers@engine-mpc.dev">engine-mpc maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>engine_common</exec_depend>
  <exec_depend>engine_sim_node</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-casadi</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
