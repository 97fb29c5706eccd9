<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>furniture_sim</name>
  <version>0.2.0</version>
  <description>Simulator, evaluation, recording and replay tools for furniture_dsm.</description>
  <maintainer email="furniture_dsm@example.com">furniture_dsm team</maintainer>
  <license>Apache-2.0</license>

  <!-- exactly what the code imports (tests/test_packaging.py reads the imports) -->
  <exec_depend>furniture_dsm</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>furniture_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-foxglove-sdk</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pyrvo</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
