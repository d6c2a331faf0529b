<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cf_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up: params YAML per scenario and launch files</description>
  <maintainer email="maintainers@example.org">Car-following stack maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>cf_bridge</exec_depend>
  <exec_depend>cf_controller</exec_depend>
  <exec_depend>cf_recorder</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- graph.launch.py: the node plan (cf_common.node_plan); the params file's defaults are
       read with cf_harness.run_options (this repository's own package, pip-installed) -->
  <exec_depend>cf_common</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
