"""Recording runs to MCAP (rosbag2 conventions) and reading them back."""
