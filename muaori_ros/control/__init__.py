"""Closed-loop control: estimator, planner and sequencer logic (plain Python, no ROS)."""
