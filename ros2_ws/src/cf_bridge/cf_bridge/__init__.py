"""The SUMO bridge node: owns the World and turns it into ROS topics."""
