"""A simulated clock paced to the wall, so a person can watch a simulated run as it happens.

Time is still the simulation's own (it starts at `start_s` and jumps from event to event, so
every message, stamp and bag entry is the one an unpaced run makes); only `wait_until`
differs: it sleeps until the wall clock has caught up with the event, at `speed` simulated
seconds per wall second. A run that falls behind (events costing more than their share of
the wall) is not hurried to catch up: it simply runs as fast as it can until it is back on
schedule. The wall origin is taken at the first wait, when the graph starts running, so the
time spent building the nodes does not count against the schedule.
"""
from __future__ import annotations

import math
import time
from typing import Any

from .. import units
from ..errors import ParameterError


class PacedSimClock:
    """Simulated time that never runs ahead of the wall (times `speed`)."""

    wall = False

    def __init__(self, speed: float = 1.0, start_s: float = 0.0, source: Any = time):
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
            raise ParameterError(f"the live speed factor must be a positive number, got {speed!r}")
        self.speed = float(speed)
        self._source = source
        self.now_ns = units.seconds_to_ns(start_s)
        self._sim0_ns = self.now_ns
        self._wall0_ns: int | None = None

    def wall_due_ns(self, t_ns: int) -> int:
        """The monotonic wall time at which simulated time t_ns is due."""
        if self._wall0_ns is None:
            self._wall0_ns = self._source.monotonic_ns()
        return self._wall0_ns + round((t_ns - self._sim0_ns) / self.speed)

    def wait_until(self, t_ns: int) -> None:
        delay = (self.wall_due_ns(t_ns) - self._source.monotonic_ns()) / units.NS_PER_S
        if delay > 0:
            self._source.sleep(delay)
        self.now_ns = max(self.now_ns, t_ns)
