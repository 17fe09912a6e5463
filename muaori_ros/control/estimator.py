"""The state estimator: snap detector plus belief, fed one (time, volume, pressure) sample at a time.

It is what the `estimator` node runs live and what `muaori replay` runs over a log: detected
snaps are attributed by the belief, sweeps that end without a snap feed the belief their
extreme pressure, and the predicted tip is the forward model of the most probable state at
the measured (flow-compensated) pressure.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace

import numpy as np

from ..model.actuator import Actuator, Pose
from .belief import Attribution, Belief
from .snap_detector import DetectorConfig, Snap, SnapDetector


@dataclass(frozen=True)
class EstimatedSnap:
    snap: Snap
    attribution: Attribution
    state_after: int            # most probable actuator state after the event
    state_probability: float    # its probability (low when the evidence leaves it open)
    # Units in the event given the whole log (set when the log ends; None live): a pair that
    # let go in one sample, read as one by its size alone, is two once no second snap of
    # the group follows where its threshold said one must.
    units_in_hindsight: int | None = None

    def as_dict(self, diagram) -> dict:
        """The replay/JSON form of an event."""
        s, a = self.snap, self.attribution
        return {"t_s": s.t_s, "pressure_kpa": s.pressure_before_kpa,
                "pressure_after_kpa": s.pressure_after_kpa,
                "sensor_pressure_kpa": s.sensor_pressure_kpa, "volume_ml": s.volume_ml,
                "direction": s.direction, "group_delta_mm": a.delta_mm, "units": a.units,
                "group_probability": a.probability, "confidence": s.confidence,
                "popped_volume_ml": s.popped_volume_ml, "step_kpa": s.step_kpa,
                "state_after": diagram.label(self.state_after),
                "state_probability": self.state_probability, "fault": a.fault,
                "units_in_hindsight": self.units_in_hindsight, "earliest_t_s": s.earliest_t_s}


class Estimator:
    def __init__(self, actuator: Actuator, config: DetectorConfig | None = None,
                 initial_state: int | None = 0, measurement_kpa: float = 0.5):
        self.actuator = actuator
        self.detector = SnapDetector(config)
        self.belief = Belief.for_actuator(actuator, measurement_kpa=measurement_kpa)
        self.belief.reset(initial_state)
        self.events: list[EstimatedSnap] = []
        # What the belief was told, in order: calibration replays it with other thresholds.
        self.evidence: list[tuple] = []
        self.initial_state = initial_state
        self._recent = deque(maxlen=self.detector.config.window)
        self._recent_sum = 0.0
        self._extreme: float | None = None
        self._sweep_direction = 0
        self.pressure_kpa = 0.0     # latest compensated pressure, smoothed over a window

    @property
    def state(self) -> int:
        return self.belief.most_probable_state()

    def predicted_pose(self) -> Pose:
        return self.actuator.pose(self.state, self.pressure_kpa)

    def push(self, t_s: float, volume_ml: float, pressure_kpa: float,
             flow_ml_min: float | None = None) -> list[EstimatedSnap]:
        snaps = self.detector.push(t_s, volume_ml, pressure_kpa, flow_ml_min)
        found = [self._attribute(s) for s in snaps]
        direction = self.detector.direction
        if direction != self._sweep_direction:
            self._end_sweep()
            self._sweep_direction = direction
        compensated = self.detector.compensated_kpa
        if compensated is not None:
            if len(self._recent) == self._recent.maxlen:
                self._recent_sum -= self._recent[0]
            self._recent.append(compensated)
            self._recent_sum += compensated
            self.pressure_kpa = self._recent_sum / len(self._recent)
            if direction != 0 and len(self._recent) == self._recent.maxlen:
                if self._extreme is None or (self.pressure_kpa - self._extreme) * direction > 0:
                    self._extreme = self.pressure_kpa
        return found

    def finish(self) -> list[EstimatedSnap]:
        found = [self._attribute(s) for s in self.detector.finish()]
        self._end_sweep()
        # One hindsight entry per event, for the latest events the belief still holds.
        hindsight = self.belief.units_in_hindsight()
        first = len(self.events) - len(hindsight)
        for k, (group, units, _) in enumerate(hindsight):
            event = self.events[first + k]
            self.events[first + k] = replace(
                event,
                units_in_hindsight=units if group == event.attribution.group else event.attribution.units)
        return self.events[len(self.events) - len(found):] if found else []

    def _end_sweep(self) -> None:
        if self._sweep_direction != 0 and self._extreme is not None:
            direction = "+" if self._sweep_direction > 0 else "-"
            self.belief.observe_sweep_extreme(direction, self._extreme)
            self.evidence.append(("extreme", direction, self._extreme))
        self._extreme = None

    def _attribute(self, snap: Snap) -> EstimatedSnap:
        self.evidence.append(("snap", snap))
        attribution = self.belief.observe_snap(snap.direction, snap.pressure_before_kpa,
                                               snap.popped_volume_ml)
        probabilities = self.belief.projected_state_probabilities()
        state = int(np.argmax(probabilities))
        event = EstimatedSnap(snap, attribution, state, float(probabilities[state]))
        self.events.append(event)
        return event


def run_estimator(actuator: Actuator, t_s, volume_ml, pressure_kpa,
                  config: DetectorConfig | None = None, initial_state: int | None = 0,
                  measurement_kpa: float = 0.5, flow_ml_min=None) -> Estimator:
    """Run an estimator over whole arrays (pump rate per sample optional); returns it."""
    estimator = Estimator(actuator, config, initial_state, measurement_kpa)
    flows = [None] * len(t_s) if flow_ml_min is None else np.asarray(flow_ml_min, float).tolist()
    for t, v, p, q in zip(np.asarray(t_s, float).tolist(), np.asarray(volume_ml, float).tolist(),
                          np.asarray(pressure_kpa, float).tolist(), flows):
        estimator.push(t, v, p, q)
    estimator.finish()
    return estimator
