"""Tables and figures of the evaluation suites (matplotlib, no ROS)."""
