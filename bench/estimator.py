"""State estimation on rig-like logs from two unlike generators: the live stream and hindsight,
beside change-point baselines.

Logs: every case of bench/estimator_cases.py (the situations of issue 23's table and of its
point 1: coarse and fine ADCs, 20 Hz to 1 kHz, rate changes, pump starts, stops and
reversals, one and two units a group, a 12-module stack, a clipped sensor, a gap with a snap
in it, a pump counter frozen while the flow goes on, small inward snaps in heavy noise),
each drawn from both generators: bench/sweep_generator.py ("sweep": a tanh cavity behind a
first-order tube, white noise) and bench/rig_generator.py ("rig": another compliance law,
a ringing tube with inertance, a stepper pump, a low-pass-filtered sensor with a drifting
offset). Seeds from `--seed-offset` (0: the seeds the estimator was developed on; 100: the
held-out ones, see estimator_cases.HELD_OUT_SEEDS).

Detectors, each on the CSV-shaped log (time, rounded volume, pressure) as `muaori replay`
reads it:
- muaori: the estimator as `muaori replay` runs it (tube resistance and lag estimated from
  the log). `--package DIR` runs another checkout's estimator (e.g. main's, exported with
  `git archive`) through the same scoring: the "before" figures.
- ruptures: binary segmentation of block means (piecewise-linear cost in volume), one sweep
  at a time, with the *true* tube offset removed (an oracle advantage); its events go through
  the library's belief for the final state.
- bocpd: Bayesian online change-point detection (Adams and MacKay 2007; bench/bocpd.py, a
  short implementation: no maintained package on PyPI does it for a regression model) on the
  same block means, a Bayesian line in volume per run, the true tube offset removed.

Scored per case and generator:
- live: the events as the estimator emitted them, with the units it gave them then (what the
  closed loop acts on); hindsight: each event with its units given the whole log
  (`units_in_hindsight`, 0: dropped). Precision and recall of unit snaps (a true snap
  matched by direction within MATCH_S; an event with an interval, `earliest_t_s`, matches a
  true snap inside it), false events with confidence >= 0.9, the final state (units out per
  group) and, for the live stream, its probability when wrong;
- the log problems named over a fault's span (clip: the flat top; gap; frozen: the counter);
- internal errors (any exception the replay raised), timing and threshold error of the
  matched timed events, R's error, rows per CPU second;
- calibration (`--write-library`'s fit over each case's logs together): its error against
  the truth (the mean of the units' own thresholds) beside the shipped library's, and whether
  the truth lies within 2 written standard errors.

Usage: python bench/estimator.py [--quick] [--cases a,b] [--generators sweep,rig]
       [--seed-offset N] [--no-baseline] [--package DIR] [--json-name NAME] [--jobs N]
Needs the bench extra: pip install 'muaori_ros[bench]' (ruptures).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent


def _package_root() -> Path:
    """The checkout whose muaori_ros is scored (--package), before anything imports it."""
    if "--package" in sys.argv:
        return Path(sys.argv[sys.argv.index("--package") + 1]).resolve()
    return ROOT


sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(_package_root()))

import numpy as np  # noqa: E402

from bench.common import print_table, write_results  # noqa: E402
from bench.estimator_cases import CASES, GENERATORS, case_log  # noqa: E402
from bench.sweep_generator import GeneratedLog  # noqa: E402
from muaori_ros.io.pump_log import PumpLog, PumpLogRow  # noqa: E402
from muaori_ros.model.actuator import load_actuator  # noqa: E402

try:                                   # this tree
    from muaori_ros.estimation.belief import Belief  # noqa: E402
    from muaori_ros.estimation.calibration import calibrate  # noqa: E402
    from muaori_ros.estimation.replay import replay_many  # noqa: E402
except ImportError:                    # a checkout from before the estimation package
    from muaori_ros.control.belief import Belief  # noqa: E402
    from muaori_ros.control.calibration import calibrate  # noqa: E402
    from muaori_ros.control.replay import replay_many  # noqa: E402

MATCH_S = 0.5
SURE = 0.9            # a false event at or above this confidence is one the loop would trust
PENALTY = 6.0         # ruptures' penalty, in sigma^2 log n
BLOCK_S = 0.1
MAX_BLOCKS = 4000
MIN_STEP_KPA = 0.1
MIN_STEP_SIGMA = 5.0
RAIL_RUN = 20         # readings in a row at the rail that make a saturated span of the truth


def to_pump_log(log: GeneratedLog) -> PumpLog:
    rows = [PumpLogRow(*r) for r in zip(log.t_s.tolist(), log.volume_ml.tolist(),
                                        log.pressure_kpa.tolist())]
    pump_log = PumpLog(rows, origin="generated")
    pump_log.report_gaps()
    return pump_log


@dataclass
class Found:
    """One reported event, as scored."""

    t_s: float
    direction: str
    units: int
    pressure_kpa: float
    confidence: float
    earliest_t_s: float | None = None


@dataclass
class Outcome:
    live: list[Found]
    hindsight: list[Found]
    final_counts: dict            # delta -> units out (most probable)
    final_probability: float      # of the most probable state
    problems: list[tuple[str, float, float]] = field(default_factory=list)
    resistance: float = math.nan
    cpu_s: float = 0.0
    error: str | None = None
    result: object = None


def run_ours(actuator, log: GeneratedLog) -> Outcome:
    pump_log = to_pump_log(log)
    start = time.process_time()
    try:
        (result,), _ = replay_many(actuator, [pump_log])
    except Exception as exc:          # an internal error: scored, not raised
        return Outcome([], [], {}, math.nan, error=f"{type(exc).__name__}: {exc}"
                       f" [{traceback.extract_tb(exc.__traceback__)[-1].name}]",
                       cpu_s=time.process_time() - start)
    cpu = time.process_time() - start
    est = result.estimator
    live, hindsight = [], []
    for e in est.events:
        s = e.snap
        conf = float(s.confidence)
        live.append(Found(s.t_s, s.direction, max(1, e.attribution.units), s.pressure_before_kpa,
                          conf, s.earliest_t_s))
        units = e.units_in_hindsight if e.units_in_hindsight is not None else max(1, e.attribution.units)
        if units > 0:
            hindsight.append(Found(s.t_s, s.direction, units, s.pressure_before_kpa, conf,
                                   s.earliest_t_s))
    counts = est.belief.most_probable_counts()
    final = {g.delta_mm: c for g, c in zip(est.belief.groups, counts)}
    probabilities = est.belief.projected_state_probabilities()
    problems = [(p.kind, p.start_s, p.end_s) for p in getattr(est, "problems", [])]
    problems += [("gap", a, b) for a, b in pump_log.gaps]
    return Outcome(live, hindsight, final, float(np.max(probabilities)), problems,
                   result.config.tube_resistance_kpa_per_ml_min, cpu, result=result)


def _lagged_flow(log: GeneratedLog) -> np.ndarray:
    """The true pump flow through the true tube lag: what the sensor's offset follows."""
    filtered = np.empty_like(log.flow_ml_min)
    acc = 0.0
    dts = np.diff(log.t_s, prepend=log.t_s[0])
    for i, (dt, q) in enumerate(zip(dts.tolist(), log.flow_ml_min.tolist())):
        acc += -math.expm1(-dt / log.tau_s) * (q - acc)
        filtered[i] = acc
    return filtered


