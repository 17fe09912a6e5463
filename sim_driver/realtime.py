"""The simulator's Plant on the wall clock, shared by the pump and sensor twins.

The Plant has no wall clock (docs/numerics.md: none in the model); the twins serve real ports in
real time. This wrapper owns the mapping `plant time = start + time_scale * (wall - wall0)`
and a lock, so the pump twin's flow changes and the sensor twin's samples act on one plant
in one order: what the pump pumps is what the sensor sees.
"""
from __future__ import annotations

import threading
import time


class RealTimePlant:
    def __init__(self, plant, time_scale: float = 1.0, clock=time.monotonic):
        if not time_scale > 0:
            raise ValueError(f"time scale must be > 0, not {time_scale}")
        self.plant, self.time_scale, self.clock = plant, float(time_scale), clock
        self.lock = threading.RLock()
        self._wall0, self._plant0 = clock(), plant.t_s
        self.events: list = []

    def plant_time(self, wall: float | None = None) -> float:
        wall = self.clock() if wall is None else wall
        return self._plant0 + self.time_scale * (wall - self._wall0)

    def sync(self, wall: float | None = None):
        """Advance the plant to now; returns it (call under `lock` to read several values)."""
        with self.lock:
            target = self.plant_time(wall)
            if target > self.plant.t_s:
                self.events.extend(self.plant.advance(target))
            return self.plant

    def set_flow(self, flow_ml_min: float, wall: float | None = None) -> None:
        with self.lock:
            self.sync(wall)
            self.plant.set_flow(flow_ml_min)


class PlantClock:
    """A graph clock on the twins' plant time (seconds since the plant started), which runs
    `time_scale` times the wall: stamps, timers and periods of a graph on it are the plant's,
    as on the simulator, while the devices answer on the wall clock. Waiting sleeps the
    wall's share of the wait."""

    wall = True

    def __init__(self, plant: RealTimePlant, sleep=time.sleep):
        self.plant, self._sleep = plant, sleep

    @property
    def now_ns(self) -> int:
        return round(self.plant.plant_time() * 1e9)

    def wait_until(self, t_ns: int) -> None:
        delay = (t_ns - self.now_ns) / 1e9 / self.plant.time_scale
        if delay > 0:
            self._sleep(delay)
