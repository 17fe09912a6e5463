"""Node `characterise`: the characterisation protocol on one specimen (muaori_ros.characterise.protocol).

Fills the specimen (if mounted dry), then inflates until the estimator believes every group
out and on by `margin_kpa` past the last outward snap, reverses, deflates likewise, `cycles`
times, then returns to 0 kPa. Takes `/muaori/pressure`, `/muaori/pump/status` and the
estimator's `/muaori/state` and `/muaori/snap_events` (so a scene runs an `estimator` node
beside it), commands `/muaori/pump/command`. Its limits are the library's structural limits,
the pump's pressure and volume limits (give it the pump node's own) and the sensor's range;
the pump node still enforces its limits by itself. `muaori characterise` runs it once per
specimen; `ros2 run muaori_ros characterise` beside the hardware nodes and the estimator does
the same under ROS.
"""
from __future__ import annotations

import math

from ..characterise.protocol import FILL_MODES, Protocol, plan_for
from ..errors import ParameterError
from ..io import messages, topics
from ..runtime.port import Runtime
from ..sensors.asdx import AsdxTransfer
from .model_parameters import actuator_from_parameters

NODE_NAME = "characterise"


class CharacteriseNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME)
        sensor = AsdxTransfer()
        fill = rt.parameter("fill", "pump", "pump: the specimen is mounted dry and filled by the "
                                            "pump (its rest volume measured); prefilled: full already")
        if fill not in FILL_MODES:
            raise ParameterError(f"node {NODE_NAME}: fill must be one of {', '.join(FILL_MODES)}, "
                                 f"got {fill!r}")
        try:
            plan = plan_for(
                self.actuator,
                rate_ml_min=rt.parameter("rate_ml_min", 10.0, "pump rate (mL/min)"),
                cycles=rt.parameter("cycles", 3, "inflate-deflate cycles"),
                margin_kpa=rt.parameter("margin_kpa", 3.0, "go this far past the last snap of a leg (kPa)"),
                fill=fill,
                pump_pressure_kpa=(rt.parameter("min_pressure_kpa", -60.0, "the pump node's lower pressure limit"),
                                   rt.parameter("max_pressure_kpa", 60.0, "the pump node's upper pressure limit")),
                pump_volume_ml=(rt.parameter("min_volume_ml", -25.0, "the pump node's lower volume limit"),
                                rt.parameter("max_volume_ml", 25.0, "the pump node's upper volume limit")),
                sensor_range_kpa=(rt.parameter("sensor_min_kpa", sensor.pmin_kpa, "sensor range, low end (kPa)"),
                                  rt.parameter("sensor_max_kpa", sensor.pmax_kpa, "sensor range, high end (kPa)")),
                limit_guard_kpa=rt.parameter("limit_guard_kpa", 1.0,
                                             "turn this far inside every pressure limit (kPa)"),
                fill_rise_kpa=rt.parameter("fill_rise_kpa", 2.0,
                                           "the fill is over when the pressure rose this much (kPa)"),
                estimator_silence_s=rt.parameter("estimator_silence_s", 10.0,
                                                 "end the run when the estimator is silent this long (s)"),
                hold_s=rt.parameter("hold_s", 2.0, "pump stopped this long at each turn (s)"))
        except ParameterError as exc:
            raise ParameterError(f"node {NODE_NAME}: {exc}") from exc
        start_delay = rt.parameter("start_delay_s", 1.0, "wait this long before the first command (s)")
        if not (math.isfinite(start_delay) and start_delay >= 0):
            raise ParameterError(f"node {NODE_NAME}: start_delay_s must be >= 0, got {start_delay}")
        self.protocol = Protocol(plan, start_s=rt.now_s() + start_delay)
        self.command_pub = rt.publisher(topics.PUMP_COMMAND)
        rt.subscription(topics.PRESSURE, self.on_pressure)
        rt.subscription(topics.PUMP_STATUS, self.on_status)
        rt.subscription(topics.STATE, self.on_state)
        rt.subscription(topics.SNAP_EVENTS, self.on_snap)
        rt.timer(0.05, self.on_tick)

    @property
    def finished(self) -> bool:
        return self.protocol.finished

    def progress(self) -> tuple[float, float, str]:
        return self.protocol.progress()

    def on_pressure(self, message) -> None:
        reading = messages.read_gauge_pressure(message)
        if reading.valid:
            self.protocol.on_pressure(reading.t_s, reading.pressure_kpa)
            self.on_tick()

    def on_status(self, message) -> None:
        status = messages.read_pump_status(message)
        self.protocol.on_pump(status.t_s, status.state, status.pumped_volume_ml)
        self.on_tick()

    def on_state(self, message) -> None:
        belief = messages.read_actuator_state(message)
        self.protocol.on_belief(self.rt.now_s(), belief.state, belief.pressure_kpa, belief.fault_reason)

    def on_snap(self, message) -> None:
        snap = messages.read_snap_event(message)
        self.protocol.on_snap(snap.t_s, snap.direction, snap.pressure_kpa)

    def on_tick(self) -> None:
        phase = self.protocol.phase
        flow = self.protocol.tick(self.rt.now_s())
        if self.protocol.phase != phase:
            self.rt.logger.info(f"characterise: {self.protocol.phase} (cycle {self.protocol.cycle})")
        if flow is not None:
            mode = "flow" if flow else "stop"
            self.command_pub.publish(messages.pump_command(self.rt.now_s(), mode, flow))

    def report(self) -> dict:
        summary = self.protocol.report()
        fault = summary.get("fault")
        return {"characterise": summary, "faults": [fault] if fault else []}


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(CharacteriseNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
