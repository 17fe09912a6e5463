"""State estimation: the readings' model, snap detection, log problems, belief, tube, calibration."""
