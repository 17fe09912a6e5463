"""One specimen's run read back: its snaps as the estimator finds them, and every sample's
cavity pressure, cavity volume and branches.

The bag is replayed as `muaori replay` replays a log (`estimation.replay.replay`): the tube's
resistance R as the rig declares it (`--tube-resistance`, or the scene's estimator's) or else
estimated, and its lag tau, from the run's own pump starts, stops and reversals (the estimate
is kept beside a declared R, as a check), the
snaps detected and attributed to groups, each with its number of units in hindsight, and the
thresholds fitted per group (the calibration's fit). On top of that, per sample:

- the cavity pressure: the reading less the tube's drop, `p - R q`, with the pump's rate q
  lagged by tau (the snap detector's own model of the tube);
- the cavity's water volume: pumped since the fill began (a dry-mounted specimen holds
  nothing then) less what the syringe, tube and fittings took (`C1 p`, C1 = tau / R, where
  the lag was measured); for a prefilled specimen, the volume pumped since the start;
- how many units of each group are out (the events, counted in hindsight);
- whether it may be used for a curve: not while the cavity filled at 0 kPa, nor while the
  tube relaxes after a rate change or a snap (`settle_s`), nor in a sample that straddles a
  snap;
- which leg and cycle of the protocol it belongs to (from the run's protocol record).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..estimation.replay import detector_config, replay
from ..estimation.detector import DetectorConfig
from ..errors import MuaoriError
from ..io.pump_log import PumpLog, read_pump_bag
from ..model.actuator import Actuator

PROTOCOL_RECORD = "protocol.json"
# Samples kept out of curve fits after a rate change or a snap: this many tube time
# constants, and never fewer than SETTLE_SAMPLES samples.
SETTLE_TAUS = 5.0
SETTLE_SAMPLES = 4


@dataclass
class SpecimenLog:
    """A specimen's run, its samples as arrays (one entry per pressure reading)."""

    specimen: str
    bag: str
    events: list                      # the estimator's EstimatedSnap, counted in hindsight
    thresholds: dict                  # per group (Delta mm): {"plus", "minus"}: ThresholdEstimate
    config: DetectorConfig            # the tube's R and lag the samples were corrected with
    noise_kpa: float | None
    tube_estimate: object | None      # the replay's own TubeEstimate (None: no rate change)
    protocol: dict
    t_s: np.ndarray
    pumped_ml: np.ndarray
    sensor_kpa: np.ndarray
    cavity_kpa: np.ndarray
    cavity_ml: np.ndarray             # water in the cavity (absolute if filled by the pump)
    units_out: np.ndarray             # (samples, groups)
    direction: np.ndarray             # the pump's sign: +1 infusing, -1 withdrawing, 0 stopped
    usable: np.ndarray                # bool: may go into a curve fit
    leg: np.ndarray                   # index into protocol["legs"], -1 outside
    rest_measured: bool               # cavity_ml is absolute: the fill measured it
    node_compliance_ml_per_kpa: float
    notes: list[str] = field(default_factory=list)

    def cycle_of_samples(self) -> np.ndarray:
        """The protocol cycle of each sample (0: the fill or outside any leg)."""
        cycles = np.array([leg["cycle"] for leg in self.protocol["legs"]] + [0])
        return cycles[self.leg]


def read_specimen(actuator: Actuator, specimen: str, run_dir: Path,
                  tube_resistance_kpa_per_ml_min: float | None = None) -> SpecimenLog:
    """A specimen's folder (its bag and protocol record, as `muaori characterise` writes
    them), read and replayed; R as given (NaN: estimated whatever the record declares), else
    as the record declares it, else estimated."""
    bag = run_dir / "bag"
    record_path = run_dir / PROTOCOL_RECORD
    try:
        protocol = json.loads(record_path.read_text())
    except FileNotFoundError:
        raise MuaoriError(f"specimen {specimen}: no {PROTOCOL_RECORD} in {run_dir} (is it a "
                          "folder muaori characterise wrote?)") from None
    except (OSError, ValueError) as exc:
        raise MuaoriError(f"specimen {specimen}: {record_path} cannot be read ({exc})") from None
    log = read_pump_bag(bag)
    declared = tube_resistance_kpa_per_ml_min
    if declared is None:
        declared = (protocol.get("tube") or {}).get("resistance_kpa_per_ml_min")
    elif math.isnan(declared):
        declared = None
    if actuator.diagram.groups:
        result = replay(actuator, log, resistance_kpa_per_ml_min=declared)
        replayed = (result.estimator.events, result.thresholds, result.config,
                    result.estimator.detector.noise_kpa, result.tube)
    else:       # nothing snaps: the tube's estimate is all the replay has to give
        config, tube = detector_config(log, declared)
        replayed = ([], {}, config, None, tube)
    return specimen_log(actuator, specimen, str(bag), log, replayed, protocol)


