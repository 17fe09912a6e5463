"""Node `estimator`: snaps, belief over states and predicted tip from pressure and pump status.

Subscribes to /muaori/pressure (GaugePressure) and /muaori/pump/status (PumpStatus), runs the
streaming estimator of `muaori_ros.estimation.estimator` on each valid reading (the pumped volume
carried forward from the last status stamped at or before it, by its flow; the tube
compensated with the pump's stated rate over the interval since the previous reading),
publishes every detected snap on /muaori/snap_events and the belief with the predicted tip on
/muaori/state: at each snap and every `state_period_s`. Readings that are not valid (saturated,
stale) are counted and skipped; what the estimator names as a problem of the readings (a
flat top, pressure moving while the pump's volume stands still, a gap) is logged once each, and
a snap the belief holds happened unseen goes out like any other, at the end of its interval,
with the belief's probability as its confidence.

The two topics come from different devices (or processes), so a reading can arrive before the
status of a rate change that happened before it. Readings therefore wait, in stamp order, until
a status stamped at or after them has arrived (the pump sends one at every command and every
poll, each stating the volume at its own stamp), at most `status_wait_s` of data time. The
belief's stamp is the data time it is up to (the newest reading taken), not the clock: a
consumer (the sequencer) can tell a late belief from one that has seen no snap.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from ..estimation.estimator import EstimatedSnap, Estimator
from ..estimation.detector import DetectorConfig
from ..errors import MuaoriError, ParameterError
from ..io import messages, topics
from ..io.pump_log import interval_flow_ml_min, pumped_volume_at, running_flow_ml_min
from .model_parameters import actuator_from_parameters
from ..runtime.port import Runtime


NODE_NAME = "estimator"
STATUS_HISTORY = 64     # statuses kept to find the one before each waiting reading
FAST_AFTER_STOP_S = 10.0   # data time after the pump stopped that /muaori/state stays at state_period_s


class EstimatorNode:
    def __init__(self, rt: Runtime):
        self.rt = rt
        self.actuator = actuator_from_parameters(rt, NODE_NAME, default_design="")
        resistance = rt.parameter("tube_resistance_kpa_per_ml_min", 0.0,
                                  "sensor offset per unit of flow, R (pump-side sensor)")
        tau = rt.parameter("tube_tau_s", 0.0, "tube time constant R C")
        noise = rt.parameter("noise_kpa", 0.0, "sensor noise, one sigma (0 = estimate online)")
        lsb = rt.parameter("lsb_kpa", 0.0, "quantisation step of the readings (floors the noise)")
        false_alarms = rt.parameter("false_alarms_per_hour", DetectorConfig().false_alarms_per_hour,
                                    "snap test's false-alarm rate per hour of readings "
                                    "(sets its threshold)")
        guard = rt.parameter("guard_samples", 3, "samples skipped after a snap (tube relaxation)")
        initial = rt.parameter("initial_state", "", "state at start, e.g. 000 ('' = all in, "
                                                    "'unknown' = uniform)")
        self.status_wait_s = rt.parameter("status_wait_s", 1.0, "longest a reading waits (data time) "
                                          "for the pump status covering it")
        self.state_period_s = rt.parameter("state_period_s", 0.1, "period of /muaori/state while "
                                           "the pump runs and for a while after it stopped")
        self.idle_state_period_s = rt.parameter(
            "idle_state_period_s", 1.0, f"period of /muaori/state once the pump has been stopped "
                                        f"for {FAST_AFTER_STOP_S:g} s (a snap is published at once)")
        for name, value in (("tube_resistance_kpa_per_ml_min", resistance), ("tube_tau_s", tau),
                            ("noise_kpa", noise), ("lsb_kpa", lsb)):
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"node estimator: {name} must be a finite number >= 0, got {value}")
        for name in ("state_period_s", "idle_state_period_s", "status_wait_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ParameterError(f"node estimator: {name} must be > 0, got {getattr(self, name)}")
        try:
            config = DetectorConfig(guard=int(guard), false_alarms_per_hour=false_alarms,
                                    tube_resistance_kpa_per_ml_min=resistance, tube_tau_s=tau,
                                    noise_kpa=noise or None, lsb_kpa=lsb)
        except ParameterError:
            raise   # already names the node and the parameter
        except (MuaoriError, ValueError) as exc:
            raise ParameterError(f"node estimator: {exc}") from exc
        state = None if initial.strip().lower() == "unknown" else \
            (self.actuator.diagram.parse_state(initial) if initial else 0)
        self.estimator = Estimator(self.actuator, config, initial_state=state)
        self.design_text = str(self.actuator.design)
        self.snap_publisher = rt.publisher(topics.SNAP_EVENTS)
        self.state_publisher = rt.publisher(topics.STATE)
        # Each status with the run it belongs to: (status, rate before the run, run start time).
        # The rate over the interval between two readings is what the detector compensates the
        # tube with.
        self._statuses: deque[tuple[messages.PumpStatus, float, float]] = deque(maxlen=STATUS_HISTORY)
        self._waiting: deque[messages.PressureReading] = deque()
        self._data_t: float | None = None
        self.invalid_readings = 0
        self._problems_logged = 0
        self.volume_ml = math.nan
        self.fault = ""
        rt.subscription(topics.PUMP_STATUS, self._on_status)
        rt.subscription(topics.PRESSURE, self._on_pressure)
        self._stopped_since: float | None = None    # data time the pump was last seen stopping
        self._state_timer = rt.timer(self.state_period_s, self._on_state_timer)
        self._state_timer_period = self.state_period_s

    def _pace_state(self, period_s: float) -> None:
        """The state's period: fast while the pump runs and for FAST_AFTER_STOP_S after (the
        sequencer waits on the belief's stamps while it settles and confirms), slow at rest."""
        if period_s != self._state_timer_period:
            self._state_timer.cancel()
            self._state_timer = self.rt.timer(period_s, self._on_state_timer)
            self._state_timer_period = period_s

    def _on_state_timer(self) -> None:
        if self._stopped_since is not None and self._data_t is not None and \
                self._data_t - self._stopped_since > FAST_AFTER_STOP_S:
            self._pace_state(self.idle_state_period_s)
        self._publish_state()

    def _on_status(self, message) -> None:
        status = messages.read_pump_status(message)
        if self._statuses:
            previous, before, start = self._statuses[-1]
            if status.t_s < previous.t_s:
                return   # an old status, re-delivered (latched) or reordered: the history has newer
            if (status.state, status.flow_ml_min) != (previous.state, previous.flow_ml_min):
                before, start = running_flow_ml_min(previous), status.t_s
        else:
            before, start = 0.0, -math.inf
        self._statuses.append((status, before, start))
        if status.flow_ml_min != 0.0:
            self._stopped_since = None
            self._pace_state(self.state_period_s)
        elif self._stopped_since is None:
            self._stopped_since = status.t_s
        self._take_waiting()

    def _on_pressure(self, message) -> None:
        reading = messages.read_gauge_pressure(message)
        if not reading.valid:
            self.invalid_readings += 1
            if self.invalid_readings == 1:
                self.rt.logger.warning(f"pressure reading {reading.status}: skipped (and any after)")
            return
        self._waiting.append(reading)
        self._take_waiting()

    def _status_before(self, t_s: float) -> tuple[messages.PumpStatus, float, float] | None:
        for entry in reversed(self._statuses):
            if entry[0].t_s <= t_s:
                return entry
        return None

    def _take_waiting(self) -> None:
        """Run the estimator on every waiting reading whose pumped volume is known."""
        published = False
        newest = self._waiting[-1].t_s if self._waiting else None
        while self._waiting:
            reading = self._waiting[0]
            covered = bool(self._statuses) and self._statuses[-1][0].t_s >= reading.t_s
            if not covered and newest - reading.t_s <= self.status_wait_s:
                break
            self._waiting.popleft()
            entry = self._status_before(reading.t_s)
            if entry is None:
                continue   # before the first pump status: nothing to put the pressure against
            published |= self._take(reading, *entry)
        if published:
            self._publish_state()

    def _take(self, reading: messages.PressureReading, status: messages.PumpStatus,
              flow_before_run: float, run_start_s: float) -> bool:
        """One reading into the estimator; True if it found snaps (published)."""
        if self._data_t is not None and reading.t_s <= self._data_t:
            self.rt.logger.warning(f"pressure at {reading.t_s:.6f} s skipped: not after "
                                   f"{self._data_t:.6f} s (a restamped or reordered stream)")
            return False
        self.volume_ml = pumped_volume_at(status, reading.t_s)
        flow = interval_flow_ml_min(self._data_t, reading.t_s, flow_before_run,
                                    running_flow_ml_min(status), run_start_s)
        try:
            events = self.estimator.push(reading.t_s, self.volume_ml, reading.pressure_kpa, flow)
        except ValueError as exc:   # time going backwards: a restamped or reordered stream
            self.rt.logger.warning(f"pressure at {reading.t_s:.6f} s skipped: {exc}")
            return False
        self._data_t = reading.t_s
        for event in events:
            self._publish_snap(event)
        problems = self.estimator.problems
        for problem in problems[self._problems_logged:]:
            self.rt.logger.warning(f"estimator: {problem.message}")
        self._problems_logged = len(problems)
        return bool(events)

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
            pumped_volume_ml=snap.volume_ml if math.isfinite(snap.volume_ml) else self.volume_ml,
            confidence=snap.confidence * attribution.probability))

    def _publish_state(self) -> None:
        estimator = self.estimator
        # the belief over states once: its most probable state is the one the tip is drawn for
        # (Estimator.state and predicted_pose, without projecting the belief twice)
        probabilities = estimator.belief.projected_state_probabilities()
        tip = self.actuator.tip_floats(int(np.argmax(probabilities)), estimator.pressure_kpa)
        self.state_publisher.publish(messages.actuator_state(
            self._data_t if self._data_t is not None else self.rt.now_s(), self.actuator.diagram, self.design_text,
            probabilities, estimator.pressure_kpa, self.volume_ml, tip, fault_reason=self.fault))


def main(args: list[str] | None = None) -> int:
    from ..runtime.ros import run_node
    return run_node(EstimatorNode, NODE_NAME, args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
