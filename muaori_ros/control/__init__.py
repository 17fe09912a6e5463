"""Estimation and control logic in plain Python: snap detection, state belief, calibration."""