def _sweep_blocks(log: GeneratedLog):
    """Per sweep of at least 20 blocks: (block means of volume and compensated pressure, block
    start times, sweep sign, noise of a block mean). What the baselines segment."""
    t, v = log.t_s, log.volume_ml
    compensated = log.pressure_kpa - log.resistance_kpa_per_ml_min * _lagged_flow(log)
    direction = np.sign(log.flow_ml_min)
    k = 0
    while k < len(t):
        j = k
        while j < len(t) and direction[j] == direction[k]:
            j += 1
        if direction[k] != 0 and j - k > 40:
            block = max(1, int(round(max(BLOCK_S, (j - k) * log.period_s / MAX_BLOCKS) / log.period_s)))
            n_blocks = (j - k) // block
            if n_blocks >= 20:
                cut = slice(k, k + n_blocks * block)
                y = compensated[cut].reshape(n_blocks, block).mean(axis=1)
                x = v[cut].reshape(n_blocks, block).mean(axis=1)
                tb = t[cut].reshape(n_blocks, block)[:, 0]
                sigma = max(float(np.std(np.diff(y, 2))) / math.sqrt(6.0), 1e-6,
                            log.lsb_kpa / math.sqrt(12 * block))
                yield x, y, tb, int(direction[k]), sigma
        k = j


