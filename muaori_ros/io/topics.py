"""Every topic, service and action of the stack: name, type and QoS, in one table.

Publishers and subscribers both take their QoS from here, so the two ends of a topic can
never disagree (a reliable subscription gets nothing from a best-effort publisher in ROS).
"""
from __future__ import annotations

from ..runtime.port import ActionSpec, ServiceSpec, Topic
from ..runtime.qos import COMMANDS, EVENTS, LATCHED, SENSOR_DATA, Qos
from . import messages as m

# Best effort as sensor data, but a deep queue: a subscriber held up for a moment (a loaded
# machine, a graph run faster than the wall) takes the samples late instead of losing them.
PRESSURE = Topic("/muaori/pressure", m.GAUGE_PRESSURE, Qos("best_effort", "volatile", 100))
PRESSURE_ABSOLUTE = Topic("/muaori/pressure/absolute", m.FLUID_PRESSURE, SENSOR_DATA)
PUMP_COMMAND = Topic("/muaori/pump/command", m.PUMP_COMMAND, COMMANDS)
# Latched, and deep: the estimator puts each sample against the status stamped before it,
# so the statuses of quick rate changes must all arrive.
PUMP_STATUS = Topic("/muaori/pump/status", m.PUMP_STATUS, Qos("reliable", "transient_local", 200))
SNAP_EVENTS = Topic("/muaori/snap_events", m.SNAP_EVENT, EVENTS)
SIM_SNAP_EVENTS = Topic("/muaori/sim/snap_events", m.SNAP_EVENT, EVENTS)
STATE = Topic("/muaori/state", m.ACTUATOR_STATE, LATCHED)
PLAN = Topic("/muaori/plan", m.PRESSURE_PATH, LATCHED)
TARGET = Topic("/muaori/target", m.POINT_STAMPED, COMMANDS)
# Status streams: latched, and deep enough that every change of a quick succession arrives
# (with depth 1 a subscriber busy for a moment keeps only the last); a late joiner gets the
# current one (`ros2 topic echo --once` showed the oldest of twenty).
STATUS = Qos("reliable", "transient_local", 20, late_joiner_depth=1)
SEQUENCER_STATUS = Topic("/muaori/sequencer/status", m.DIAGNOSTIC_STATUS, STATUS)
# The planner's answer to each target (planned, preempting, refused, rejected, with the reason),
# and whether it is ready: what a sender of /muaori/target watches.
PLANNER_STATUS = Topic("/muaori/planner/status", m.DIAGNOSTIC_STATUS, STATUS)
# The planner asks the sequencer to stop the running path for a new target (the reason).
PREEMPT = Topic("/muaori/sequencer/preempt", m.STRING, COMMANDS)
MARKERS = Topic("/muaori/markers", m.MARKER_ARRAY, LATCHED)
# rclpy's time source takes /clock best effort, depth 1: only the newest time matters.
CLOCK = Topic("/clock", m.CLOCK, Qos("best_effort", "volatile", 1))

PLAN_SERVICE = ServiceSpec("/muaori/plan_path", m.PLAN_PATH)
REACH_ACTION = ActionSpec("/muaori/reach_target", m.REACH_TARGET)

TOPICS = (PRESSURE, PRESSURE_ABSOLUTE, PUMP_COMMAND, PUMP_STATUS, SNAP_EVENTS, SIM_SNAP_EVENTS,
          STATE, PLAN, TARGET, SEQUENCER_STATUS, PLANNER_STATUS, PREEMPT, MARKERS, CLOCK)
