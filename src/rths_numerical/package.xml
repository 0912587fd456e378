<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rths_numerical</name>
  <version>0.1.0</version>
  <description>Numerical substructure of a real-time hybrid simulation: MDOF linear structure, CR and Newmark integrators, ground motions, and the node that publishes the desired interface motion.</description>
  <maintainer email="maintainers@rths.example.org">RTHS maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rths_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
