<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>s3_eval</name>
  <version>0.1.0</version>
  <description>Evaluation runner: prompts x samples x retargeters through generation, retargeting and rollout, cached per sample (issue 15). A tool, not a node: it composes the stage libraries in-process.</description>
  <maintainer email="s3-dev@example.com">S3 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>s3_msgs</exec_depend>
  <exec_depend>s3_ros</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
