"""Offline replay of a pump log: pump rate, tube estimate, detector settings, estimator,
calibration.

What `muaori replay` and the calibration tests run. The pump's rate at each sample is the
log's own where it has one (a bag's pump status) or reconstructed from the volume column
(tubing.reconstructed_flow_ml_min: pumps round it, so per-sample differences are useless);
the detector compensates the tube's offset with it. The tube resistance is taken as given
or estimated from the log's rate changes (on a coarse ADC, from its reversals), leaving out
the changes inside spans where the pressure moved while the volume stood still (a frozen
counter's "stop" and "start" are no rate changes); the guard after each step covers three
tube time constants at the log's sample period.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np

from ..io.pump_log import PumpLog
from ..model.actuator import Actuator
from .calibration import ThresholdEstimate, calibrate
from .detector import DetectorConfig, StillVolume, STILL_MIN_KPA
from .estimator import Estimator, run_estimator
from .readings import estimate_lsb
from .tubing import (TAU_MIN_STEP_LSB, TubeEstimate, estimate_tube_resistance,
                     reconstructed_flow_ml_min, resistance_from_reversals)

log = logging.getLogger(__name__)

DEFAULT_FALSE_ALARMS_PER_HOUR = DetectorConfig().false_alarms_per_hour


@dataclass
class ReplayResult:
    log: PumpLog
    estimator: Estimator
    config: DetectorConfig
    tube: TubeEstimate | None
    thresholds: dict[int, dict[str, ThresholdEstimate]]
    flow_source: str = "volume"


def pump_flow(pump_log: PumpLog) -> tuple[np.ndarray, str]:
    """The pump's rate at each sample and where it came from ("pump status" or "volume")."""
    flow = pump_log.flow_ml_min
    if flow is not None:
        return flow, "pump status"
    return reconstructed_flow_ml_min(pump_log.t_s, pump_log.volume_ml), "volume"


def still_spans(t_s, volume_ml, pressure_kpa, lsb_kpa: float = 0.0) -> list[tuple[float, float]]:
    """(start, end) of the stretches where the pressure moved while the volume stood still
    (detector.StillVolume, as the detector finds them, before the tube is known)."""
    finder = StillVolume()
    tolerance = max(STILL_MIN_KPA, 2.0 * lsb_kpa)
    spans, previous = [], None
    for t, v, p in zip(np.asarray(t_s, float).tolist(), np.asarray(volume_ml, float).tolist(),
                       np.asarray(pressure_kpa, float).tolist()):
        change = finder.push(t, v, p, previous is None or v != previous, -math.inf, tolerance)
        previous = v
        if change is not None and change[1] is not None:
            spans.append(change)
    if finder.open_since is not None and len(t_s):
        spans.append((finder.open_since, float(t_s[-1])))
    return spans


def detector_config(pump_log: PumpLog, resistance_kpa_per_ml_min: float | None = None,
                    tube_tau_s: float | None = None, noise_kpa: float | None = None,
                    false_alarms_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR
                    ) -> tuple[DetectorConfig, TubeEstimate | None]:
    """Detector settings for a log; estimates R (and tau) from its rate changes when not given."""
    tube = None
    lsb = estimate_lsb(pump_log.pressure_kpa)
    if resistance_kpa_per_ml_min is None or tube_tau_s is None:
        flow, source = pump_flow(pump_log)
        excluded = still_spans(pump_log.t_s, pump_log.volume_ml, pump_log.pressure_kpa, lsb)
        tube = estimate_tube_resistance(pump_log.t_s, pump_log.volume_ml, pump_log.pressure_kpa,
                                        flow_ml_min_given=flow, lsb_kpa=lsb, excluded=excluded)
        tube = _coarse_adc_resistance(pump_log, flow, lsb, tube)
        if tube is not None:
            tube = replace(tube, flow_source=source)
    if tube_tau_s is None:
        tube_tau_s = tube.tau_s if tube else 0.0
    if resistance_kpa_per_ml_min is None:
        resistance_kpa_per_ml_min = tube.resistance_kpa_per_ml_min if tube else 0.0
        if tube is None:
            log.warning("log %s: no pump rate change to estimate the tube resistance from; "
                        "assuming 0 (snap pressures then include the flow offset R q)",
                        pump_log.origin)
    period = float(np.median(np.diff(pump_log.t_s))) if len(pump_log) > 1 else 1.0
    guard = max(3, math.ceil(3.0 * tube_tau_s / period)) if period > 0 else 3
    config = DetectorConfig(guard=guard, false_alarms_per_hour=false_alarms_per_hour,
                            tube_resistance_kpa_per_ml_min=resistance_kpa_per_ml_min,
                            tube_tau_s=tube_tau_s, noise_kpa=noise_kpa, lsb_kpa=lsb)
    return config, tube


def _coarse_adc_resistance(pump_log: PumpLog, flow, lsb: float,
                           tube: TubeEstimate | None) -> TubeEstimate | None:
    """On a coarse ADC, where the rate changes' steps span few counts, R from the reversals
    (tubing.resistance_from_reversals) if they give one; the lag stays the rate changes'."""
    if lsb <= 0:
        return tube
    if tube is not None:
        changes = np.abs(np.diff(flow))
        step = tube.resistance_kpa_per_ml_min * float(np.max(changes)) if len(changes) else 0.0
        if step >= TAU_MIN_STEP_LSB * lsb:
            return tube
    reversals = resistance_from_reversals(pump_log.t_s, pump_log.volume_ml, pump_log.pressure_kpa,
                                          flow, lsb)
    if reversals is None:
        return tube
    return replace(reversals, tau_s=tube.tau_s if tube is not None else 0.0)


def replay(actuator: Actuator, pump_log: PumpLog, resistance_kpa_per_ml_min: float | None = None,
           tube_tau_s: float | None = None, initial_state: int | None = 0,
           noise_kpa: float | None = None,
           false_alarms_per_hour: float = DEFAULT_FALSE_ALARMS_PER_HOUR) -> ReplayResult:
    """Run the estimator over a log and fit thresholds from what it saw."""
    config, tube = detector_config(pump_log, resistance_kpa_per_ml_min, tube_tau_s, noise_kpa,
                                   false_alarms_per_hour)
    flow, source = pump_flow(pump_log)
    estimator = run_estimator(actuator, pump_log.t_s, pump_log.volume_ml, pump_log.pressure_kpa,
                              config, initial_state, flow_ml_min=flow)
    fitted, _ = calibrate(actuator, [(estimator.evidence, initial_state)])
    return ReplayResult(pump_log, estimator, config, tube, fitted, source)


def replay_many(actuator: Actuator, pump_logs: list[PumpLog], **options):
    """Replay each log on its own (own tube estimate, own start state), then fit thresholds
    from all of them together: the calibration of several sweeps. Returns (results, fitted)."""
    results = [replay(actuator, pump_log, **options) for pump_log in pump_logs]
    initial = options.get("initial_state", 0)
    fitted, _ = calibrate(actuator, [(r.estimator.evidence, initial) for r in results])
    return results, fitted