def _steps_at(x, y, breakpoints, sign, sigma, tb) -> list[list]:
    """Events where a line in volume on either side of a breakpoint steps against the sweep."""
    found = []
    bounds = [0] + list(breakpoints) + [len(y)]
    for left, bp, right in zip(bounds[:-2], bounds[1:-1], bounds[2:]):
        if bp - left < 2 or right - bp < 2:
            continue
        before = np.polyfit(x[left:bp], y[left:bp], 1)
        after = np.polyfit(x[bp:right], y[bp:right], 1)
        at = 0.5 * (x[bp - 1] + x[bp])
        step = np.polyval(after, at) - np.polyval(before, at)
        if np.sign(step) == -sign and abs(step) >= max(MIN_STEP_KPA, MIN_STEP_SIGMA * sigma):
            found.append([float(tb[bp]), "+" if sign > 0 else "-", 1,
                          float(np.polyval(before, x[bp - 1]))])
    return found


def _belief_outcome(actuator, found: list[list], cpu: float) -> Outcome:
    """A baseline's events through the library's belief: live units and hindsight."""
    belief = Belief.for_actuator(actuator)
    live = []
    for event in found:
        attribution = belief.observe_snap(event[1], event[3])
        live.append(Found(event[0], event[1], max(1, attribution.units), event[3], 1.0))
    hindsight = []
    marks = belief.units_in_hindsight()
    for event, (group, units, _) in zip(live[len(live) - len(marks):], marks):
        if group is not None and units > 0:
            hindsight.append(Found(event.t_s, event.direction, units, event.pressure_kpa, 1.0))
    counts = belief.most_probable_counts()
    final = {g.delta_mm: c for g, c in zip(belief.groups, counts)}
    return Outcome(live, hindsight, final, float(np.max(belief.projected_state_probabilities())),
                   cpu_s=cpu)


def run_ruptures(actuator, log: GeneratedLog) -> Outcome:
    import ruptures as rpt

    start = time.process_time()
    found = []
    for x, y, tb, sign, sigma in _sweep_blocks(log):
        signal = np.column_stack([y, x - x.mean(), np.ones_like(x)])
        breakpoints = rpt.Binseg(model="linear", min_size=4, jump=1).fit(signal).predict(
            pen=PENALTY * sigma ** 2 * math.log(len(y)))
        found += _steps_at(x, y, breakpoints[:-1], sign, sigma, tb)
    return _belief_outcome(actuator, found, time.process_time() - start)


def run_bocpd(actuator, log: GeneratedLog) -> Outcome:
    from bench.bocpd import change_points

    start = time.process_time()
    found = []
    for x, y, tb, sign, sigma in _sweep_blocks(log):
        found += _steps_at(x, y, change_points(x, y, sigma), sign, sigma, tb)
    return _belief_outcome(actuator, found, time.process_time() - start)


