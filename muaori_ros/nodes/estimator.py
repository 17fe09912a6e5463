"""Node `estimator`: snaps, belief over states and predicted tip from pressure and pump status.

Subscribes to /muaori/pressure (GaugePressure) and /muaori/pump/status (PumpStatus), runs the
streaming estimator of `muaori_ros.control.estimator` on each valid reading (the pumped volume
carried forward from the latest status by its flow, the tube compensated with the pump's
stated rate over the interval since the previous reading), publishes every detected snap on
/muaori/snap_events and the belief with the predicted tip on /muaori/state: at each snap and
every `state_period_s`. Readings that are not valid (saturated, stale) are counted and skipped.
"""
from __future__ import annotations

import dataclasses
import math

from ..control.estimator import EstimatedSnap, Estimator
from ..control.snap_detector import DetectorConfig
from ..errors import MuaoriError, ParameterError
from ..io import messages, topics
from ..io.pump_log import interval_flow_ml_min, pumped_volume_at, running_flow_ml_min
from .model_parameters import actuator_from_parameters
from ..runtime.port import Runtime


NODE_NAME = "estimator"


class EstimatorNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME, default_design="")
        resistance = rt.parameter("tube_resistance_kpa_per_ml_min", 0.0,
                                  "sensor offset per unit of flow, R (pump-side sensor)")
        tau = rt.parameter("tube_tau_s", 0.0, "tube time constant R C")
        noise = rt.parameter("noise_kpa", 0.0, "sensor noise, one sigma (0 = estimate online)")
        lsb = rt.parameter("lsb_kpa", 0.0, "quantisation step of the readings (floors the noise)")
        k_sigma = rt.parameter("k_sigma", 6.0, "detection threshold in step standard deviations")
        guard = rt.parameter("guard_samples", 3, "samples skipped after a snap (tube relaxation)")
        initial = rt.parameter("initial_state", "", "state at start, e.g. 000 ('' = all in, "
                                                    "'unknown' = uniform)")
        self.state_period_s = rt.parameter("state_period_s", 0.1, "period of /muaori/state")
        for name, value in (("tube_resistance_kpa_per_ml_min", resistance), ("tube_tau_s", tau),
                            ("noise_kpa", noise), ("lsb_kpa", lsb)):
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"node estimator: {name} must be a finite number >= 0, got {value}")
        if not (math.isfinite(self.state_period_s) and self.state_period_s > 0):
            raise ParameterError(f"node estimator: state_period_s must be > 0, got {self.state_period_s}")
        try:
            config = DetectorConfig(guard=int(guard), k_sigma=k_sigma,
                                    tube_resistance_kpa_per_ml_min=resistance, tube_tau_s=tau,
                                    noise_kpa=noise or None, lsb_kpa=lsb)
        except (MuaoriError, ValueError) as exc:
            raise ParameterError(f"node estimator: {exc}") from exc
        state = None if initial.strip().lower() == "unknown" else \
            (self.actuator.diagram.parse_state(initial) if initial else 0)
        self.estimator = Estimator(self.actuator, config, initial_state=state)
        self.design_text = str(self.actuator.design)
        self.snap_publisher = rt.publisher(topics.SNAP_EVENTS)
        self.state_publisher = rt.publisher(topics.STATE)
        self._status: messages.PumpStatus | None = None
        # The rate over the interval between two readings is what the detector compensates
        # the tube with: the rate before the current run, when the run began, and when the
        # previous reading was taken.
        self._run = (0.0, -math.inf)
        self._previous_reading_s: float | None = None
        self.invalid_readings = 0
        self.volume_ml = math.nan
        self.fault = ""
        rt.subscription(topics.PUMP_STATUS, self._on_status)
        rt.subscription(topics.PRESSURE, self._on_pressure)
        rt.timer(self.state_period_s, self._publish_state)

    def _on_status(self, message) -> None:
        status = messages.read_pump_status(message)
        previous = self._status
        if previous is not None and (status.state, status.flow_ml_min) != \
                (previous.state, previous.flow_ml_min):
            self._run = (running_flow_ml_min(previous), status.t_s)
            if running_flow_ml_min(status) != 0.0 and status.t_s >= previous.t_s:
                # A status sent on a command carries the volume of the pump's last poll,
                # read before the old run's last stretch (io.pump_log.settle_stale_volumes,
                # which a recording can anchor on the next status): live, the old run
                # carried forward to this status is the better volume.
                status = dataclasses.replace(
                    status, pumped_volume_ml=pumped_volume_at(previous, status.t_s))
        self._status = status

    def _on_pressure(self, message) -> None:
        reading = messages.read_gauge_pressure(message)
        if not reading.valid:
            self.invalid_readings += 1
            if self.invalid_readings == 1:
                self.rt.logger.warning(f"pressure reading {reading.status}: skipped (and any after)")
            return
        status = self._status
        if status is None:
            return  # no pumped volume yet: nothing to put the pressure against
        self.volume_ml = pumped_volume_at(status, reading.t_s)
        flow = interval_flow_ml_min(self._previous_reading_s, reading.t_s, self._run[0],
                                    running_flow_ml_min(status), self._run[1])
        try:
            events = self.estimator.push(reading.t_s, self.volume_ml, reading.pressure_kpa, flow)
        except ValueError as exc:   # time going backwards: a restamped or reordered stream
            self.rt.logger.warning(f"pressure at {reading.t_s:.6f} s skipped: {exc}")
            return
        self._previous_reading_s = reading.t_s
        for event in events:
            self._publish_snap(event)
        if events:
            self._publish_state()

    def _publish_snap(self, event: EstimatedSnap) -> None:
        snap, attribution = event.snap, event.attribution
        if attribution.fault:
            self.fault = attribution.fault
            self.rt.logger.warning(f"estimator fault: {attribution.fault}")
        self.snap_publisher.publish(messages.snap_event(
            snap.t_s, snap.direction, snap.pressure_before_kpa,
            group=-1 if attribution.group is None else attribution.group,
            delta_mm=math.nan if attribution.delta_mm is None else float(attribution.delta_mm),
            pressure_before_kpa=snap.pressure_before_kpa, pressure_after_kpa=snap.pressure_after_kpa,
            pumped_volume_ml=snap.volume_ml, confidence=snap.confidence * attribution.probability))

    def _publish_state(self) -> None:
        estimator = self.estimator
        pose = estimator.predicted_pose()
        self.state_publisher.publish(messages.actuator_state(
            self.rt.now_s(), self.actuator.diagram, self.design_text,
            estimator.belief.projected_state_probabilities(), estimator.pressure_kpa,
            self.volume_ml, pose.tip_mm, fault_reason=self.fault))


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(EstimatorNode, NODE_NAME, args)
