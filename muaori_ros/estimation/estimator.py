"""The state estimator: snap detector plus belief, fed one (time, volume, pressure) sample at a time.

It is what the `estimator` node runs live and what `muaori replay` runs over a log: detected
snaps are attributed by the belief; each sweep that ends tells the belief its extreme pressure
with, per group, the chance that the detector missed a snap of it there (`miss_probabilities`:
the group's expected step against the step's standard deviation the detector had around its
threshold, or 1 where the sweep went through its threshold unseen: a saturated span); a unit
the belief then holds snapped unseen is reported as an unobserved event with its interval,
kept out of calibration. The predicted tip is the forward model of the most probable state
at the measured (flow-compensated) pressure.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
from scipy.special import ndtr

from ..model.actuator import Actuator, Pose
from .belief import POP_VOLUME_REL_ERROR, Attribution, Belief
from .detector import DetectorConfig, ProblemSpan, Snap, SnapDetector, SweepSummary

# The detector's measured miss rate for steps far above its threshold (none missed of the
# estimator bench's snaps of z > 10, a few hundred): a step it cannot miss in theory is still
# missed this often in practice, so no sweep's silence is taken as certainty.
MISS_RATE_FLOOR = 2e-3
# A step that pops less than this fraction of the design's smallest popped volume is no
# snap (the library's volumes are estimates: a unit may pop a good deal less, not 4 times less).
MIN_POP_FRACTION = 0.25
# An unseen snap where the readings showed its threshold is reported as an event only when
# the belief holds it this surely: the precision the live stream must keep.
UNOBSERVED_EVENT_PROBABILITY = 0.98
# A group's threshold is looked for in the track this many of its sigmas either side.
TRACK_SIGMAS = 2.0


@dataclass(frozen=True)
class EstimatedSnap:
    snap: Snap
    attribution: Attribution
    state_after: int            # most probable actuator state after the event
    state_probability: float    # its probability (low when the evidence leaves it open)
    # Units in the event given the whole log (set when the log ends; None live); 0 where the
    # event was most probably a false alarm.
    units_in_hindsight: int | None = None
    observed: bool = True       # False: a snap the belief says happened where no reading showed it

    def as_dict(self, diagram) -> dict:
        """The replay/JSON form of an event."""
        s, a = self.snap, self.attribution
        return {"t_s": s.t_s, "pressure_kpa": s.pressure_before_kpa,
                "pressure_after_kpa": s.pressure_after_kpa,
                "sensor_pressure_kpa": s.sensor_pressure_kpa, "volume_ml": s.volume_ml,
                "direction": s.direction, "group_delta_mm": a.delta_mm, "units": a.units,
                "group_probability": a.probability, "confidence": s.confidence, "z": s.z,
                "popped_volume_ml": s.popped_volume_ml, "step_kpa": s.step_kpa,
                "state_after": diagram.label(self.state_after),
                "state_probability": self.state_probability, "fault": a.fault,
                "units_in_hindsight": self.units_in_hindsight, "earliest_t_s": s.earliest_t_s,
                "observed": self.observed, "pressure_observed": s.pressure_observed}


class Estimator:
    def __init__(self, actuator: Actuator, config: DetectorConfig | None = None,
                 initial_state: int | None = 0, measurement_kpa: float = 0.5):
        self.actuator = actuator
        self.belief = Belief.for_actuator(actuator, measurement_kpa=measurement_kpa)
        config = config or DetectorConfig()
        pops = [g.pop_volume_ml for g in self.belief.groups if g.pop_volume_ml > 0]
        if config.min_popped_ml == 0.0 and pops:
            config = replace(config, min_popped_ml=MIN_POP_FRACTION * min(pops))
        self.detector = SnapDetector(config)
        self.belief.reset(initial_state)
        self.events: list[EstimatedSnap] = []
        # What the belief was told, in order: calibration replays it with other thresholds.
        self.evidence: list[tuple] = []
        self.initial_state = initial_state
        self._recent = deque(maxlen=self.detector.config.window)
        self._recent_sum = 0.0
        self._summaries = 0
        self.pressure_kpa = 0.0     # latest compensated pressure, smoothed over a window

    @property
    def state(self) -> int:
        return self.belief.most_probable_state()

    @property
    def problems(self) -> list[ProblemSpan]:
        return self.detector.problems

    def predicted_pose(self) -> Pose:
        return self.actuator.pose(self.state, self.pressure_kpa)

    def push(self, t_s: float, volume_ml: float, pressure_kpa: float,
             flow_ml_min: float | None = None) -> list[EstimatedSnap]:
        snaps = self.detector.push(t_s, volume_ml, pressure_kpa, flow_ml_min)
        found = self._take(snaps)
        compensated = self.detector.compensated_kpa
        if compensated is not None:
            if len(self._recent) == self._recent.maxlen:
                self._recent_sum -= self._recent[0]
            self._recent.append(compensated)
            self._recent_sum += compensated
            self.pressure_kpa = self._recent_sum / len(self._recent)
        return found

    def finish(self) -> list[EstimatedSnap]:
        found = self._take(self.detector.finish())
        # One hindsight entry per event, for the latest events the belief still holds.
        hindsight = self.belief.units_in_hindsight()
        observed = [k for k, e in enumerate(self.events) if e.observed]
        first = len(observed) - len(hindsight)
        for k, (group, units, _) in zip(observed[first:], hindsight):
            event = self.events[k]
            if group is None:
                units = 0           # most probably a false alarm, given what followed
            elif group != event.attribution.group:
                units = event.attribution.units
            self.events[k] = replace(event, units_in_hindsight=units)
        return found

    def _take(self, snaps: list[Snap]) -> list[EstimatedSnap]:
        """Detected snaps and the sweeps that ended, in the order the detector met them."""
        found = [self._attribute(s) for s in snaps]
        while self._summaries < len(self.detector.finished):
            found += self._end_sweep(self.detector.finished[self._summaries])
            self._summaries += 1
        return found

    def _end_sweep(self, summary: SweepSummary) -> list[EstimatedSnap]:
        if summary.extreme_kpa is None or summary.direction == 0:
            return []
        direction = "+" if summary.direction > 0 else "-"
        miss = self.miss_probabilities(summary)
        before = self.belief.most_probable_counts()
        self.belief.observe_sweep_extreme(direction, summary.extreme_kpa, miss)
        self.evidence.append(("extreme", direction, summary.extreme_kpa, miss))
        after = self.belief.most_probable_counts()
        return self._unobserved(summary, before, after)

    def miss_probabilities(self, summary: SweepSummary) -> list[float]:
        """Per group, the chance that a snap of it on this sweep went unseen: 1 where its
        threshold lay in a span the readings did not show (saturated), else the chance that
        its step (the library's popped volume times the sweep's dp/dV near the threshold,
        log-normal by POP_VOLUME_REL_ERROR) stayed below the detector's bar given the step's
        standard deviation there, never below MISS_RATE_FLOOR."""
        direction = "+" if summary.direction > 0 else "-"
        track = np.array(summary.track, float).reshape(-1, 4)
        h = self.detector.threshold_z()
        state = self.belief.most_probable_state()
        miss = []
        for i, group in enumerate(self.belief.groups):
            mean, sd = self.belief.threshold(i, direction)
            blind = 0.0
            for low, high, _, _ in summary.blind:
                blind += float(ndtr((high - mean) / sd) - ndtr((low - mean) / sd))
            near = track[np.abs(track[:, 0] - mean) <= TRACK_SIGMAS * sd] if len(track) else track
            if len(near) == 0:
                near = track
            if len(near) == 0:
                seen = 1.0
            else:
                step_sd = float(np.median(near[:, 1]))
                slope = float(np.median(near[:, 2]))
                if not slope > 0:
                    compliance = float(self.actuator.cavity_volume_ml(state, mean + 0.5)
                                       - self.actuator.cavity_volume_ml(state, mean - 0.5))
                    slope = 1.0 / compliance if compliance > 0 else math.inf
                z = group.pop_volume_ml * slope / step_sd if step_sd > 0 else math.inf
                if not z > 0:
                    seen = 1.0
                elif not math.isfinite(z):
                    seen = 0.0
                else:
                    spread = math.sqrt(POP_VOLUME_REL_ERROR ** 2 + 1.0 / z ** 2)
                    seen = float(ndtr(math.log(h / z) / spread))
            seen = max(seen, MISS_RATE_FLOOR)
            blind = min(max(blind, 0.0), 1.0)
            miss.append(min(1.0, blind + (1.0 - blind) * seen))
        return miss

    def _unobserved(self, summary: SweepSummary, before, after) -> list[EstimatedSnap]:
        """Events for the units the belief now holds snapped unseen on this sweep: the
        interval is the blind span over the group's threshold (saturated, a gap, a pump
        problem), or the sweep's stretch where the pressure was within TRACK_SIGMAS of it.
        Where the readings did show the threshold, an event is reported only when the belief
        holds the group's snap at UNOBSERVED_EVENT_PROBABILITY at least: its step was one the
        noise or the ADC's counts could hide (a large miss probability). A unit the sweep went
        far past with a step the detector could not miss is not reported as snapped on the
        rates alone (MISS_RATE_FLOOR against FAILURE_PRIOR, about 2 : 1): the belief still
        moves by them, but no event says a snap happened that the readings did not show."""
        direction = "+" if summary.direction > 0 else "-"
        sign = summary.direction
        found = []
        probabilities = self.belief.projected_state_probabilities()
        state = int(np.argmax(probabilities))
        for i, group in enumerate(self.belief.groups):
            units = (after[i] - before[i]) * sign
            if units <= 0:
                continue
            mean, sd = self.belief.threshold(i, direction)
            spans = [(t0, t1) for low, high, t0, t1 in summary.blind
                     if low - TRACK_SIGMAS * sd <= mean <= high + TRACK_SIGMAS * sd]
            track = np.array(summary.track, float).reshape(-1, 4)
            near = track[np.abs(track[:, 0] - mean) <= TRACK_SIGMAS * sd] if len(track) else track
            if spans:
                t0, t1 = spans[0]
            elif self._snapped_probability(i, after[i], sign) < UNOBSERVED_EVENT_PROBABILITY:
                continue
            elif len(near):
                t0, t1 = float(near[0, 3]), float(near[-1, 3])
            elif len(track):
                t0, t1 = float(track[0, 3]), float(track[-1, 3])
            else:
                continue
            snap = Snap(index=-1, t_s=t1, volume_ml=math.nan, direction=direction,
                        pressure_before_kpa=mean, pressure_after_kpa=math.nan,
                        sensor_pressure_kpa=math.nan, step_kpa=math.nan, z=math.nan,
                        confidence=float(probabilities[state]), slope_kpa_per_ml=math.nan,
                        flow_ml_min=math.nan, earliest_t_s=t0, pressure_observed=False)
            attribution = Attribution(direction, i, group.delta_mm, int(units), 1.0,
                                      {group.delta_mm: 1.0}, 0.0)
            event = EstimatedSnap(snap, attribution, state, float(probabilities[state]),
                                  observed=False)
            self.events.append(event)
            found.append(event)
        return found

    def _snapped_probability(self, group: int, count: int, sign: int) -> float:
        """The belief's probability that group `group` has at least `count` units out (`sign`
        +1) or at most `count` (-1)."""
        counts = self.belief.counts[:, group]
        return float(self.belief.probability[(counts - count) * sign >= 0].sum())

    def _attribute(self, snap: Snap) -> EstimatedSnap:
        self.evidence.append(("snap", snap))
        spread = 0.0 if snap.pressure_observed else abs(snap.step_kpa)
        attribution = self.belief.observe_snap(snap.direction, snap.pressure_before_kpa,
                                               snap.popped_volume_ml, spread)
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