def match(truth, found: list[Found]) -> dict:
    """Timed events matched to true snaps by direction within MATCH_S (an event of m units
    matches up to m), then events with an interval to the unmatched snaps inside it."""
    slots = [[f, f.units] for f in found]
    matched, lags, errors = set(), [], []
    for snap in truth:
        near = [s for s in slots if s[1] > 0 and s[0].earliest_t_s is None
                and s[0].direction == snap.direction and abs(s[0].t_s - snap.t_s) <= MATCH_S]
        if not near:
            continue
        best = min(near, key=lambda s: abs(s[0].t_s - snap.t_s))
        best[1] -= 1
        matched.add(id(snap))
        lags.append(best[0].t_s - snap.t_s)
        errors.append(abs(best[0].pressure_kpa - snap.let_go_kpa))
    for slot in slots:
        f = slot[0]
        if f.earliest_t_s is None:
            continue
        for snap in truth:
            if slot[1] > 0 and id(snap) not in matched and snap.direction == f.direction and \
                    f.earliest_t_s - MATCH_S <= snap.t_s <= f.t_s + MATCH_S:
                slot[1] -= 1
                matched.add(id(snap))
    false_sure = sum(s[1] for s in slots if s[0].confidence >= SURE)
    return {"tp": len(matched), "fp": sum(s[1] for s in slots), "fn": len(truth) - len(matched),
            "false_sure": false_sure, "lags": lags, "errors": errors}


def fault_spans(log: GeneratedLog) -> list[tuple[str, float, float]]:
    """(kind, start, end) of the log's own faults, where the generator put one."""
    spans = []
    if "rail_kpa" in log.info:
        # runs of RAIL_RUN readings or more at the rail (one reading there is noise)
        at_rail = np.concatenate([[0], (log.pressure_kpa >= log.info["rail_kpa"]).astype(int), [0]])
        edges = np.flatnonzero(np.diff(at_rail))
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a >= RAIL_RUN:
                spans.append(("saturated", float(log.t_s[a]), float(log.t_s[b - 1])))
    if "gap" in log.info:
        spans.append(("gap", *log.info["gap"]))
    if "frozen" in log.info:
        spans.append(("pump", *log.info["frozen"]))
    return spans


def named(spans, problems) -> int:
    """How many of the log's fault spans a named problem overlaps."""
    return sum(any(b >= s0 and a <= s1 for _, a, b in problems) for _, s0, s1 in spans)


def inside(spans, found: list[Found]) -> int:
    """Timed events inside a saturated or frozen span (none may be)."""
    return sum(f.units for f in found if f.earliest_t_s is None and
               any(k != "gap" and s0 <= f.t_s <= s1 + MATCH_S for k, s0, s1 in spans))


