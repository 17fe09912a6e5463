"""The sim node as the graph's clock: simulated time, N times faster than the wall, on /clock.

Under ROS the sim node normally runs on the wall clock like hardware. With `publish_clock`
it owns the time instead: a wall timer of `sample_period_s / time_scale` advances the
simulated time by one sample period, fires the sim's own timers (plant samples, the pump
logic's polls and watchdog) in time order, and publishes /clock. Every other node follows
with `use_sim_time:=true`, so the whole graph runs `time_scale` times faster than the wall
and stays consistent when the machine is loaded: a late wall tick only makes simulated time
late, it never makes a sample look old.

`SimClockRuntime` is the Runtime the sim node's parts see: the outer runtime's verbs, but its
own `now_s` and timers on the simulated time.
"""
from __future__ import annotations

import heapq
import itertools
from typing import Any, Callable

from ..errors import ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime


class _SimTimer:
    def __init__(self):
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True


class SimClockRuntime:
    def __init__(self, rt: Runtime, period_s: float, time_scale: float, start_s: float = 0.0):
        if not (time_scale > 0 and time_scale < float("inf")):
            raise ParameterError(f"node {rt.node_name}: time_scale must be a positive number, got {time_scale}")
        self._rt = rt
        self.node_name = rt.node_name
        self.logger = rt.logger
        self.period_s = period_s
        self.time_scale = time_scale
        self._now = float(start_s)
        self._due: list[tuple[float, int, float, Callable[[], None], _SimTimer]] = []
        self._order = itertools.count()
        self._clock_publisher = rt.publisher(topics.CLOCK)
        self._clock_publisher.publish(messages.clock(self._now))
        rt.timer(period_s / time_scale, self.advance)

    def now_s(self) -> float:
        return self._now

    def monotonic_s(self) -> float:
        return self._rt.monotonic_s()

    def timer(self, period_s: float, callback: Callable[[], None]) -> _SimTimer:
        handle = _SimTimer()
        heapq.heappush(self._due, (self._now + period_s, next(self._order), period_s, callback, handle))
        return handle

    def advance(self) -> None:
        """One sample period of simulated time: /clock first, then every timer now due."""
        self._now += self.period_s
        self._clock_publisher.publish(messages.clock(self._now))
        # a hair of slack so that timers on multiples of the period fire on time despite rounding
        horizon = self._now + 1e-9 * max(1.0, abs(self._now))
        while self._due and self._due[0][0] <= horizon:
            due, _, period_s, callback, handle = heapq.heappop(self._due)
            if handle.cancelled:
                continue
            heapq.heappush(self._due, (due + period_s, next(self._order), period_s, callback, handle))
            callback()

    # -- everything else is the outer runtime's --------------------------------------------------
    def parameter(self, name: str, default: Any, description: str) -> Any:
        return self._rt.parameter(name, default, description)

    def publisher(self, topic):
        return self._rt.publisher(topic)

    def subscription(self, topic, callback) -> None:
        self._rt.subscription(topic, callback)

    def service(self, spec, callback) -> None:
        self._rt.service(spec, callback)

    def call_service(self, spec, request, on_response, on_failure=None) -> None:
        self._rt.call_service(spec, request, on_response, on_failure)

    def action_server(self, spec, on_goal, accept=None) -> None:
        self._rt.action_server(spec, on_goal, accept)

    def on_shutdown(self, callback: Callable[[], None]) -> None:
        self._rt.on_shutdown(callback)
