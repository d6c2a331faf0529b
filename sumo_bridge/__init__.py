"""The traffic world: SUMO scenario builders and the libsumo ``World`` (no ROS imports)."""