@dataclass
class Tally:
    scores: dict = field(default_factory=lambda: {k: [0, 0, 0, 0] for k in ("live", "hindsight")})
    lags: list = field(default_factory=list)
    errors: list = field(default_factory=list)
    final_right: int = 0
    wrong_p: list = field(default_factory=list)
    logs: int = 0
    internal_errors: list = field(default_factory=list)
    spans: int = 0
    named: int = 0
    inside: int = 0
    r_errors: list = field(default_factory=list)
    rows: int = 0
    cpu: float = 0.0

    def add(self, log: GeneratedLog, outcome: Outcome) -> dict:
        self.logs += 1
        self.rows += len(log.t_s)
        self.cpu += outcome.cpu_s
        if outcome.error is not None:
            self.internal_errors.append(outcome.error)
            self.scores["live"][2] += len(log.snaps)
            self.scores["hindsight"][2] += len(log.snaps)
            return {"error": outcome.error}
        entry = {}
        for name, found in (("live", outcome.live), ("hindsight", outcome.hindsight)):
            scored = match(log.snaps, found)
            for i, key in enumerate(("tp", "fp", "fn", "false_sure")):
                self.scores[name][i] += scored[key]
            entry[name] = {k: scored[k] for k in ("tp", "fp", "fn", "false_sure")}
            if name == "live":
                self.lags += scored["lags"]
                self.errors += scored["errors"]
        right = all(outcome.final_counts.get(d, 0) == n for d, n in log.final_out.items())
        self.final_right += right
        if not right:
            self.wrong_p.append(outcome.final_probability)
        spans = fault_spans(log)
        self.spans += len(spans)
        self.named += named(spans, outcome.problems)
        self.inside += inside(spans, outcome.live)
        if math.isfinite(outcome.resistance):
            self.r_errors.append(100 * abs(outcome.resistance - log.resistance_kpa_per_ml_min)
                                 / log.resistance_kpa_per_ml_min)
        entry.update({"final_right": right, "final_probability": outcome.final_probability})
        return entry

    def merge(self, other: "Tally") -> None:
        """Add another tally's logs (a worker's) to this one."""
        for name, counts in other.scores.items():
            self.scores[name] = [a + b for a, b in zip(self.scores[name], counts)]
        for key in ("lags", "errors", "wrong_p", "internal_errors", "r_errors"):
            getattr(self, key).extend(getattr(other, key))
        for key in ("final_right", "logs", "spans", "named", "inside", "rows", "cpu"):
            setattr(self, key, getattr(self, key) + getattr(other, key))

    def row(self) -> dict:
        out = {}
        for name, (tp, fp, fn, sure) in self.scores.items():
            out[f"{name}_precision"] = tp / (tp + fp) if tp + fp else math.nan
            out[f"{name}_recall"] = tp / (tp + fn) if tp + fn else math.nan
            out[f"{name}_false"] = fp
            out[f"{name}_false_sure"] = sure
            out[f"{name}_pr"] = f"{out[f'{name}_precision']:.2f}/{out[f'{name}_recall']:.2f}"
        lags = np.abs(self.lags) if self.lags else np.array([math.nan])
        errors = np.array(self.errors) if self.errors else np.array([math.nan])
        out.update({
            "final": f"{self.final_right}/{self.logs}", "final_right": self.final_right,
            "logs": self.logs,
            "wrong_p_max": float(max(self.wrong_p)) if self.wrong_p else math.nan,
            "internal_errors": len(self.internal_errors),
            "errors_seen": sorted(set(self.internal_errors)),
            "faults_named": f"{self.named}/{self.spans}" if self.spans else "-",
            "events_inside_faults": self.inside,
            "timing_mean_ms": float(np.mean(lags) * 1e3), "timing_max_ms": float(np.max(lags) * 1e3),
            "threshold_err_mean_kpa": float(np.mean(errors)),
            "threshold_err_max_kpa": float(np.max(errors)),
            "r_err_max_pct": float(np.max(self.r_errors)) if self.r_errors else math.nan,
            "rows_per_cpu_s": self.rows / self.cpu if self.cpu > 0 else math.nan})
        return out


def calibration(actuator, units_per_log, evidence) -> dict:
    """Thresholds fitted over all the case's logs against the truth, beside the library's."""
    evidence = [e for e in evidence if e is not None]
    if not evidence:
        return {}
    fitted, _ = calibrate(actuator, [(e, 0) for e in evidence])
    truth: dict[tuple[int, str], list[float]] = {}
    for units in units_per_log:
        for unit in units:
            if unit.delta_mm > 0:
                truth.setdefault((unit.delta_mm, "plus"), []).append(unit.plus_kpa)
                truth.setdefault((unit.delta_mm, "minus"), []).append(unit.minus_kpa)
    shipped, calibrated, covered, written = [], [], 0, 0
    for group in actuator.diagram.groups:
        for side, threshold in (("plus", group.p_plus), ("minus", group.p_minus)):
            target = float(np.mean(truth[(group.delta_mm, side)]))
            shipped.append(abs(threshold.mean_kpa - target))
            estimate = fitted[group.delta_mm][side]
            if estimate.writable:
                written += 1
                calibrated.append(abs(estimate.mean_kpa - target))
                covered += abs(estimate.mean_kpa - target) <= 2 * estimate.standard_error_kpa
            else:
                calibrated.append(abs(threshold.mean_kpa - target))
    return {"library_err_kpa": float(np.mean(shipped)), "calibrated_err_kpa": float(np.mean(calibrated)),
            "calibrated_max_err_kpa": float(np.max(calibrated)), "sides_written": written,
            "within_2se": covered, "sides": len(calibrated)}


