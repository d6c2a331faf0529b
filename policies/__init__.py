"""Controllers, observation, metrics and learning of the car-following stack (no ROS imports)."""
