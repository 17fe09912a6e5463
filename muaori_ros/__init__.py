"""MuA-Ori control stack: model, inverse design, simulator, drivers and ROS 2 node shells."""

__version__ = "0.1.0"
