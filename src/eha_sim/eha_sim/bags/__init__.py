"""Bags: crash-safe rosbag2 recording, recovery and reading, and the eha_bag command."""
