"""Node `sweep`: an open-loop pressure sweep, the paper's characterisation run (Fig. 1d-e).

Inflates at `rate_ml_min` until the measured pressure reaches `max_kpa`, deflates until it
reaches `min_kpa`, then returns to `end_kpa` and stops; `cycles` times. Reversals are
triggered by `/muaori/pressure`; the pump node's own limits still apply (a sweep past them
ends in the pump's safety stop, and the sweep then ends too).

With a `design` (a scene passes its own) the node also knows the volume its sweep should
move, from the model's cavity curves on the branches each phase ends on (an estimate: the
tubing's own compliance is left out), and reports its progress against it (`progress()`,
which `muaori run` prints); without one, progress counts phases.
"""
from __future__ import annotations

import math

from ..errors import ParameterError
from ..pump_rates import check_rate
from ..io import messages, topics
from ..runtime.port import Runtime

NODE_NAME = "sweep"


class SweepNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.max_kpa = rt.parameter("max_kpa", 45.0, "reverse to deflation at this pressure")
        self.min_kpa = rt.parameter("min_kpa", -40.0, "reverse to inflation at this pressure")
        self.end_kpa = rt.parameter("end_kpa", 0.0, "stop here after the last cycle")
        self.rate = rt.parameter("rate_ml_min", 10.0, "pump rate (mL/min)")
        self.cycles = rt.parameter("cycles", 1, "number of inflate-deflate cycles")
        start_s = rt.parameter("start_delay_s", 1.0, "wait this long before the first command")
        if not (self.min_kpa < min(0.0, self.end_kpa) and self.max_kpa > max(0.0, self.end_kpa)):
            raise ParameterError("node sweep: need min_kpa < end_kpa, 0 < max_kpa")
        if not (math.isfinite(self.rate) and self.rate > 0 and self.cycles >= 1 and start_s >= 0):
            raise ParameterError("node sweep: rate_ml_min > 0, cycles >= 1, start_delay_s >= 0")
        check_rate("node sweep: rate_ml_min", self.rate, ParameterError)
        design = rt.parameter("design", "", "design the sweep's volume is planned for ('' = none)")
        library = rt.parameter("library", "", "module library YAML ('' = the shipped one)")
        self.planned_volume_ml = math.nan
        if design:
            from ..errors import MuaoriError
            from ..model.actuator import load_actuator
            try:
                self.planned_volume_ml = planned_volume_ml(
                    load_actuator(design, library), self.phase_pressures())
            except MuaoriError as exc:
                raise ParameterError(f"node sweep: {exc}") from exc
        self.moved_ml = 0.0
        self._last_volume_ml = math.nan
        self.phase = "waiting"
        self.cycle = 0
        self.pressure_kpa = math.nan
        self.pump_state = ""
        self.start_s = rt.now_s() + start_s
        self.log: list[tuple[float, str]] = []
        self.command_pub = rt.publisher(topics.PUMP_COMMAND)
        rt.subscription(topics.PRESSURE, self.on_pressure)
        rt.subscription(topics.PUMP_STATUS, self.on_status)
        rt.timer(0.05, self.on_tick)

    @property
    def finished(self) -> bool:
        return self.phase in ("done", "aborted")

    def on_pressure(self, message) -> None:
        reading = messages.read_gauge_pressure(message)
        if reading.valid:
            self.pressure_kpa = reading.pressure_kpa
            self.on_tick()

    def phase_pressures(self) -> list[float]:
        """The pressures the sweep turns at, from 0: max, min (each cycle), then end."""
        return [0.0] + [self.max_kpa, self.min_kpa] * int(self.cycles) + [self.end_kpa]

    def progress(self) -> tuple[float, float, str]:
        """(done, total, what): volume moved of the planned volume, or phases without a design."""
        if math.isfinite(self.planned_volume_ml):
            return self.moved_ml, self.planned_volume_ml, "mL of the sweep's planned volume"
        phases = 2 * int(self.cycles) + 1
        done = {"waiting": 0, "inflating": 2 * self.cycle - 2, "deflating": 2 * self.cycle - 1,
                "returning": phases - 1}.get(self.phase, phases)
        return float(done), float(phases), "sweep phases"

    def on_status(self, message) -> None:
        status = messages.read_pump_status(message)
        self.pump_state = status.state
        if math.isfinite(self._last_volume_ml) and math.isfinite(status.pumped_volume_ml):
            self.moved_ml += abs(status.pumped_volume_ml - self._last_volume_ml)
        self._last_volume_ml = status.pumped_volume_ml
        if self.pump_state in ("safety_stop", "lost", "stalled") and self.phase not in ("done", "aborted"):
            self._enter("aborted", 0.0)

    def _enter(self, phase: str, flow: float) -> None:
        self.phase = phase
        self.log.append((self.rt.now_s(), phase))
        self.rt.logger.info(f"sweep: {phase} at {self.pressure_kpa:.2f} kPa")
        mode = "flow" if flow else "stop"
        self.command_pub.publish(messages.pump_command(self.rt.now_s(), mode, flow))

    def on_tick(self) -> None:
        p = self.pressure_kpa
        if self.phase == "waiting":
            if self.rt.now_s() >= self.start_s and math.isfinite(p):
                self.cycle = 1
                self._enter("inflating", self.rate)
        elif self.phase == "inflating" and p >= self.max_kpa:
            self._enter("deflating", -self.rate)
        elif self.phase == "deflating" and p <= self.min_kpa:
            if self.cycle < self.cycles:
                self.cycle += 1
                self._enter("inflating", self.rate)
            else:
                self._enter("returning", self.rate if self.end_kpa > p else -self.rate)
        elif self.phase == "returning" and p >= self.end_kpa:
            self._enter("done", 0.0)


def planned_volume_ml(actuator, pressures_kpa: list[float]) -> float:
    """Volume a sweep through `pressures_kpa` (starting all in, at the first) moves in total.

    Each turn ends on the branches the model's mean thresholds give: a group is out after a
    rise past its p+ and in after a fall past its p-."""
    groups = actuator.diagram.groups
    state, total = 0, 0.0
    for start, end in zip(pressures_kpa, pressures_kpa[1:]):
        before = float(actuator.cavity_volume_ml(state, start))
        for i, group in enumerate(groups):
            if end > start and end >= group.p_plus.mean_kpa:
                state |= 1 << i
            elif end < start and end <= group.p_minus.mean_kpa:
                state &= ~(1 << i)
        total += abs(float(actuator.cavity_volume_ml(state, end)) - before)
    return total


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(SweepNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
