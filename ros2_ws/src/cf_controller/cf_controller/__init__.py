"""The controller node: one vehicle's car-following model as a ROS 2 node."""
