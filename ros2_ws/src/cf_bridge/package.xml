<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cf_bridge</name>
  <version>0.1.0</version>
  <description>SUMO bridge node: owns the libsumo World, publishes states and snapshots, applies commands</description>
  <maintainer email="maintainers@example.org">Car-following stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>cf_msgs</exec_depend>
  <exec_depend>cf_common</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>  <!-- policies' models and metrics -->
  <!-- Also imported, but no rosdep key can name them: this repository's own Python packages
       sumo_bridge and policies (`pip install -e .` at the repository root; `make setup` does
       it) and, through sumo_bridge, libsumo (PyPI libsumo and eclipse-sumo 1.28.0,
       pinned in requirements.txt). -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
