"""The actuator's base frame: targets and markers are in it (kept apart so nodes that only draw
or check frames import nothing of the planner)."""

DEFAULT_FRAME = "muaori_base"
