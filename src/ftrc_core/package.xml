<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftrc_core</name>
  <version>0.1.0</version>
  <description>Pure, ROS-free core of the Finite-Time Resilient Consensus Protocol (Usevitch and Panagou, ACC 2020): filtering, update law, g functions, graphs and exact robustness, adversary signals, scenarios, simulator and analysis.</description>
  <maintainer email="maintainers@users.noreply.github.com">FTRC developers</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
