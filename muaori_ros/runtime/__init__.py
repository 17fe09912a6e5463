"""The runtime port node shells are written against, and its two implementations.

`LocalRuntime` (local.py) runs many shells in one process on a deterministic scheduler;
`RosRuntime` (ros.py) maps the same verbs onto one rclpy node. Nothing here imports rclpy
except ros.py, and ros.py only when it is used.
"""
from .port import ActionSpec, GoalHandle, Publisher, Runtime, ServiceSpec, Timer, Topic
from .qos import COMMANDS, EVENTS, LATCHED, SENSOR_DATA, Qos

__all__ = ["ActionSpec", "GoalHandle", "Publisher", "Runtime", "ServiceSpec", "Timer", "Topic",
           "Qos", "COMMANDS", "EVENTS", "LATCHED", "SENSOR_DATA"]
