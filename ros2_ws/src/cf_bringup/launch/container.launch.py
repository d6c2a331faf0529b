"""Like graph.launch.py, with every controller node in one process (controller_container)."""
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
    params = os.path.join(get_package_share_directory("cf_bringup"), "config", f"{scenario}.yaml")
    shared = {"num_controlled": count}
    ids = [f"av_{i}" for i in range(count)]
    return [
        Node(package="cf_bridge", executable="bridge_node", name="sumo_bridge",
             parameters=[params, shared], output="screen"),
        Node(package="cf_controller", executable="controller_container", output="screen",
             parameters=[params, {"vehicle_ids": ids, "model": model}]),
        Node(package="cf_recorder", executable="recorder_node", name="recorder",
             parameters=[params, shared, {"controller": model}], output="screen"),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("scenario", default_value="ring_ramps"),
        DeclareLaunchArgument("num_controlled", default_value="5"),
        DeclareLaunchArgument("model", default_value="idm"),
        OpaqueFunction(function=nodes),
    ])
