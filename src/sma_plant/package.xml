<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sma_plant</name>
  <version>0.1.0</version>
  <description>
    SMA actuator model library (thermal model, constitutive law, transformation zones,
    strain measurement; MODEL.md sections 3-7), the simulated plant node and the
    hardware driver node, which publish the same topics.
  </description>
  <maintainer email="maintainers@example.org">SMA workspace maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS dependencies -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sma_msgs</exec_depend>

  <!-- system (rosdep) dependencies -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
