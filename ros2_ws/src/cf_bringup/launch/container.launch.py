"""graph.launch.py with every controller node in one process (controller_container).

  ros2 launch cf_bringup container.launch.py scenario:=platoon model:=bcm steps:=600

Takes exactly the arguments of graph.launch.py (it includes it with ``container:=true``).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource


def generate_launch_description():
    graph = os.path.join(get_package_share_directory("cf_bringup"), "launch", "graph.launch.py")
    return LaunchDescription(
        [
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(graph), launch_arguments={"container": "true"}.items()
            )
        ]
    )
