<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sma_msgs</name>
  <version>0.1.0</version>
  <description>
    Messages of the SMA actuator workspace: strain measurement, voltage command, plant
    ground truth, estimated state with covariance, control zone, strain reference and
    controller status. Units of every field are stated in the .msg files (SI-based set of
    MODEL.md section 1: degC, MPa, strain as a fraction, W/(m^2 K), V, ohm, W).
  </description>
  <maintainer email="maintainers@example.org">SMA workspace maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
