"""Logs (CSV pump logs, rosbag2) and the mapping between domain objects and messages."""
