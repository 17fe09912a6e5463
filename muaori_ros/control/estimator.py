"""The state estimator: snap detector plus belief, fed one (time, volume, pressure) sample at a time.

It is what the `estimator` node runs live and what `muaori replay` runs over a log: detected
snaps are attributed by the belief, sweeps that end without a snap feed the belief their
extreme pressure (with, per group, the chance that the detector missed one of its snaps: a
step the noise hides), and the predicted tip is the forward model of the most probable state at
the measured (flow-compensated) pressure.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import ndtr

from ..model.actuator import Actuator, Pose
from .belief import POP_VOLUME_REL_ERROR, Attribution, Belief
from .snap_detector import DetectorConfig, Snap, SnapDetector

# A group's dp/dV for its miss probability is measured within this much of its threshold.
MISS_BAND_KPA = 1.0
# A sweep this many threshold sigmas past a group with units still to snap is searched
# again over the group's threshold range, this many sigmas each side ...
EXPECTED_SIGMA = 3.0
# ... for steps past the detector's own k_sigma. The range's curve is of the degree the
# stretch asks for (step_scan.best_steps): a cubic over the whole range had taken a 12-module
# stack's 0.1 kPa inward snaps (31 Hz) to z 4-6.4 and placed them up to 1.9 s off, which had
# asked for a bar of 7; with the degree chosen the same four come out at z 6.3-11, placed
# within 0.1 s (a step this small may still be placed 0.6 s off: its likelihood is that flat).

# Points of a sweep's (volume, pressure) track kept (one per window: hours at 100 Hz).
MAX_TRACK = 100_000


@dataclass(frozen=True)
class EstimatedSnap:
    snap: Snap
    attribution: Attribution
    state_after: int            # most probable actuator state after the event
    state_probability: float    # its probability (low when the evidence leaves it open)
    # Units in the event given the whole log (set when the log ends; None live): a pair that
    # let go in one sample, read as one by its size alone, is two once no second snap of
    # the group follows where its threshold said one must; 0 where the event was most
    # probably a false alarm (its group's units all accounted for by the other events).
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
        # (volume, smoothed pressure) once a window along the current sweep: its dp/dV.
        self._track: list[tuple[float, float]] = []
        self._since_track = 0
        self._sweep_direction = 0
        self._searched = 0          # the detector's finished sweep last searched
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
            found += self._end_sweep()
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
                self._since_track += 1
                if self._since_track >= self._recent.maxlen and len(self._track) < MAX_TRACK:
                    self._since_track = 0
                    self._track.append((volume_ml, self.pressure_kpa))
        return found

    def finish(self) -> list[EstimatedSnap]:
        found = [self._attribute(s) for s in self.detector.finish()]
        found += self._end_sweep()
        # One hindsight entry per event, for the latest events the belief still holds.
        hindsight = self.belief.units_in_hindsight()
        first = len(self.events) - len(hindsight)
        for k, (group, units, _) in enumerate(hindsight):
            event = self.events[first + k]
            if group is None:
                units = 0           # most probably a false alarm, given what followed
            elif group != event.attribution.group:
                units = event.attribution.units
            self.events[first + k] = replace(event, units_in_hindsight=units)
        return self.events[len(self.events) - len(found):] if found else []

    def _end_sweep(self) -> list[EstimatedSnap]:
        found: list[EstimatedSnap] = []
        if self._sweep_direction != 0 and self._extreme is not None:
            direction = "+" if self._sweep_direction > 0 else "-"
            found = [self._attribute(s) for s in self._expected_snaps(direction)]
            miss = self._miss_probabilities(direction)
            self.belief.observe_sweep_extreme(direction, self._extreme, miss)
            self.evidence.append(("extreme", direction, self._extreme, miss))
        self._extreme = None
        self._track = []
        self._since_track = 0
        return found

    def _expected_snaps(self, direction: str) -> list[Snap]:
        """Snaps the sweep that just ended must hold and no event showed: for each group with
        units still to snap in the most probable counts, where the sweep went EXPECTED_SIGMA
        past its threshold, the detector looks through the sweep's pressures within
        EXPECTED_SIGMA of the threshold for that many steps, fitted over that whole range at
        once with the reported snaps held (the moving windows see a few seconds of it), at
        the detector's k_sigma. The units the search does not find are left to the belief's
        unseen snaps (observe_sweep_extreme's miss probability)."""
        detector = self.detector
        if detector.finished_sweeps == self._searched:
            return []
        self._searched = detector.finished_sweeps
        sign = 1 if direction == "+" else -1
        counts = self.belief.most_probable_counts()
        found: list[Snap] = []
        for i, group in enumerate(self.belief.groups):
            remaining = group.n_units - counts[i] if direction == "+" else counts[i]
            mean, sd = self.belief.threshold(i, direction)
            if remaining <= 0 or (self._extreme - mean) * sign < EXPECTED_SIGMA * sd:
                continue
            found += detector.search_finished_sweep(mean - EXPECTED_SIGMA * sd,
                                                    mean + EXPECTED_SIGMA * sd, remaining,
                                                    detector.config.k_sigma, sign)
        return sorted(found, key=lambda s: s.t_s)

    def _miss_probabilities(self, direction: str) -> list[float] | None:
        """Per group, the chance that the detector missed a snap of it on this sweep: its
        step, the library's popped volume times dp/dV around the group's threshold, against
        what the detector's widest windows tell from noise: the chance that its z falls
        short of k_sigma.
        About 0 for any stack of a few units; large for a unit of a long stack sampled
        slowly. dp/dV is the sweep's own, measured within MISS_BAND_KPA of the threshold
        between its snaps (the rig's stack and tubing, not the library's); where the sweep
        has too little there, the model's compliance in the most probable state. None before
        the noise is known."""
        sd = self.detector.step_sd_kpa()
        if sd is None or sd <= 0:
            return None
        k_sigma = self.detector.config.k_sigma
        track = np.array(self._track) if len(self._track) >= 3 else np.empty((0, 2))
        sign = 1 if direction == "+" else -1
        # A point of the track averages a window: a drop of 4 of its sigmas is a snap.
        drop = 4.0 * self.detector.noise_kpa / math.sqrt(self._recent.maxlen)
        state = self.belief.most_probable_state()
        miss = []
        for i, group in enumerate(self.belief.groups):
            threshold = self.belief.threshold(i, direction)[0]
            slope = _band_slope(track, threshold, MISS_BAND_KPA, sign, drop)
            if slope is None:
                compliance = float(self.actuator.cavity_volume_ml(state, threshold + 0.5)
                                   - self.actuator.cavity_volume_ml(state, threshold - 0.5))
                slope = 1.0 / compliance if compliance > 0 else math.inf
            z = group.pop_volume_ml * slope / sd
            if not z > 0 or not math.isfinite(z):
                miss.append(1.0 if not z > 0 else 0.0)
                continue
            # The step is known to a factor (the popped volume to POP_VOLUME_REL_ERROR, and a
            # snap changes the compliance too): log-normal about its estimate, plus the
            # fitted z's own spread of 1.
            spread = math.sqrt(POP_VOLUME_REL_ERROR ** 2 + 1.0 / z ** 2)
            miss.append(float(ndtr(math.log(k_sigma / z) / spread)))
        return miss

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


def _band_slope(track: np.ndarray, centre_kpa: float, half_width_kpa: float,
                direction: int, drop_kpa: float) -> float | None:
    """dp/dV of the (volume, pressure) track within half_width of centre: one slope through
    its runs, an intercept each, a run ending where the pressure moves against the sweep by
    more than drop_kpa (a snap: the curve on either side of it is not one line)."""
    if len(track) < 3:
        return None
    against = np.diff(track[:, 1]) * direction < -drop_kpa
    run = np.concatenate([[0], np.cumsum(against)])
    near = np.abs(track[:, 1] - centre_kpa) <= half_width_kpa
    sxx = sxy = 0.0
    for r in np.unique(run[near]):
        points = track[near & (run == r)]
        if len(points) < 3:
            continue
        dx = points[:, 0] - points[:, 0].mean()
        sxx += float(dx @ dx)
        sxy += float(dx @ (points[:, 1] - points[:, 1].mean()))
    if sxx <= 0:
        return None
    slope = sxy / sxx
    return slope if slope > 0 else None
