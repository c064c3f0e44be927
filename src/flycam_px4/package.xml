<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flycam_px4</name>
  <version>0.1.0</version>
  <description>The flycam agents on PX4: a bridge node per vehicle (px4_msgs over uXRCE-DDS: odometry, trajectory setpoints, mission, safety, camera mount report) and the scene node that gives PX4 SITL vehicles cameras, a target and proximity readings.</description>
  <maintainer email="maintainers@flycam.dev">flycam maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>px4_msgs</exec_depend>
  <exec_depend>flycam_msgs</exec_depend>
  <exec_depend>flycam_agent</exec_depend>
  <exec_depend>flycam_world</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
