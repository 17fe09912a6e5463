"""Input and output: message types and their mapping, rosbag2 bags, pump logs."""
