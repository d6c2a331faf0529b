"""The recorder node: online metrics, the episode summary and a rosbag2 (MCAP) bag."""
