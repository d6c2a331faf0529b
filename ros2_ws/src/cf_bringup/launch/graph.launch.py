"""The graph of one experiment, as scripts/run.py starts it (needs a real ROS 2 install).

  ros2 launch cf_bringup graph.launch.py scenario:=platoon num_controlled:=10 model:=bcm \
      bag_path:=/data/bags/platoon summary_path:=/data/platoon.json

Starts the bridge, one controller node per vehicle (av_0 ... av_{n-1}) and the recorder,
all with the scenario's params file from cf_bringup/config.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def nodes(context):
    scenario = LaunchConfiguration("scenario").perform(context)
    count = int(LaunchConfiguration("num_controlled").perform(context))
    model = LaunchConfiguration("model").perform(context)
    params = LaunchConfiguration("params_file").perform(context) or os.path.join(
        get_package_share_directory("cf_bringup"), "config", f"{scenario}.yaml")
    shared = {"num_controlled": count}
    actions = [Node(package="cf_bridge", executable="bridge_node", name="sumo_bridge",
                    parameters=[params, shared], output="screen")]
    for index in range(count):
        vehicle = f"av_{index}"
        actions.append(Node(package="cf_controller", executable="controller_node",
                            name=f"controller_{vehicle}", output="screen",
                            parameters=[params, {"vehicle_id": vehicle, "model": model}]))
    recorder = {"controller": model,
                "bag_path": LaunchConfiguration("bag_path").perform(context),
                "summary_path": LaunchConfiguration("summary_path").perform(context)}
    actions.append(Node(package="cf_recorder", executable="recorder_node", name="recorder",
                        parameters=[params, shared, recorder], output="screen"))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="ring_ramps"),
        DeclareLaunchArgument("num_controlled", default_value="5"),
        DeclareLaunchArgument("model", default_value="idm"),
        DeclareLaunchArgument("params_file", default_value=""),
        DeclareLaunchArgument("bag_path", default_value=""),
        DeclareLaunchArgument("summary_path", default_value=""),
        OpaqueFunction(function=nodes),
    ])
