"""Sensor transfer functions shared by the simulator's sensor model and the real drivers."""