DETECTORS = {"muaori": run_ours, "ruptures": run_ruptures, "bocpd": run_bocpd}


def score_log(task) -> tuple[dict, dict, list, list | None]:
    """One log of a case scored by every detector (a worker's job): the per-log entry, a tally
    per detector, the log's units (the truth calibration is scored against) and the
    estimator's evidence (what calibration fits)."""
    case_name, generator, seed, detectors = task
    from bench.estimator_cases import case
    c = case(case_name)
    actuator = load_actuator(c.design)
    log = case_log(c, actuator, seed, generator)
    entry = {"case": c.name, "generator": generator, "seed": seed, "snaps": len(log.snaps),
             "hz": 1.0 / log.period_s}
    tallies, evidence = {}, None
    for name in detectors:
        outcome = DETECTORS[name](actuator, log)
        if name == "muaori" and outcome.result is not None:
            evidence = outcome.result.estimator.evidence
        tallies[name] = Tally()
        entry[name] = tallies[name].add(log, outcome)
    return entry, tallies, log.units, evidence


class _pool:
    """A pool of `jobs` worker processes (forked: they share the scored package's import), or
    None for one process."""

    def __init__(self, jobs: int):
        self.jobs = jobs
        self.pool = None

    def __enter__(self):
        if self.jobs > 1:
            import multiprocessing
            self.pool = multiprocessing.get_context("fork").Pool(self.jobs, maxtasksperchild=4)
        return self.pool

    def __exit__(self, *exc):
        if self.pool is not None:
            self.pool.terminate() if exc[0] else self.pool.close()
            self.pool.join()


