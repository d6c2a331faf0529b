"""ROS-side helpers shared by the nodes: parameter declaration from specs, QoS, conversions."""
