"""Simulated hardware: the hydraulic plant (pump, tubing, cavity, snapping), sensor and faults."""
