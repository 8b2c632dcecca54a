<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nnod_planner</name>
  <version>0.1.0</version>
  <description>Neural nonlinear opinion dynamics and a feedback-Nash ILQ game planner for racing (pure JAX core plus ROS 2 nodes).</description>
  <maintainer email="dev@nnod.invalid">nnod developers</maintainer>
  <license>BSD-3-Clause</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>race_sim</exec_depend>
  <exec_depend>nnod_msgs_py</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
