<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>unitree_hg</name>
  <version>0.1.0</version>
  <description>
    Unitree G1 low-level interfaces (LowCmd, LowState, MotorCmd, MotorState, IMUState) with the
    same package, type names and field layout as Unitree's unitree_ros2, so that DDS type names
    match the robot's. Definitions written from the published field layout.
  </description>
  <maintainer email="s3-dev@example.com">S3 developers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
