<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cf_common</name>
  <version>0.1.0</version>
  <description>Shared ROS helpers: parameters from specs, QoS, message conversions</description>
  <maintainer email="maintainers@example.org">Car-following stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>cf_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>  <!-- graph_runner's params file -->
  <exec_depend>python3-numpy</exec_depend>  <!-- policies' models and metrics -->
  <!-- Also imported, but no rosdep key can name them: this repository's own Python packages
       sumo_bridge and policies (`pip install -e .` at the repository root; `make setup` does
       it). -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
