<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sma_ekf</name>
  <version>0.1.0</version>
  <description>
    Extended Kalman filter estimating the nine quantities of the SMA actuator (T1, T2,
    xi_s, xi_t, xi, strain, r_el, sigma, h; MODEL.md section 8) from the measured
    strain, using the sma_plant model functions, and its ROS node.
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
  <exec_depend>sma_plant</exec_depend>

  <!-- system (rosdep) dependencies -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
