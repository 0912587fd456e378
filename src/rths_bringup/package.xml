<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rths_bringup</name>
  <version>0.1.0</version>
  <description>Runs a configured virtual RTHS: the rths command line, run configurations, the rosbag2 recorder node and reports.</description>
  <maintainer email="maintainers@rths.example.org">RTHS maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rths_msgs_py</exec_depend>
  <exec_depend>rths_numerical</exec_depend>
  <exec_depend>rths_actuator_sim</exec_depend>
  <exec_depend>rths_compensator</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rosbags</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
