"""State estimation on rig-like logs: muaori's replay beside a change-point baseline.

Logs come from bench/sweep_generator.py, a generator independent of the project's simulator
(nonlinear cavity compliance that also changes at a snap, per-unit thresholds +-1.5 kPa
around the library, tube R q of 0.5-2 kPa at 10 mL/min with a 20-200 ms lag, Gaussian noise,
ADC quantisation, 20-100 Hz, the pump's volume column rounded to 0.001 mL). One matrix of
cases (the table of issue 12, plus defects), several seeds each.

- muaori: `control.replay.replay` on the CSV-shaped log (time, rounded volume, pressure), as
  `muaori replay` runs it: tube resistance and lag estimated from the log.
- ruptures: binary segmentation (`Binseg`, l2 cost) of the pressure with the *true* tube
  offset R q removed (an oracle advantage: it is told the tube) and its slow trend removed
  (minus a centred 2-s moving average), one sweep at a time; penalty `PENALTY sigma^2 log n`
  tuned once over the slow-cycle case; a breakpoint counts when its step opposes the sweep.
  Its events go through the same belief (library thresholds) for the final state.

Scored per log: precision and recall of unit snaps (a true snap matched by direction within
`MATCH_S`; an event of m units matches m snaps, m as the replay reports it given the whole
log, `units_in_hindsight`: an event it then holds a false alarm, 0 units, is not scored as
reported, and ruptures' events get the same hindsight from their belief), timing error
(reported minus true time), final state (units out per group all right), threshold error
(|reported cavity pressure - the cavity pressure at which the unit let go| over matched
snaps), seconds of computation, and for muaori the tube resistance error. Timing and
threshold error are also given over the true snaps both detectors found (`common_*`): a
detector that finds only the large steps is otherwise scored on its easiest snaps.

Untimed snaps: on a coarse ADC a snap under one count that crosses no count boundary leaves
no mark in time, only a dwell between two count crossings longer than the others
(control/staircase.py). muaori reports it as a snap somewhere in that dwell (seconds long),
which the belief needs for the final state. Such events are kept out of precision, recall
and timing (their time is not known to MATCH_S) and scored apart: `untimed` = how many of
them have a true snap of their direction inside their interval (not matched by a timed
event), of how many reported. The snaps they stand for still count as missed in recall.

What the logs allow: `oracle_hidden` counts the true snaps whose oracle z (step_scan.steps_at
told every true snap's time, on the curve its information criterion picks, the true tube
offset removed, the sweep's samples within ORACLE_KPA of the snap's pressure and ORACLE_S of
its time) is below K_SIGMA, the detector's bar: no detector tells those from noise at its
odds of a false event. `recall_visible` is the recall over the others.

Threshold error, and the coupled pair: a unit dragged along by its partner (coupled_pair,
built 0.5 kPa away) lets go at the partner's threshold; its own was never reached, and no
estimator can report it from that snap. So `threshold_err_*` scores each snap against the
pressure at which the unit let go (for every other unit: its own threshold), and
`own_threshold_err_max_kpa` keeps the old score against each unit's own threshold, which for
the coupled pair carries the 0.5 kPa that the log cannot show (0.54 kPa before this change). Calibration: `--write-library`'s thresholds fitted over all the
case's logs against the truth (mean of the units' thresholds), beside the shipped library.

Usage: python bench/estimator.py [--quick] [--cases a,b] [--seed-offset N] [--json-name NAME]
(`--seed-offset 50` draws logs from seeds 50.. instead of 0..: logs nothing was tuned on.)
Needs the bench extra: pip install 'muaori_ros[bench]' (ruptures).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from bench.common import print_table, write_results  # noqa: E402
from bench.sweep_generator import GeneratedLog, Leg, UnitTruth, generate  # noqa: E402
from muaori_ros.control.belief import Belief  # noqa: E402
from muaori_ros.control.replay import replay_many  # noqa: E402
from muaori_ros.control.snap_detector import DetectorConfig  # noqa: E402
from muaori_ros.control.step_scan import steps_at  # noqa: E402
from muaori_ros.io.pump_log import PumpLog, PumpLogRow  # noqa: E402
from muaori_ros.model.actuator import load_actuator  # noqa: E402

MATCH_S = 0.5
ORACLE_S = 30.0         # an oracle z's stretch: at most this long either side of the snap
ORACLE_KPA = 3.0        # ... and within this much of its pressure (where a cubic holds)
K_SIGMA = DetectorConfig().k_sigma   # the detector's bar
PENALTY = 6.0
BLOCK_S = 0.1
MAX_BLOCKS = 4000
MIN_STEP_KPA = 0.1
MIN_STEP_SIGMA = 5.0
THRESHOLD_OFFSET_KPA = 1.5


@dataclass(frozen=True)
class Case:
    name: str
    design: str
    seeds: int
    noise_kpa: float = 0.05
    adc_bits: int | None = 10
    rate_ml_min: float = 10.0
    rate_changes: bool = False
    coupled: bool = False          # units of one group let go together (a defect)
    required: bool = True          # covered by the "what must hold"
    note: str = ""


CASES = (
    Case("slow_cycle", "paper_2unit", 10, note="one slow cycle, 0.05 kPa noise"),
    Case("noise_0.3", "paper_2unit", 5, noise_kpa=0.3, note="0.3 kPa noise"),
    Case("rate_changes", "paper_2unit", 5, rate_changes=True, note="10 -> 3 -> 20 mL/min mid-leg"),
    Case("two_units", "paper_3unit", 5, note="two units per group (paper_3unit)"),
    Case("stack_12", "[2//1;3//2;4//3;2//4;3//5;4//6;2//1;3//2;4//3;2//4;3//5;4//6]", 5,
         noise_kpa=0.1, rate_ml_min=30.0, note="12 modules, 3 groups, 0.1-0.7 kPa steps"),
    Case("adc_8bit", "paper_2unit", 5, adc_bits=8, required=False, note="8-bit ADC (1 kPa per count)"),
    Case("adc_16bit", "paper_2unit", 5, adc_bits=16, note="16-bit ADC"),
    Case("coupled_pair", "paper_3unit", 5, coupled=True,
         note="defect: the two Delta 4 units let go together"),
)


def case_log(case: Case, actuator, seed: int) -> GeneratedLog:
    """One log of a case: units, tube, sample rate and sweep program drawn from the seed."""
    rng = np.random.default_rng(1000 + seed)
    library = actuator.library
    units = []
    groups = actuator.module_groups
    for k, module in enumerate(actuator.design.modules):
        delta = actuator.diagram.groups[groups[k]].delta_mm
        thresholds = actuator.diagram.groups[groups[k]]
        cavity = library.module_type(delta).cavity
        units.append(UnitTruth(
            delta, thresholds.p_plus.mean_kpa + rng.uniform(-THRESHOLD_OFFSET_KPA, THRESHOLD_OFFSET_KPA),
            thresholds.p_minus.mean_kpa + rng.uniform(-THRESHOLD_OFFSET_KPA, THRESHOLD_OFFSET_KPA),
            cavity.compliance_ml_per_kpa * rng.uniform(0.8, 1.2),
            cavity.pop_volume_ml * rng.uniform(0.85, 1.15), 60.0, 40.0))
    if case.coupled:
        # The first unit of the largest group drags its partner along.
        delta = max(u.delta_mm for u in units)
        pair = [k for k, u in enumerate(units) if u.delta_mm == delta][:2]
        a, b = pair
        units[b] = UnitTruth(units[b].delta_mm, units[a].plus_kpa + 0.5, units[a].minus_kpa - 0.5,
                             units[b].compliance_ml_per_kpa, units[b].pop_ml, 60.0, 40.0)
        units[a] = UnitTruth(**{**units[a].__dict__, "coupled_to": b})
    top = max(u.plus_kpa for u in units) + 4.0
    bottom = min(u.minus_kpa for u in units) - 4.0
    q = case.rate_ml_min
    if case.rate_changes:
        legs = [Leg(q, 0.4 * top), Leg(0.3 * q, 0.7 * top), Leg(2.0 * q, top),
                Leg(-q, 0.4 * bottom), Leg(-0.3 * q, 0.7 * bottom), Leg(-2.0 * q, bottom),
                Leg(q, 0.0)]
    else:
        legs = [Leg(q, top), Leg(-q, bottom), Leg(q, 0.0)]
    r_q = rng.uniform(0.5, 2.0)   # kPa at 10 mL/min
    return generate(units, legs, resistance_kpa_per_ml_min=r_q / 10.0,
                    tau_s=rng.uniform(0.02, 0.2), period_s=1.0 / rng.uniform(20.0, 100.0),
                    noise_kpa=case.noise_kpa, adc_bits=case.adc_bits, seed=seed)


def match(truth, found, untimed=()) -> dict:
    """truth: SnapTruth list; found: (t, direction, delta, units, pressure_kpa); untimed:
    (earliest t, t, direction) of snaps reported without a time (scored apart: see the
    module docstring)."""
    slots = [[f, f[3]] for f in found]      # remaining units each event can explain
    lags, threshold_errors, own_threshold_errors = [], [], []
    snap_matched = set()
    per_snap = {}                           # id(snap) -> (lag, threshold error)
    matched = 0
    for snap in truth:
        near = [s for s in slots if s[1] > 0 and s[0][1] == snap.direction
                and abs(s[0][0] - snap.t_s) <= MATCH_S]
        if not near:
            continue
        best = min(near, key=lambda s: abs(s[0][0] - snap.t_s))
        best[1] -= 1
        matched += 1
        snap_matched.add(id(snap))
        lags.append(best[0][0] - snap.t_s)
        threshold_errors.append(abs(best[0][4] - snap.let_go_kpa))
        per_snap[id(snap)] = (lags[-1], threshold_errors[-1])
        own_threshold_errors.append(abs(best[0][4] - snap.threshold_kpa))
    reported = sum(max(1, f[3]) for f in found)
    false = sum(s[1] for s in slots)
    untimed_tp = 0
    for earliest, latest, direction in untimed:
        left = [s for s in truth if id(s) not in snap_matched and s.direction == direction
                and earliest - MATCH_S <= s.t_s <= latest + MATCH_S]
        if left:
            snap_matched.add(id(left[0]))
            untimed_tp += 1
    return {"untimed_tp": untimed_tp, "untimed": len(untimed), "tp": matched, "fp": false, "fn": len(truth) - matched, "reported": reported,
            "matched": snap_matched, "per_snap": per_snap,
            "lags": lags, "threshold_errors": threshold_errors,
            "own_threshold_errors": own_threshold_errors}


def oracle_z(log: GeneratedLog) -> list[float]:
    """Per true snap, the z that a fit told every snap's time makes of it: the pressure less
    the true tube offset, its sweep's samples within ORACLE_KPA and ORACLE_S of it, every other true
    snap in that stretch held (step_scan.steps_at). Below k_sigma no detector can tell the
    step from noise at the detector's odds of a false event."""
    t, v = log.t_s, log.volume_ml
    flow = log.flow_ml_min
    compensated = log.pressure_kpa - log.resistance_kpa_per_ml_min * _lagged_flow(log)
    sigma = math.hypot(log.info.get("noise_kpa", 0.0), log.lsb_kpa / math.sqrt(12.0))
    positions = [int(np.searchsorted(t, s.t_s)) for s in log.snaps]
    span = int(ORACLE_S / log.period_s)
    out = []
    for snap, at in zip(log.snaps, positions):
        direction = 1 if snap.direction == "+" else -1
        lo, hi = at, at
        level = compensated[at - 1]

        def within(k):
            return np.sign(flow[k]) == direction and abs(compensated[k] - level) <= ORACLE_KPA

        while lo > 0 and at - lo < span and within(lo - 1):
            lo -= 1
        while hi < len(t) and hi - at < span and within(hi):
            hi += 1
        held = sorted({p - lo for p in positions if lo < p < hi and p != at})
        fit = steps_at(v[lo:hi], compensated[lo:hi], flow[lo:hi], period_s=log.period_s,
                       tau_s=log.tau_s, sigma=sigma, direction=direction, prior_sd=0.0,
                       positions=[at - lo] + held)[0]
        out.append(fit.signed_z if fit is not None else math.nan)
    return out


