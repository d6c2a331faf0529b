<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cf_controller</name>
  <version>0.1.0</version>
  <description>Controller node: one vehicle's car-following model, swappable at runtime</description>
  <maintainer email="maintainers@example.org">Car-following stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>cf_msgs</exec_depend>
  <exec_depend>cf_common</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>  <!-- policies' models and metrics -->
  <exec_depend>python3-torch</exec_depend>  <!-- the learned models (torch 2.13.0 CPU from PyPI in .venv) -->
  <!-- Also imported, but no rosdep key can name them: this repository's own Python packages
       sumo_bridge and policies (`pip install -e .` at the repository root; `make setup` does
       it). -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