def replay_speed(repeats: int = 2) -> list[dict]:
    """`replay` (the whole of `muaori replay` after reading: tube estimate, estimator,
    calibration) over the first quarter, half and all of a long log (stack_12 of each
    generator, repeated end to end to about 200k rows): rows per CPU second, best of
    `repeats`, to show it linear in the log's length."""
    from bench.estimator_cases import case
    rows = []
    c = case("stack_12")
    actuator = load_actuator(c.design)
    for generator in GENERATORS:
        log = case_log(c, actuator, 0, generator)
        copies = max(1, 200_000 // len(log.t_s))
        span = log.t_s[-1] - log.t_s[0] + log.period_s
        t = np.concatenate([log.t_s + k * span for k in range(copies)])
        v = np.concatenate([log.volume_ml] * copies)
        p = np.concatenate([log.pressure_kpa] * copies)
        for fraction in (0.25, 0.5, 1.0):
            n = int(fraction * len(t))
            pump_log = PumpLog([PumpLogRow(*r) for r in zip(t[:n].tolist(), v[:n].tolist(), p[:n].tolist())])
            best = math.inf
            for _ in range(repeats):
                start = time.process_time()
                replay_many(actuator, [pump_log])
                best = min(best, time.process_time() - start)
            rows.append({"generator": generator, "rows": n, "cpu_s": best, "rows_per_cpu_s": n / best})
            print(f"replay speed {generator} {n} rows: {n / best:.0f} rows per CPU second",
                  file=sys.stderr, flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two seeds per case")
    parser.add_argument("--cases", help="comma-separated case names (default: all)")
    parser.add_argument("--generators", default=",".join(GENERATORS))
    parser.add_argument("--seeds", type=int, default=None, help="seeds per case (default: the case's)")
    parser.add_argument("--seed-offset", type=int, default=0)
    parser.add_argument("--no-baseline", action="store_true", help="skip ruptures and bocpd")
    parser.add_argument("--baselines", default="ruptures,bocpd", help="which baselines to run")
    parser.add_argument("--package", default=None, help="score the muaori_ros of this checkout")
    parser.add_argument("--json-name", default="estimator", help="bench/results/NAME.json")
    parser.add_argument("--speed", action="store_true", help="replay speed only")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes (logs scored in parallel)")
    args = parser.parse_args()
    if args.speed:
        rows = replay_speed()
        print_table(rows, [("generator", ""), ("rows", "d"), ("cpu_s", ".2f"), ("rows_per_cpu_s", ".0f")])
        print(f"results: {write_results(args.json_name, rows, {'package': str(_package_root())})}")
        return
    chosen = [c for c in CASES if not args.cases or c.name in args.cases.split(",")]
    detectors = ["muaori"] + ([] if args.no_baseline else args.baselines.split(","))
    groups = [(case, generator, list(range(args.seed_offset, args.seed_offset + (
        2 if args.quick else (args.seeds or case.seeds)))))
        for case in chosen for generator in args.generators.split(",")]
    tasks = [(case.name, generator, seed, detectors) for case, generator, seeds in groups for seed in seeds]
    rows, per_log = [], []
    with _pool(args.jobs) as pool:
        done = iter((pool.imap if pool else map)(score_log, tasks))
        for case, generator, seeds in groups:
            actuator = load_actuator(case.design)
            tallies = {d: Tally() for d in detectors}
            logs, evidence = [], []
            for _ in seeds:
                entry, log_tallies, units, log_evidence = next(done)
                for name in detectors:
                    tallies[name].merge(log_tallies[name])
                logs.append(units)
                evidence.append(log_evidence)
                per_log.append(entry)
            cal = calibration(actuator, logs, evidence)
            for name in detectors:
                row = {"case": case.name, "generator": generator, "detector": name,
                       "required": case.required, **tallies[name].row()}
                if name == "muaori":
                    row.update(cal)
                rows.append(row)
            ours = tallies["muaori"].row()
            print(f"{case.name} {generator}: live {ours['live_pr']} (sure false {ours['live_false_sure']}), "
                  f"hindsight {ours['hindsight_pr']}, final {ours['final']}, errors "
                  f"{ours['internal_errors']}", file=sys.stderr, flush=True)
    print_table(rows, [("case", ""), ("generator", ""), ("detector", ""), ("live_pr", ""),
                       ("live_false_sure", "d"), ("hindsight_pr", ""), ("hindsight_false_sure", "d"),
                       ("final", ""), ("wrong_p_max", ".3f"), ("internal_errors", "d"),
                       ("faults_named", ""), ("events_inside_faults", "d"), ("timing_mean_ms", ".0f"),
                       ("threshold_err_max_kpa", ".2f"), ("rows_per_cpu_s", ".0f")])
    print()
    print_table([r for r in rows if r["detector"] == "muaori" and "sides" in r],
                [("case", ""), ("generator", ""), ("r_err_max_pct", ".0f"), ("library_err_kpa", ".2f"),
                 ("calibrated_err_kpa", ".2f"), ("calibrated_max_err_kpa", ".2f"),
                 ("sides_written", "d"), ("within_2se", "d"), ("sides", "d")])
    for r in rows:
        for error in r["errors_seen"]:
            print(f"internal error ({r['case']}, {r['generator']}): {error}")
    path = write_results(args.json_name, rows, {"per_log": per_log, "match_s": MATCH_S,
                                                "seed_offset": args.seed_offset,
                                                "package": str(_package_root()),
                                                "cases": [c.__dict__ for c in chosen]})
    print(f"results: {path}")


if __name__ == "__main__":
    main()