def _lagged_flow(log: GeneratedLog) -> np.ndarray:
    """The true pump flow through the true tube lag: what the sensor's offset follows."""
    filtered = np.empty_like(log.flow_ml_min)
    acc = 0.0
    dts = np.diff(log.t_s, prepend=log.t_s[0])
    for i, (dt, q) in enumerate(zip(dts.tolist(), log.flow_ml_min.tolist())):
        acc += -math.expm1(-dt / log.tau_s) * (q - acc)
        filtered[i] = acc
    return filtered


def to_pump_log(log: GeneratedLog) -> PumpLog:
    rows = [PumpLogRow(*r) for r in zip(log.t_s.tolist(), log.volume_ml.tolist(),
                                        log.pressure_kpa.tolist())]
    return PumpLog(rows, origin="generated")


def run_ours(actuator, log: GeneratedLog):
    pump_log = to_pump_log(log)
    start = time.perf_counter()
    (result,), fitted = replay_many(actuator, [pump_log])
    wall = time.perf_counter() - start
    est = result.estimator
    found = [(e.snap.t_s, e.snap.direction, e.attribution.delta_mm, _units(e),
              e.snap.pressure_before_kpa) for e in est.events
             if e.snap.earliest_t_s is None and _units(e) > 0]
    untimed = [(e.snap.earliest_t_s, e.snap.t_s, e.snap.direction) for e in est.events
               if e.snap.earliest_t_s is not None]
    counts = est.belief.most_probable_counts()
    final = {g.delta_mm: c for g, c in zip(est.belief.groups, counts)}
    r = result.config.tube_resistance_kpa_per_ml_min
    return found, untimed, final, wall, r, result