def specimen_log(actuator: Actuator, specimen: str, bag: str, log: PumpLog, replayed: tuple,
                 protocol: dict) -> SpecimenLog:
    """The samples of a read log, with what the replay made of it (events, thresholds,
    detector settings, noise)."""
    events, thresholds, config, noise, tube = replayed
    t, pumped, sensor = log.t_s, log.volume_ml, log.pressure_kpa
    flow = log.flow_ml_min if log.flow_ml_min is not None else np.gradient(pumped, t) * 60.0
    resistance = config.tube_resistance_kpa_per_ml_min
    tau = config.tube_tau_s
    cavity_kpa = sensor - resistance * lagged(t, flow, tau)
    # the syringe, tube and fittings' compliance, where the tube's lag shows it: tau = R C1
    c1 = tau / (resistance * 60.0) if tau > 0 and resistance > 0 else 0.0
    filled = protocol.get("fill") == "pump" and math.isfinite(recorded(protocol, "rest_volume_ml"))
    start_volume = recorded(protocol, "fill_start_volume_ml")
    if not math.isfinite(start_volume):
        start_volume = float(pumped[0])
    cavity_ml = pumped - start_volume - c1 * sensor
    groups = actuator.diagram.groups
    units = _units_out(actuator, events, t)
    usable = _settled(t, flow, [e.snap.t_s for e in events], tau)
    fill_end = recorded(protocol, "fill_end_s")
    if protocol.get("fill") == "pump":
        # while the cavity filled at 0 kPa (and on a fill that failed: all of it)
        usable &= t >= fill_end if math.isfinite(fill_end) else np.zeros_like(usable)
    legs = protocol.get("legs", [])
    leg = np.full(len(t), -1, dtype=int)
    for index, entry in enumerate(legs):
        end = recorded(entry, "t_end_s")
        leg[(t >= entry["t_start_s"]) & (t < (end if math.isfinite(end) else math.inf))] = index
    notes = list(protocol.get("notes", []))
    if len(groups) and np.any(units.max(axis=0) < [sum(actuator.module_groups == i) for i in range(len(groups))]):
        notes.append("not every unit was seen to snap out")
    return SpecimenLog(specimen, bag, list(events), thresholds, config, noise, tube, protocol, t, pumped,
                       sensor, cavity_kpa, cavity_ml, units, np.sign(flow), usable, leg, filled, c1, notes)


def recorded(record: dict, key: str) -> float:
    """A number of the protocol's record (NaN where it has none: JSON writes null)."""
    value = record.get(key)
    return math.nan if value is None else float(value)


def lagged(t_s: np.ndarray, flow: np.ndarray, tau_s: float) -> np.ndarray:
    """The pump's rate as the tube passes it on: a first-order lag of time constant tau."""
    if tau_s <= 0 or len(t_s) < 2:
        return np.asarray(flow, float)
    out = np.empty(len(flow))
    out[0] = flow[0]
    decay = np.exp(-np.diff(t_s) / tau_s)
    for i in range(1, len(flow)):
        out[i] = flow[i] + (out[i - 1] - flow[i]) * decay[i - 1]
    return out


def _units_out(actuator: Actuator, events: list, t_s: np.ndarray) -> np.ndarray:
    """Per sample, the units of each group out, from the events counted in hindsight."""
    groups = actuator.diagram.groups
    sizes = np.array([np.sum(actuator.module_groups == i) for i in range(len(groups))], dtype=int)
    counts = np.zeros((len(t_s), len(groups)), dtype=int)
    for event in events:
        group = event.attribution.group
        units = event.units_in_hindsight if event.units_in_hindsight is not None else event.attribution.units
        if group is None or not units:
            continue
        sign = 1 if event.snap.direction == "+" else -1
        counts[t_s >= event.snap.t_s, group] += sign * units
    return np.clip(counts, 0, sizes)


def _settled(t_s: np.ndarray, flow: np.ndarray, snap_times: list[float], tau_s: float) -> np.ndarray:
    """Samples outside the tube's relaxation after each rate change and each snap."""
    if len(t_s) < 2:
        return np.zeros(len(t_s), dtype=bool)
    period = float(np.median(np.diff(t_s)))
    settle = max(SETTLE_TAUS * tau_s, SETTLE_SAMPLES * period)
    usable = np.ones(len(t_s), dtype=bool)
    changes = t_s[1:][np.abs(np.diff(flow)) > 1e-9]
    for t0 in list(changes) + list(snap_times):
        usable &= ~((t_s >= t0 - 2 * period) & (t_s <= t0 + settle))
    return usable