def _units(event) -> int:
    """An event's units as the replay reports them given the whole log: 0 for an event it
    then holds a false alarm (not scored as reported), at least 1 otherwise."""
    if event.units_in_hindsight is not None:
        return event.units_in_hindsight
    return max(1, event.attribution.units)


def _moving_average(x: np.ndarray, width: int) -> np.ndarray:
    padded = np.pad(x, width // 2, mode="edge")
    kernel = np.ones(width) / width
    return np.convolve(padded, kernel, mode="valid")[:len(x)]


def run_ruptures(actuator, log: GeneratedLog):
    import ruptures as rpt

    start = time.perf_counter()
    t, v, p = log.t_s, log.volume_ml, log.pressure_kpa
    # The oracle tube: the true pump flow through the true lag.
    flow = log.flow_ml_min
    compensated = p - log.resistance_kpa_per_ml_min * _lagged_flow(log)
    direction = np.sign(flow)
    found = []
    sigma_all = []
    k = 0
    segments = []
    while k < len(t):
        j = k
        while j < len(t) and direction[j] == direction[k]:
            j += 1
        if direction[k] != 0 and j - k > 40:
            segments.append((k, j))
        k = j
    for a, b in segments:
        # Blocks of BLOCK_S (coarser on long logs): Binseg on the raw stream would take minutes.
        block = max(1, int(round(max(BLOCK_S, (b - a) * log.period_s / MAX_BLOCKS) / log.period_s)))
        n_blocks = (b - a) // block
        if n_blocks < 20:
            continue
        cut = slice(a, a + n_blocks * block)
        y = compensated[cut].reshape(n_blocks, block).mean(axis=1)
        x = v[cut].reshape(n_blocks, block).mean(axis=1)
        tb = t[cut].reshape(n_blocks, block)[:, 0]
        sigma = max(float(np.std(np.diff(y, 2))) / math.sqrt(6.0), 1e-6,
                    log.lsb_kpa / math.sqrt(12 * block))
        n = 4
        # Piecewise-linear regression of pressure on volume: a snap is a break in the line.
        signal = np.column_stack([y, x - x.mean(), np.ones_like(x)])
        breakpoints = rpt.Binseg(model="linear", min_size=n, jump=1).fit(signal).predict(
            pen=PENALTY * sigma ** 2 * math.log(len(y)))
        sign = direction[a]
        bounds = [0] + breakpoints
        for left, bp, right in zip(bounds[:-2], bounds[1:-1], bounds[2:]):
            before = np.polyfit(x[left:bp], y[left:bp], 1)
            after = np.polyfit(x[bp:right], y[bp:right], 1)
            at = 0.5 * (x[bp - 1] + x[bp])
            step = np.polyval(after, at) - np.polyval(before, at)
            if np.sign(step) == -sign and abs(step) >= max(MIN_STEP_KPA, MIN_STEP_SIGMA * sigma):
                found.append([float(tb[bp]), "+" if sign > 0 else "-", None, 1,
                              float(np.polyval(before, x[bp - 1]))])
    belief = Belief.for_actuator(actuator)
    for event in found:
        attribution = belief.observe_snap(event[1], event[4])
        event[2] = attribution.delta_mm
    # The same hindsight as muaori's: an event the belief then holds a false alarm is dropped.
    hindsight = belief.units_in_hindsight()
    for event, (group, _, _) in zip(found[len(found) - len(hindsight):], hindsight):
        if group is None:
            event[3] = 0
    found = [f for f in found if f[3] > 0]
    counts = belief.most_probable_counts()
    final = {g.delta_mm: c for g, c in zip(belief.groups, counts)}
    return [tuple(f) for f in found], final, time.perf_counter() - start


@dataclass
class Tally:
    tp: int = 0
    fp: int = 0
    fn: int = 0
    reported: int = 0
    lags: list = field(default_factory=list)
    threshold_errors: list = field(default_factory=list)
    own_threshold_errors: list = field(default_factory=list)
    final_right: int = 0
    logs: int = 0
    logs_perfect: int = 0
    wall: float = 0.0
    untimed_tp: int = 0
    untimed: int = 0
    r_errors: list = field(default_factory=list)
    hidden: int = 0            # true snaps of oracle z below K_SIGMA
    visible: int = 0
    visible_found: int = 0
    common_lags: list = field(default_factory=list)      # over the snaps both detectors found
    common_threshold_errors: list = field(default_factory=list)

    def add_common(self, scored: dict, other: dict) -> None:
        """Timing and threshold error over the true snaps that `other` matched too."""
        for key in scored["per_snap"].keys() & other["per_snap"].keys():
            lag, error = scored["per_snap"][key]
            self.common_lags.append(lag)
            self.common_threshold_errors.append(error)

    def add_oracle(self, truth, scored: dict, z: list[float]) -> None:
        for snap, snap_z in zip(truth, z):
            if not snap_z >= K_SIGMA:
                self.hidden += 1
            else:
                self.visible += 1
                self.visible_found += id(snap) in scored["matched"]

    def add(self, scored: dict, final_right: bool, wall: float) -> None:
        self.tp += scored["tp"]
        self.untimed_tp += scored.get("untimed_tp", 0)
        self.untimed += scored.get("untimed", 0)
        self.fp += scored["fp"]
        self.fn += scored["fn"]
        self.reported += scored["reported"]
        self.lags += scored["lags"]
        self.threshold_errors += scored["threshold_errors"]
        self.own_threshold_errors += scored["own_threshold_errors"]
        self.final_right += final_right
        self.logs += 1
        self.logs_perfect += scored["fp"] == 0 and scored["fn"] == 0 and final_right
        self.wall += wall

    def row(self) -> dict:
        precision = self.tp / (self.tp + self.fp) if self.tp + self.fp else math.nan
        recall = self.tp / (self.tp + self.fn) if self.tp + self.fn else math.nan
        lags = np.abs(self.lags) if self.lags else np.array([math.nan])
        errors = np.array(self.threshold_errors) if self.threshold_errors else np.array([math.nan])
        own = np.array(self.own_threshold_errors) if self.own_threshold_errors else np.array([math.nan])
        return {"precision": precision, "recall": recall,
                "timing_mean_abs_ms": float(np.mean(lags) * 1e3),
                "timing_max_abs_ms": float(np.max(lags) * 1e3),
                "final_right": self.final_right, "logs": self.logs,
                "final": f"{self.final_right} of {self.logs}",
                "untimed_matched": self.untimed_tp, "untimed_reported": self.untimed,
                "untimed": f"{self.untimed_tp} of {self.untimed}" if self.untimed else "-",
                "logs_perfect": self.logs_perfect,
                "threshold_err_mean_kpa": float(np.mean(errors)),
                "threshold_err_max_kpa": float(np.max(errors)),
                "own_threshold_err_max_kpa": float(np.max(own)),
                "seconds": self.wall,
                "oracle_hidden": self.hidden,
                "recall_visible": self.visible_found / self.visible if self.visible else math.nan,
                "r_err_max_pct": float(np.max(self.r_errors)) if self.r_errors else math.nan,
                **self._common()}

    def _common(self) -> dict:
        if not self.common_lags:
            return {}
        lags, errors = np.abs(self.common_lags), np.array(self.common_threshold_errors)
        return {"common_snaps": len(lags), "common_timing_mean_abs_ms": float(np.mean(lags) * 1e3),
                "common_timing_max_abs_ms": float(np.max(lags) * 1e3),
                "common_threshold_err_mean_kpa": float(np.mean(errors)),
                "common_threshold_err_max_kpa": float(np.max(errors))}


def calibration_errors(actuator, logs, results_fitted) -> dict:
    """Mean |threshold - truth| per group side: shipped library and calibrated fit."""
    truth: dict[tuple[int, str], list[float]] = {}
    for log in logs:
        for unit in log.units:
            truth.setdefault((unit.delta_mm, "plus"), []).append(unit.plus_kpa)
            truth.setdefault((unit.delta_mm, "minus"), []).append(unit.minus_kpa)
    shipped_err, fitted_err, written = [], [], 0
    for group in actuator.diagram.groups:
        for side, threshold in (("plus", group.p_plus), ("minus", group.p_minus)):
            target = float(np.mean(truth[(group.delta_mm, side)]))
            shipped_err.append(abs(threshold.mean_kpa - target))
            estimate = results_fitted[group.delta_mm][side]
            writes = getattr(estimate, "writable", estimate.n >= 2)
            value = estimate.mean_kpa if writes and estimate.mean_kpa is not None else threshold.mean_kpa
            written += bool(writes and estimate.mean_kpa is not None)
            fitted_err.append(abs(value - target))
    return {"library_err_kpa": float(np.mean(shipped_err)), "calibrated_err_kpa": float(np.mean(fitted_err)),
            "calibrated_max_err_kpa": float(np.max(fitted_err)), "sides_written": written,
            "sides": len(fitted_err)}


def final_right(final: dict, log: GeneratedLog) -> bool:
    return all(final.get(d, 0) == n for d, n in log.final_out.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two seeds per case")
    parser.add_argument("--cases", help="comma-separated case names (default: all)")
    parser.add_argument("--json-name", default="estimator", help="bench/results/NAME.json")
    parser.add_argument("--no-baseline", action="store_true", help="skip ruptures")
    parser.add_argument("--seed-offset", type=int, default=0,
                        help="first seed of each case (default 0; e.g. 50 for logs the "
                             "estimator was never tuned on)")
    args = parser.parse_args()
    chosen = [c for c in CASES if not args.cases or c.name in args.cases.split(",")]
    rows, per_log = [], []
    for case in chosen:
        actuator = load_actuator(case.design)
        count = 2 if args.quick else case.seeds
        seeds = range(args.seed_offset, args.seed_offset + count)
        ours, base = Tally(), Tally()
        logs, pump_logs = [], []
        for seed in seeds:
            log = case_log(case, actuator, seed)
            logs.append(log)
            found, untimed, final, wall, r, _ = run_ours(actuator, log)
            scored = match(log.snaps, found, untimed)
            ours.add(scored, final_right(final, log), wall)
            z = oracle_z(log)
            ours.add_oracle(log.snaps, scored, z)
            ours.r_errors.append(100.0 * abs(r - log.resistance_kpa_per_ml_min) / log.resistance_kpa_per_ml_min)
            entry = {"case": case.name, "seed": seed, "snaps": len(log.snaps),
                     "period_s": log.period_s, "tube_r": log.resistance_kpa_per_ml_min,
                     "tube_tau_s": log.tau_s, "muaori_r": r, "muaori_tp": scored["tp"],
                     "muaori_fp": scored["fp"], "muaori_fn": scored["fn"],
                     "muaori_final_right": final_right(final, log),
                     "oracle_z": [round(x, 2) for x in z]}
            if not args.no_baseline:
                bfound, bfinal, bwall = run_ruptures(actuator, log)
                bscored = match(log.snaps, bfound)
                base.add(bscored, final_right(bfinal, log), bwall)
                base.add_oracle(log.snaps, bscored, z)
                ours.add_common(scored, bscored)
                base.add_common(bscored, scored)
                entry.update({"ruptures_tp": bscored["tp"], "ruptures_fp": bscored["fp"],
                              "ruptures_fn": bscored["fn"],
                              "ruptures_final_right": final_right(bfinal, log)})
            per_log.append(entry)
            pump_logs.append(to_pump_log(log))
        _, fitted = replay_many(actuator, pump_logs)
        calibration = calibration_errors(actuator, logs, fitted)
        for name, tally in (("muaori", ours), ("ruptures", base)):
            if name == "ruptures" and args.no_baseline:
                continue
            row = {"case": case.name, "detector": name, "required": case.required, **tally.row()}
            if name == "muaori":
                row.update(calibration)
            rows.append(row)
        print(f"{case.name}: muaori P {ours.row()['precision']:.2f} R {ours.row()['recall']:.2f} "
              f"final {ours.final_right}/{ours.logs}; calibration {calibration['calibrated_err_kpa']:.2f} "
              f"vs library {calibration['library_err_kpa']:.2f} kPa", file=sys.stderr)
    print_table(rows, [("case", ""), ("detector", ""), ("precision", ".2f"), ("recall", ".2f"),
                       ("final", ""), ("untimed", ""), ("logs_perfect", "d"), ("timing_mean_abs_ms", ".0f"),
                       ("timing_max_abs_ms", ".0f"), ("threshold_err_mean_kpa", ".2f"),
                       ("threshold_err_max_kpa", ".2f"), ("own_threshold_err_max_kpa", ".2f"),
                       ("oracle_hidden", "d"), ("recall_visible", ".2f"), ("seconds", ".1f")])
    if not args.no_baseline:
        print("\nover the true snaps both detectors found")
        print_table(rows, [("case", ""), ("detector", ""), ("common_snaps", "d"),
                           ("common_timing_mean_abs_ms", ".0f"), ("common_timing_max_abs_ms", ".0f"),
                           ("common_threshold_err_mean_kpa", ".3f"),
                           ("common_threshold_err_max_kpa", ".3f")])
    print()
    print_table([r for r in rows if r["detector"] == "muaori"],
                [("case", ""), ("r_err_max_pct", ".0f"), ("library_err_kpa", ".2f"),
                 ("calibrated_err_kpa", ".2f"), ("calibrated_max_err_kpa", ".2f"),
                 ("sides_written", "d"), ("sides", "d")])
    path = write_results(args.json_name, rows, {"per_log": per_log, "match_s": MATCH_S,
                                                "penalty": PENALTY,
                                                "seed_offset": args.seed_offset,
                                                "cases": [c.__dict__ for c in chosen]})
    print(f"results: {path}")


if __name__ == "__main__":
    main()
