"""Snap detection: a likelihood-ratio test of one model of the readings, streaming.

The model (readings.py): within a sweep (the pump moving one way), the flow-compensated
reading `c = y - R q_f` is the cavity's pressure, a smooth curve of the pumped volume, plus
noise; at a snap the curve's offset jumps against the sweep (a drop while inflating, a rise
while deflating: the cavity keeps its volume and changes branch), and the sensor follows
through the tube's lag. Locally the curve is a line in volume.

The test: for a step between sample c - 1 and c, the line is fitted to a window before c and
a window after c + guard (the tube relaxes in between) with one slope, an offset each side,
and a residual resistance on the filtered flow (R is an estimate: what a slightly wrong R
leaves at a rate change follows the flow, and its prior, `flow_change_tolerance R`, keeps a
rate change from passing as a snap). The offset difference is the step; its variance comes
from the noise *at the windows' scale* (readings.NoiseScales: a filtered, rippling or drifting
sensor is not white over a window) plus what the ADC's grid adds to a window's mean
(readings.quantisation_variance). z is the step over its standard deviation, signed against
the sweep: the generalised likelihood-ratio statistic of a step at c (squared, it is twice the
log likelihood ratio of the Gaussian model), maximised over c. On a coarse grid (noise inside
a count far below the count) the best candidate is tested again with the exact likelihood of
quantised readings, each an interval of one count (readings.interval_log_likelihood_ratio):
a staircase's one-count steps are the line crossing a count, not snaps.

The windows: at least `window` samples a side, and as far back as the sweep since the last
snap and forward to the newest sample, up to where the line still holds: the bend of the
cavity's curve (`curvature_per_kpa`) over a window's pressure span biases the step by less
than half its standard deviation (and at most `max_window` samples or `max_window_s`). So a
large step is decided a few samples after it happens, and a small one (a unit of a 12-module
stack, 0.1 kPa in 0.1 kPa noise) seconds later, once enough samples after it have come.

The threshold comes from a false-alarm rate the user sets (`false_alarms_per_hour`): the
tests made per hour of log (about 2 / window per sample over all window lengths, effectively
independent) times P(z > h) under the model is that rate. An event's confidence is the
posterior that it is a snap rather than the largest of the noise's tests: the density of the
statistic under snaps (a prior rate `snap_rate_per_hour`, steps spread evenly in log z) against
the false alarms' density at its z. At the threshold that is well below 1 and it grows with z.

What the model does not explain is named, not read as snaps (`ProblemSpan`):
- saturated: readings at the sensor's range, or one count repeated at the sweep's extreme
  while the volume moves on by more than a few counts' worth of the curve (a flat top: a
  clipped sensor or a full-scale ADC);
- pump: the pressure moves while the logged volume does not (a stalled pump, a frozen
  counter, a leak), seconds after any rate change;
- gap: no readings for much longer than the log's sample period.
No snap is tested across a saturated or pump span; its samples are in no window. A gap's
samples are missing, not wrong: a step across a gap is tested like any other, and a snap
found there is reported with the gap as its interval (`earliest_t_s`) and no pressure of its
own. Samples at a stop (the volume standing still), the sample whose interval holds a rate
change (its flow is a mix of the two rates, the sensor's offset somewhere between; the first
sample of a log, whose rate before it nobody knows, is one) and those during the tube's
transient after it (`settle_s`) are in no window either: a rate change is not a snap.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.special import ndtri

from .readings import (NoiseScales, interval_log_likelihood_ratio, noise_inside_count,
                       quantisation_variance, sigma_for_windows)

# The largest z a snap is expected to reach (the confidence's spread of steps runs up to it).
Z_MAX = 1000.0
# A noise given below this is taken as this (1 mPa): the fits square it.
NOISE_FLOOR_KPA = 1e-6
# Sensor range: readings this close to the ASDX's +-15 psi (or beyond) are at its rail.
SENSOR_RANGE_KPA = 103.42
RAIL_FRACTION = 0.995
# A count repeated at the sweep's extreme is a flat top once the volume has moved this many
# counts' worth of the curve past its first reading (a staircase holds one count for one).
FLAT_COUNTS = 4.0
FLAT_SAMPLES = 10       # ... over at least this many readings (not one jump of the volume)
# The pressure moving this much (kPa, and this many noise sigmas) while the volume stands
# still, this long after the last rate change, is a pump problem.
STILL_SETTLE_S = 1.0
STILL_MIN_S = 1.0
STILL_MIN_KPA = 0.3
STILL_SIGMAS = 8.0
# Where the noise inside a count is below this fraction of a count, a candidate is checked
# with the interval likelihood.
COARSE_LSB = 0.5
# The newest samples' mean this many of its sigmas off the sweep's line, against the sweep,
# calls for a test of the newest candidates before the long test is due.
QUICK_SIGMAS = 3.0
# Samples kept for the interval likelihood's check each side of a candidate.
INTERVAL_WINDOW = 400
# A sweep holding this many samples forgets those no window can reach any more, rather than
# growing (a slow sweep on a fast sensor lasts hours: a 60 mL syringe at 0.05 mL/min, 1 kHz).
COMPACT_ROWS = 1 << 16


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the snap detector; windows in samples, the rest in the units named."""

    false_alarms_per_hour: float = 0.1   # the test's false-alarm rate under the model
    window: int = 8                  # fewest samples each side of a candidate step
    max_window: int = 2048           # most samples each side
    max_window_s: float = 12.0       # ... and at most this long
    guard: int = 3                   # samples skipped after a step (the tube relaxing)
    settle_s: float = 0.0            # after a rate change or a snap, seconds skipped (at least)
    snap_settle_s: float = 0.3       # ... and after a snap at least this (where the tube's lag
                                     # is not known, it still has one: 0.02-0.2 s on the rigs)
    curvature_per_kpa: float = 0.05  # the curve's slope changes by at most this per kPa
    tube_resistance_kpa_per_ml_min: float = 0.0   # R: sensor offset per unit of flow
    tube_tau_s: float = 0.0          # tube time constant R C
    flow_change_tolerance: float = 0.1   # R known to this fraction (the residual's prior)
    noise_kpa: float | None = None   # sensor noise (one sigma); None: estimated online
    lsb_kpa: float = 0.0             # quantisation step of the readings
    min_flow_ml_min: float = 0.05    # below this the pump counts as stopped
    gap_factor: float = 5.0          # a time step this many sample periods is a gap
    snap_rate_per_hour: float = 60.0   # prior rate of snaps, for an event's confidence
    # Steps smaller than this are no snap whatever their z: a unit of a 12-module stack steps
    # 0.1 kPa, and a noiseless simulation's piecewise-linear curve has kinks of a few Pa.
    min_step_kpa: float = 0.05
    # ... and steps that would pop less than this volume at the curve's dp/dV (the estimator
    # sets it to MIN_POP_FRACTION of the design's smallest popped volume).
    min_popped_ml: float = 0.0

    def __post_init__(self) -> None:
        if self.window < 3 or self.guard < 0:
            raise ValueError("window must be >= 3 samples and guard >= 0")
        if self.noise_kpa is not None and not self.noise_kpa > 0:
            raise ValueError("noise_kpa must be > 0 (None: estimated online)")
        if not (self.false_alarms_per_hour > 0 and math.isfinite(self.false_alarms_per_hour)):
            raise ValueError("false_alarms_per_hour must be a finite number > 0")


@dataclass(frozen=True)
class Snap:
    """One detected snap. Pressures are flow-compensated (cavity) estimates in kPa."""

    index: int                  # input index of the first sample after the snap
    t_s: float
    volume_ml: float
    direction: str              # "+" snap out (drop while inflating), "-" snap in
    pressure_before_kpa: float  # where the snap happened: the threshold estimate
    pressure_after_kpa: float
    sensor_pressure_kpa: float  # raw reading of the last sample before the snap
    step_kpa: float             # after - before (negative for "+")
    z: float                    # the test statistic, signed against the sweep
    confidence: float           # posterior that this is a snap (see the module docstring)
    slope_kpa_per_ml: float     # dp/dV around the snap
    flow_ml_min: float
    # A snap whose time the readings do not show (in a gap, or one the belief says happened
    # inside a saturated span) happened somewhere from this time to t_s; None otherwise.
    earliest_t_s: float | None = None
    # False where the pressure at the snap is not seen (a gap, a saturated span): the event
    # then never enters a threshold fit.
    pressure_observed: bool = True

    @property
    def popped_volume_ml(self) -> float:
        """Volume the snap added (or removed) at constant pressure: |step| / (dp/dV)."""
        return abs(self.step_kpa) / self.slope_kpa_per_ml if self.slope_kpa_per_ml > 0 else math.nan


@dataclass(frozen=True)
class ProblemSpan:
    """Something in the log the model does not explain, with its time span."""

    kind: str           # "saturated", "pump" or "gap"
    start_s: float
    end_s: float
    message: str
    pressure_kpa: tuple[float, float] = (math.nan, math.nan)   # pressures it covers

    def as_dict(self) -> dict:
        return {"kind": self.kind, "start_s": self.start_s, "end_s": self.end_s,
                "message": self.message}


@dataclass
class SweepSummary:
    """What one sweep showed the belief: its extreme pressure (a censored one extrapolated
    along the curve), and per evaluation (pressure, step sd with full windows, dp/dV) for the
    miss probabilities; the pressure ranges it did not see (saturated, gaps)."""

    direction: int
    extreme_kpa: float | None = None
    track: list = field(default_factory=list)     # (pressure, step sd, dp/dV, t)
    blind: list = field(default_factory=list)     # (low kPa, high kPa, t0, t1)


class _Sweep:
    """One sweep's used samples: prefix sums of what the windows need, growing by doubling.
    The sums are brought up to date when read (a test), not per sample: one cumulative sum
    over the new rows, in the same order of additions as row by row."""

    COLUMNS = 9      # n, v, c, q, vv, vc, qq, qc, qv (v, c, q from the sweep's first sample)

    def __init__(self, direction: int):
        self.direction = direction
        self.n = 0
        self.start = 0          # first position the next step's before-window may use
        self._sums = np.zeros((256 + 1, self.COLUMNS))
        self._summed = 0        # rows of _sums up to date (positions below it)
        self.t = np.zeros(256)
        self.v = np.zeros(256)
        self.c = np.zeros(256)
        self.q = np.zeros(256)
        self.raw = np.zeros(256)
        self.index = np.zeros(256, dtype=np.int64)
        self.ref: tuple[float, float, float] | None = None
        self.missing_before: dict[int, float] = {}   # position -> time of the last used sample
        self.summary = SweepSummary(direction)
        self.dropped = 0                # positions forgotten (drop)
        self.v_first = 0.0              # the volume at the sweep's first sample
        self.extreme_dropped: float | None = None   # the forgotten part's smoothed extreme

    def append(self, index: int, t: float, v: float, c: float, q: float, raw: float) -> None:
        n = self.n
        if n == len(self.t):
            self._grow()
        if self.ref is None:
            self.ref = (v, c, q)
            self.v_first = v
        if self._summed > n:       # a span cut the sweep back: the rows from n are rewritten
            self._summed = n
        self.t[n], self.v[n], self.c[n], self.q[n], self.raw[n], self.index[n] = t, v, c, q, raw, index
        self.n = n + 1

    @property
    def sums(self) -> np.ndarray:
        """Prefix sums (row k: the sums over positions below k) of the columns."""
        lo, hi = min(self._summed, self.n), self.n
        if lo < hi:
            v0, c0, q0 = self.ref
            x, y, f = self.v[lo:hi] - v0, self.c[lo:hi] - c0, self.q[lo:hi] - q0
            rows = np.column_stack((np.ones(hi - lo), x, y, f, x * x, x * y, f * f, f * y, f * x))
            rows[0] += self._sums[lo]
            np.cumsum(rows, axis=0, out=self._sums[lo + 1:hi + 1])
        self._summed = hi
        return self._sums

    def drop(self, cut: int, width: int) -> None:
        """Forget the positions below `cut`: the arrays shift down, the prefix sums are
        re-based (windows use their differences), the forgotten part's extreme is kept."""
        n = self.n
        S = self.sums
        head = _smoothed_extreme(self.c[:min(n, cut + width - 1)], self.direction, width)
        if self.extreme_dropped is not None:
            head = max(head, self.extreme_dropped) if self.direction > 0 else min(head, self.extreme_dropped)
        self.extreme_dropped = head
        keep = n - cut
        for name in ("t", "v", "c", "q", "raw", "index"):
            array = getattr(self, name)
            array[:keep] = array[cut:n]
        S[:keep + 1] = S[cut:n + 1] - S[cut]
        self._summed = keep
        self.n = keep
        self.start = max(self.start - cut, 0)
        self.missing_before = {k - cut: t for k, t in self.missing_before.items() if k >= cut}
        self.dropped += cut

    def _grow(self) -> None:
        size = 2 * len(self.t)
        for name in ("t", "v", "c", "q", "raw", "index"):
            old = getattr(self, name)
            new = np.zeros(size, dtype=old.dtype)
            new[:len(old)] = old
            setattr(self, name, new)
        sums = np.zeros((size + 1, self.COLUMNS))
        sums[:len(self._sums)] = self._sums
        self._sums = sums


class SnapDetector:
    """Streaming snap detector; see the module docstring."""

    def __init__(self, config: DetectorConfig | None = None):
        self.config = config or DetectorConfig()
        self.problems: list[ProblemSpan] = []
        self.finished: list[SweepSummary] = []     # summaries of sweeps ended, for the belief
        self.skipped = 0
        self._noise = NoiseScales()
        self._sweep: _Sweep | None = None
        self._direction = 0
        self._index = -1
        self._t: float | None = None
        self._v: float | None = None
        self._v_previous = 0.0
        self._period: float | None = None
        self._flow = 0.0
        self._flow_before = 0.0
        self._flow_filtered = 0.0
        self._settle_until = -math.inf
        self._last_change = -math.inf
        self._last_used_t: float | None = None
        self._gap_since: float | None = None     # a gap since the last used sample began here
        self._compensated: float | None = None
        self._due_short = 0
        self._due_long = 0
        self._slope = math.nan           # the sweep's dp/dV (kPa/mL), from the latest test
        # Flat top: (value, first position's time, volume, position) of the run of one reading
        # at the sweep's extreme; the open saturated span's (start time, pressure, volume).
        self._run: tuple[float, float, float] | None = None
        self._extreme_raw: float | None = None
        self._saturated: tuple[float, float, float] | None = None
        self._still = StillVolume()
        self._still_open: float | None = None
        self._tolerance: float | None = None
        self._finishing = False
        self._rails: set[float] = set()         # readings named saturated once: a rail
        self._still_range: tuple[float, float] | None = None
        self._line: tuple[float, float] | None = None   # (intercept, slope) in the sweep's units

    # -- reading the detector ----------------------------------------------------------
    @property
    def direction(self) -> int:
        return self._direction

    @property
    def compensated_kpa(self) -> float | None:
        """The latest reading less the tube's offset (the cavity's pressure), if used."""
        return self._compensated

    @property
    def noise_kpa(self) -> float | None:
        """The noise per sample (one sigma), as given or estimated; None before it is known."""
        sigmas = self._noise.sigmas()
        floor = self.config.lsb_kpa / math.sqrt(12.0)
        if self.config.noise_kpa is not None:
            return max(self.config.noise_kpa, NOISE_FLOOR_KPA, floor)
        if sigmas is None:
            return None
        return max(float(sigmas[0]), NOISE_FLOOR_KPA, floor)

    @property
    def saturated(self) -> bool:
        return self._saturated is not None

    def threshold_z(self) -> float:
        """The bar z must pass: the false-alarm rate per hour over the tests made per hour."""
        return float(-ndtri(self.config.false_alarms_per_hour / self._tests_per_hour()))

    def _tests_per_hour(self) -> float:
        period = self._period or 0.01
        return max(2.0 * 3600.0 / period / self.config.window, 10.0)

    def confidence(self, z: float) -> float:
        """Posterior that a statistic z is a snap rather than the noise's largest test."""
        h = self.threshold_z()
        snaps = self.config.snap_rate_per_hour / (max(z, h) * math.log(Z_MAX / h))
        log_noise = math.log(self._tests_per_hour()) - 0.5 * z * z - 0.5 * math.log(2 * math.pi)
        if log_noise > 700:
            return 0.0
        return snaps / (snaps + math.exp(log_noise))

    # -- feeding it ----------------------------------------------------------------------
    def push(self, t_s: float, volume_ml: float, pressure_kpa: float,
             flow_ml_min: float | None = None) -> list[Snap]:
        """One sample (time s, pumped volume mL, sensor pressure kPa, pump rate mL/min over the
        interval before it, or None to take it from the volumes); the snaps it confirms."""
        self._index += 1
        if not (math.isfinite(t_s) and math.isfinite(volume_ml) and math.isfinite(pressure_kpa)):
            self.skipped += 1
            return []
        if self._t is not None and t_s <= self._t:
            raise ValueError(f"time {t_s} s is not after the previous sample's {self._t} s")
        cfg = self.config
        found: list[Snap] = []
        dt = None if self._t is None else t_s - self._t
        if flow_ml_min is None or not math.isfinite(flow_ml_min):
            flow_ml_min = 0.0 if dt is None else (volume_ml - self._v) / dt * 60.0
        # A pump span closing: the logged volume moves again. Across the span the pump's rate
        # is what the volume gained over it (a frozen counter's jump is the volume pumped all
        # along, not a flow of its one interval; a stall's restart gains one sample's worth),
        # and that is the flow the tube has seen: its offset, and the span's pressures, are
        # compensated with it. The closing sample's own interval is in no window.
        catching_up = self._still_open is not None and volume_ml != self._v
        if catching_up:
            flow_ml_min = (volume_ml - self._v) / (t_s - self._still_open) * 60.0
        gap = dt is not None and self._period is not None and dt > cfg.gap_factor * self._period
        if dt is not None and not gap:
            self._period = dt if self._period is None else self._period + 0.02 * (dt - self._period)
        if gap:
            self._name("gap", self._t, t_s, f"no readings for {dt:.3g} s")
            self._noise.restart()
            if self._gap_since is None:
                self._gap_since = self._last_used_t if self._last_used_t is not None else self._t
        # The flow that reaches the sensor through the tube's lag, and the cavity's pressure.
        if dt is None or cfg.tube_tau_s <= 0 or catching_up:
            self._flow_filtered = flow_ml_min
        else:
            self._flow_filtered += -math.expm1(-dt / cfg.tube_tau_s) * (flow_ml_min - self._flow_filtered)
        compensated = pressure_kpa - cfg.tube_resistance_kpa_per_ml_min * self._flow_filtered
        direction = 0 if abs(flow_ml_min) < cfg.min_flow_ml_min else (1 if flow_ml_min > 0 else -1)
        if catching_up:
            self._settle_until = max(self._settle_until, t_s)
        elif abs(flow_ml_min - self._flow) > max(0.05 * abs(self._flow), cfg.min_flow_ml_min):
            jump = cfg.tube_resistance_kpa_per_ml_min * abs(flow_ml_min - self._flow)
            self._last_change = t_s
            self._settle_until = max(self._settle_until, t_s + self._settle_s(jump))
        self._flow_before, self._flow = self._flow, flow_ml_min
        moved = self._v is None or volume_ml != self._v
        self._v_previous = volume_ml if self._v is None else self._v
        self._t, self._v = t_s, volume_ml
        if direction != 0 and direction != self._direction:
            found += self._end_sweep()
            self._direction = direction
            self._sweep = _Sweep(direction)
            self._due_short = self._due_long = 0
            self._line = None
            self._noise.restart()
        found += self._check_still(t_s, volume_ml, pressure_kpa, moved)
        if self._still_open is not None:
            low, high = self._still_range or (pressure_kpa, pressure_kpa)
            self._still_range = (min(low, pressure_kpa), max(high, pressure_kpa))
        saturated = self._sweep is not None and \
            self._check_saturation(t_s, volume_ml, pressure_kpa, compensated)
        if direction == 0 or t_s <= self._settle_until or self._still_open is not None or saturated:
            self._compensated = compensated if direction == 0 else self._compensated
            return found
        self._use(t_s, volume_ml, compensated, pressure_kpa)
        self._compensated = compensated
        found += self._test_due()
        return found

    def finish(self) -> list[Snap]:
        """The end of the log: test what is left and close the last sweep."""
        self._finishing = True
        found = self._test(full=True) if self._sweep is not None else []
        if self._still.open_since is not None and self._t is not None:
            self._name("pump", self._still.open_since, self._t, still_message(self._still.open_since, self._t))
            self._blind(self._still.open_since, self._t)
        found += self._end_sweep()
        return found

    # -- the samples the test uses ---------------------------------------------------------
    def _use(self, t: float, v: float, c: float, raw: float) -> None:
        sweep = self._sweep
        if self._gap_since is not None and sweep.n:
            # A step across a gap happened somewhere in it: its time and pressure are not seen.
            sweep.missing_before[sweep.n] = self._gap_since
            # ... and the pressures the cavity went through in it are ones the test did not
            # see: from the last reading before it to the curve carried along the volume the
            # gap covered (or the first reading after it, if further).
            before, v_before = float(sweep.c[sweep.n - 1]), float(sweep.v[sweep.n - 1])
            slope = self._slope if math.isfinite(self._slope) and self._slope > 0 else 0.0
            reach = before + sweep.direction * slope * abs(v - v_before)
            sweep.summary.blind.append((min(before, reach, c), max(before, reach, c),
                                        self._gap_since, t))
        self._gap_since = None
        if self._last_used_t is not None and t - self._last_used_t > 3 * (self._period or 0.0):
            self._noise.restart()
        if sweep.n == len(sweep.t) and sweep.n >= COMPACT_ROWS:
            self._compact(sweep)
        sweep.append(self._index, t, v, c, self._flow_filtered, raw)
        self._noise.push(c)
        self._last_used_t = t

    def _compact(self, sweep: _Sweep) -> None:
        """Forget the sweep's samples no test can reach: those before its start, and those
        more than four windows' longest reach (the popped volume's line) plus the interval
        check's before the newest; not a run held at the extreme (a flat top cuts back to it)."""
        cfg = self.config
        n = sweep.n
        reach = 4 * cfg.max_window + cfg.guard + 2 * cfg.window + INTERVAL_WINDOW
        cut = min(n, max(sweep.start, n - reach))
        if self._run is not None:
            cut = min(cut, self._run[3])
        if cut < n // 4:
            return           # too little to forget: the arrays grow instead
        sweep.drop(cut, cfg.window)
        self._due_long -= cut
        self._due_short -= cut
        if self._run is not None:
            self._run = self._run[:3] + (self._run[3] - cut,) + self._run[4:]

    def _test_due(self) -> list[Snap]:
        """The long test (every candidate whose windows still grow) every 1/16 of a window's
        reach; in between, the newest candidates only where the newest samples left the
        sweep's line against the sweep (a cheap look at their mean: a large step shows there
        within a window, and is decided without waiting for the long test)."""
        sweep = self._sweep
        n = sweep.n
        if n >= self._due_long:
            self._due_long = n + max(16, self._window_cap() // 16)
            self._due_short = n + self.config.window // 2
            found = self._test(full=True)
            self._line = _line_through(sweep.sums, min(max(sweep.start, n - self._window_cap()), n), n)
            return found
        if n >= self._due_short:
            self._due_short = n + self.config.window // 2
            if self._left_the_line(sweep, n):
                return self._test(full=False)
        return []

    def _left_the_line(self, sweep: _Sweep, n: int) -> bool:
        w = self.config.window
        line = self._line
        sigmas = self._noise.sigmas()
        if line is None or sigmas is None or n - w < sweep.start:
            return True
        # the newest w samples' means, in the sums' units (from the samples: the sums are
        # brought up to date at the next test, not for this look)
        v0, c0, _ = sweep.ref
        v_mean = math.fsum(sweep.v[n - w:n].tolist()) / w - v0
        c_mean = math.fsum(sweep.c[n - w:n].tolist()) / w - c0
        residual = c_mean - (line[0] + line[1] * v_mean)
        sigma = float(sigmas[min(1, len(sigmas) - 1)]) / math.sqrt(w)
        return -sweep.direction * residual > QUICK_SIGMAS * max(sigma, self.config.lsb_kpa / 4.0)

    def _window_cap(self) -> int:
        """Samples a window may hold: as far as the line holds (the module docstring)."""
        cfg = self.config
        period = self._period or 0.01
        cap = min(cfg.max_window, int(cfg.max_window_s / period))
        sigma = self.noise_kpa
        sweep = self._sweep
        if sigma is None or sweep is None or sweep.n < 2 or not math.isfinite(self._slope):
            return max(4 * cfg.window, min(cap, 4 * cfg.window))
        per_sample = abs(self._slope * (sweep.v[sweep.n - 1] - sweep.v_first)) / \
            max(sweep.n + sweep.dropped - 1, 1)
        if per_sample <= 0:
            return cap
        n = (2.0 * math.sqrt(2.0) * sigma / (cfg.curvature_per_kpa * per_sample ** 2)) ** 0.4
        return int(max(4 * cfg.window, min(cap, n)))

    def _test(self, full: bool) -> list[Snap]:
        """Test the candidate steps of the current sweep (the newest only, or all whose
        windows still grow); emit the best while it passes, the sweep restarting after it."""
        found: list[Snap] = []
        while True:
            snap = self._best_step(full)
            if snap is None:
                return found
            found.append(snap)

    def _best_step(self, full: bool) -> Snap | None:
        cfg = self.config
        sweep = self._sweep
        sigmas = self._noise.sigmas()
        if sweep is None or sigmas is None:
            return None
        if cfg.noise_kpa is not None:
            sigmas = np.maximum(sigmas, cfg.noise_kpa)
        w, g = cfg.window, cfg.guard
        cap = self._window_cap()
        n, start = sweep.n, sweep.start
        last = n - g - w           # the newest candidate with a full short window after it
        first = max(start + w, last - (cap if full else 4 * w))
        if last < first:
            return None
        c = np.arange(first, last + 1)
        b0 = np.maximum(start, c - cap)
        a0 = c + g
        a1 = np.minimum(n, a0 + cap)
        S = sweep.sums
        before = S[c] - S[b0]
        after = S[a1] - S[a0]
        fit = _two_window_fit(before, after, self._flow_prior_weight(float(sigmas[0])))
        step, var_unit, slope = fit
        nb, na = before[:, 0], after[:, 0]
        sigma = sigma_for_windows(sigmas, np.minimum(nb, na).astype(int))
        floor = cfg.lsb_kpa / math.sqrt(12.0)
        sigma = np.maximum(sigma, max(floor, NOISE_FLOOR_KPA))
        span_b = np.abs(slope) * _spread(sweep.v, b0, c)
        span_a = np.abs(slope) * _spread(sweep.v, a0, a1)
        # The line's own misfit to the bending curve over the windows' spans (the model's
        # error, which no amount of averaging removes), then the grid's.
        bias = cfg.curvature_per_kpa * (span_b ** 2 + span_a ** 2) / 8.0
        variance = sigma * sigma * var_unit + bias * bias
        if cfg.lsb_kpa > 0:
            inside = noise_inside_count(float(sigmas[0]), cfg.lsb_kpa)
            variance = variance + quantisation_variance(cfg.lsb_kpa, inside, span_b / cfg.lsb_kpa) + \
                quantisation_variance(cfg.lsb_kpa, inside, span_a / cfg.lsb_kpa)
        z = -sweep.direction * step / np.sqrt(variance)
        line_slope = self._line[1] if self._line is not None and self._line[1] > 0 else np.abs(slope)
        big_enough = (np.abs(step) >= cfg.min_step_kpa) & (np.abs(step) >= cfg.min_popped_ml * line_slope)
        z = np.where(big_enough, z, np.minimum(z, 0.0))
        k = int(np.argmax(z))
        if full:
            self._record(sweep, c, b0, slope, variance)
        if math.isfinite(slope[k]) and slope[k] > 0:
            self._slope = float(slope[k])
        h = self.threshold_z()
        if not z[k] > h:
            return None
        position = int(c[k])
        if position > last - w and not self._finishing:
            return None     # the statistic may still be rising towards newer candidates: wait
        if self._run is not None and self._run[3] <= position + g + w and sweep.n - self._run[3] >= 2:
            return None     # its after-window sits on a count held at the extreme: wait
        z_k = float(z[k])
        if cfg.lsb_kpa > 0 and noise_inside_count(float(sigmas[0]), cfg.lsb_kpa) < COARSE_LSB * cfg.lsb_kpa:
            z_k = self._interval_z(position, int(b0[k]), int(a1[k]), float(sigmas[0]))
            if not z_k > h:
                return None
        gaps = [q for q in sweep.missing_before if position - g - w < q <= position + g]
        position = gaps[0] if gaps else self._place(position)
        return self._snap(position, float(step[k]), float(slope[k]), z_k, int(b0[k]))

    def _place(self, position: int) -> int:
        """Where the step lies, to the sample: the windows' statistic is flat over the guard
        (every candidate within it has a clean window each side), so the place is the one
        where a step relaxing with the tube's lag explains the samples around it best,
        the line in volume fitted alongside."""
        cfg = self.config
        sweep = self._sweep
        g, w = cfg.guard, cfg.window
        lo = max(sweep.start, position - max(4 * w, 2 * g))
        hi = min(sweep.n, position + g + max(4 * w, 2 * g))
        first, last = max(lo + w // 2, position - g), min(hi - w // 2, position + g)
        if last <= first or hi - lo < 3 * w:
            return position
        v = sweep.v[lo:hi] - sweep.v[position]
        y = sweep.c[lo:hi]
        base = np.column_stack([np.ones(hi - lo), v])
        projector = np.linalg.pinv(base)
        y_res = y - base @ (projector @ y)
        lag = math.exp(-(self._period or 1.0) / cfg.tube_tau_s) if cfg.tube_tau_s > 0 else 0.0
        k = np.arange(hi - lo)[None, :] - (np.arange(first, last + 1) - lo)[:, None]
        steps = np.where(k >= 0, 1.0 - lag ** (np.maximum(k, 0) + 0.5), 0.0)
        steps_res = steps - (steps @ projector.T) @ base.T
        gain = (steps_res @ y_res) ** 2 / np.maximum(np.einsum("ij,ij->i", steps_res, steps_res), 1e-300)
        return int(first + np.argmax(gain))

    def _settle_s(self, jump_kpa: float) -> float:
        """How long the tube's transient after a jump of the sensor's offset (a rate change,
        a snap) takes to fall to the noise: three tube time constants per e-fold (a tube
        that rings settles slower than its time constant says), at least `settle_s`."""
        sigma = self.noise_kpa or max(self.config.lsb_kpa, 0.05)
        folds = math.log(max(jump_kpa / sigma, 1.0))
        return max(self.config.settle_s, 3.0 * self.config.tube_tau_s * folds)

    def _flow_prior_weight(self, sigma: float) -> float:
        """The ridge on the residual resistance: sigma^2 over its prior variance."""
        cfg = self.config
        prior = max(cfg.flow_change_tolerance * cfg.tube_resistance_kpa_per_ml_min, 0.005)
        return (max(sigma, NOISE_FLOOR_KPA) / prior) ** 2

    def _interval_z(self, position: int, b0: int, a1: int, sigma: float) -> float:
        """The statistic of a step at `position` from the exact likelihood of quantised
        readings (a line in volume each side of the guard), signed against the sweep."""
        cfg = self.config
        sweep = self._sweep
        lo = max(b0, position - INTERVAL_WINDOW)
        hi = min(a1, position + cfg.guard + INTERVAL_WINDOW)
        keep = np.r_[lo:position, position + cfg.guard:hi]
        ratio, step = interval_log_likelihood_ratio(
            sweep.v[keep], sweep.raw[keep], sweep.q[keep], position - lo, cfg.lsb_kpa,
            noise_inside_count(sigma, cfg.lsb_kpa), cfg.tube_resistance_kpa_per_ml_min)
        return math.copysign(math.sqrt(ratio), -sweep.direction * step)

    def _record(self, sweep: _Sweep, c, b0, slope, variance) -> None:
        """Per long test, for the belief's miss probabilities: the pressure reached, the step
        sd the longest windows give there, dp/dV."""
        k = int(np.argmin(variance))
        p = float(sweep.c[sweep.n - 1])
        summary = sweep.summary
        if len(summary.track) < 10_000:
            summary.track.append((p, float(math.sqrt(variance[k])), float(slope[k]),
                                  float(sweep.t[sweep.n - 1])))

    def _snap(self, position: int, step: float, slope: float, z: float, b0: int) -> Snap:
        cfg = self.config
        sweep = self._sweep
        S = sweep.sums
        # The pressure before the snap: the before-window's line at the snap's volume.
        before = S[position] - S[b0]
        n = before[0]
        v0, c0, _ = sweep.ref
        v_mean, c_mean = before[1] / n + v0, before[2] / n + c0
        # dp/dV for the popped volume: the line through the stretch before the snap, back to
        # the last snap and at most four windows' reach (a few samples' slope is noise against
        # a 12-module stack's 0.15 kPa/mL; a whole sweep's is another part of the curve).
        stretch = S[position] - S[max(sweep.start, position - 4 * self._window_cap())]
        long_slope = _line_slope(stretch)
        if math.isfinite(long_slope) and long_slope > 0:
            slope = long_slope
        line_slope = slope if math.isfinite(slope) else 0.0
        pressure = c_mean + line_slope * (sweep.v[position] - v_mean)
        earliest = sweep.missing_before.get(position)
        if earliest is not None:
            # A step across a gap: the threshold lies somewhere between the last reading
            # before it and the line carried to the first after it.
            pressure = 0.5 * (sweep.c[position - 1] + pressure)
        snap = Snap(index=int(sweep.index[position]), t_s=float(sweep.t[position]),
                    volume_ml=float(sweep.v[position]),
                    direction="+" if sweep.direction > 0 else "-",
                    pressure_before_kpa=float(pressure), pressure_after_kpa=float(pressure + step),
                    sensor_pressure_kpa=float(sweep.raw[position - 1]), step_kpa=step, z=z,
                    confidence=self.confidence(z), slope_kpa_per_ml=slope,
                    flow_ml_min=float(sweep.q[position - 1]), earliest_t_s=earliest,
                    pressure_observed=earliest is None)
        settle = max(self._settle_s(abs(step)), cfg.snap_settle_s) / (self._period or 1.0)
        sweep.start = position + max(cfg.guard, int(math.ceil(settle)))
        self._noise.restart(forget_samples=sweep.n - position + cfg.window)
        return snap

    # -- the sweep ends ---------------------------------------------------------------------
    def _end_sweep(self) -> list[Snap]:
        sweep = self._sweep
        found: list[Snap] = []
        if sweep is not None:
            found = self._test(full=True)
            self._close_saturated()
            if sweep.n:
                summary = sweep.summary
                extreme = _smoothed_extreme(sweep.c[:sweep.n], sweep.direction, self.config.window)
                if sweep.extreme_dropped is not None:
                    extreme = max(extreme, sweep.extreme_dropped) if sweep.direction > 0 else \
                        min(extreme, sweep.extreme_dropped)
                for low, high, _, _ in summary.blind:
                    extreme = max(extreme, high) if sweep.direction > 0 else min(extreme, low)
                summary.extreme_kpa = extreme
            self.finished.append(sweep.summary)
        self._sweep = None
        self._run = None
        self._extreme_raw = None
        return found

    # -- problems -----------------------------------------------------------------------
    def _name(self, kind: str, start: float, end: float, message: str,
              pressure: tuple[float, float] = (math.nan, math.nan)) -> None:
        self.problems.append(ProblemSpan(kind, start, end, message, pressure))

    def _check_saturation(self, t: float, v: float, raw: float, compensated: float) -> bool:
        """True where the reading is at a rail: at the sensor's range, or a flat top (a count
        held at the sweep's extreme while the volume moves on). Its samples are not used."""
        sweep = self._sweep
        d = sweep.direction
        if self._saturated is not None:
            if raw == self._run[0]:
                return True
            self._close_saturated(t)
        at_range = abs(raw) >= RAIL_FRACTION * SENSOR_RANGE_KPA or raw in self._rails
        extreme = self._extreme_raw is None or (raw - self._extreme_raw) * d >= 0
        if extreme:
            self._extreme_raw = raw
        if self._run is None or raw != self._run[0]:
            self._run = (raw, t, 0.0, sweep.n, 0) if extreme else None
        if self._run is None:
            return False
        # The volume the run held over, sample by sample: a counter catching up after a
        # freeze (one jump) does not count.
        step_ml = min(abs(v - self._v_previous),
                      2.0 * min(abs(self._flow), abs(self._flow_before)) / 60.0 * (self._period or 0.0) + 0.002)
        self._run = self._run[:2] + (self._run[2] + step_ml, self._run[3], self._run[4] + 1)
        held_ml = self._run[2]
        # (noise_kpa is asked for here even where the flat test does not need it: asking
        # refreshes the noise estimate's cache, and asking later changes the estimate)
        count = max(self.config.lsb_kpa, 4.0 * (self.noise_kpa or 0.0), 0.05)
        flat = math.isfinite(self._slope) and self._slope > 0 and self._run[4] >= FLAT_SAMPLES and \
            held_ml * self._slope > FLAT_COUNTS * count
        if not (at_range or flat):
            return False
        # The span began at the run's first reading: those samples leave the sweep.
        first = self._run[3]
        sweep.n = min(sweep.n, first)
        self._saturated = (self._run[1], compensated, v - sweep.direction * held_ml)
        return True

    def _close_saturated(self, t_end: float | None = None) -> None:
        if self._saturated is None:
            return
        start, pressure, volume = self._saturated
        end = t_end if t_end is not None else self._t
        sweep = self._sweep
        # The curve carried along the volume the span covered: how far the cavity went.
        slope = self._slope if math.isfinite(self._slope) and self._slope > 0 else 0.0
        reach = pressure + sweep.direction * slope * abs(self._v - volume)
        low, high = sorted((pressure, reach))
        sweep.summary.blind.append((low, high, start, end))
        self._rails.add(self._run[0])
        self._name("saturated", start, end, f"readings pinned at {self._run[0]:.2f} kPa from "
                   f"{start:.6g} s to {end:.6g} s while the volume moved "
                   f"{abs(self._v - volume):.3g} mL (the sensor's rail or a flat top)", (low, high))
        self._saturated = None
        self._run = None
        self._extreme_raw = None
        # The sweep after the span is a new stretch: no window runs across it.
        self._sweep.start = self._sweep.n

    def _check_still(self, t: float, v: float, raw: float, moved: bool) -> list[Snap]:
        """A pump problem: the pressure moving while the logged volume stands still."""
        change = self._still.push(t, v, raw, moved, self._last_change, self._still_tolerance())
        if change is not None:
            if change[1] is not None:
                self._name("pump", *change, still_message(*change))
                self._blind(*change)
            if self._sweep is not None:
                self._sweep.start = self._sweep.n    # no window runs across it
        self._still_open = self._still.open_since
        return []

    def _blind(self, start: float, end: float) -> None:
        """A pump span: the pressures it covered are ones the test did not see (the readings
        less the tube's offset at the span's rate: see push)."""
        if self._sweep is not None and self._still_range is not None:
            offset = self.config.tube_resistance_kpa_per_ml_min * self._flow_filtered
            low, high = (p - offset for p in self._still_range)
            self._sweep.summary.blind.append((low, high, start, end))
        self._still_range = None

    def _still_tolerance(self) -> float:
        if self._index % 64 == 0 or self._tolerance is None:
            sigma = max(self.noise_kpa or 0.0, self.config.lsb_kpa / math.sqrt(12.0))
            self._tolerance = max(STILL_MIN_KPA, STILL_SIGMAS * sigma, 2.0 * self.config.lsb_kpa)
        return self._tolerance


def still_message(start: float, end: float) -> str:
    return (f"the pressure moved while the pump's volume stood still from {start:.6g} s to "
            f"{end:.6g} s (a stalled pump, a frozen counter or a leak); no snap is inferred "
            f"across it")


class StillVolume:
    """Pressure that moves while the logged volume does not: a line in time fitted to the
    readings once the volume has stood still STILL_SETTLE_S (and as long after the last rate
    change), a problem once it has moved more than the tolerance over STILL_MIN_S."""

    def __init__(self) -> None:
        self.open_since: float | None = None
        self._start: float | None = None
        self._sums: list[float] | None = None

    def push(self, t: float, v: float, raw: float, moved: bool, last_change_s: float,
             tolerance_kpa: float) -> tuple[float, float | None] | None:
        """(start, end) of a problem that just closed, (start, None) of one that just opened,
        else None."""
        if moved or self._start is None:
            closed = None if self.open_since is None else (self.open_since, t)
            self.open_since, self._start, self._sums = None, t, None
            return closed
        if t - max(self._start, last_change_s) < STILL_SETTLE_S:
            return None
        if self._sums is None:     # t0, p0, n, sum x, sum y, sum xx, sum xy (x, y from t0, p0)
            self._sums = [t, raw, 0.0, 0.0, 0.0, 0.0, 0.0]
        sums = self._sums
        x, y = t - sums[0], raw - sums[1]
        sums[2] += 1.0
        sums[3] += x
        sums[4] += y
        sums[5] += x * x
        sums[6] += x * y
        n = sums[2]
        if self.open_since is not None or n < 8 or x < STILL_MIN_S:
            return None
        sxx = sums[5] - sums[3] ** 2 / n
        if sxx <= 0:
            return None
        slope = (sums[6] - sums[3] * sums[4] / n) / sxx
        if abs(slope) * x > tolerance_kpa:
            self.open_since = self._start
            return (self._start, None)
        return None


def _line_through(S: np.ndarray, lo: int, hi: int) -> tuple[float, float] | None:
    """(intercept, slope) of c on v over sweep positions [lo, hi), in the sums' units."""
    sums = S[hi] - S[lo]
    slope = _line_slope(sums)
    if not math.isfinite(slope):
        return None
    n = sums[0]
    return float(sums[2] / n - slope * sums[1] / n), float(slope)


def _line_slope(sums: np.ndarray) -> float:
    """dp/dV of one line through the samples of a window (its sums)."""
    n = sums[0]
    if n < 3:
        return math.nan
    sxx = sums[4] - sums[1] ** 2 / n
    return (sums[5] - sums[1] * sums[2] / n) / sxx if sxx > 0 else math.nan


def _smoothed_extreme(c: np.ndarray, direction: int, width: int) -> float:
    """The sweep's extreme pressure over means of `width` samples (a single sample's is biased
    by the noise)."""
    width = max(1, min(width, len(c)))
    sums = np.cumsum(np.concatenate([[0.0], c]))
    means = (sums[width:] - sums[:-width]) / width
    return float(np.max(means) if direction > 0 else np.min(means))


def _spread(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """|volume at the window's end - at its start| for windows [lo, hi)."""
    return np.abs(v[np.maximum(hi - 1, lo)] - v[lo])


def _two_window_fit(before: np.ndarray, after: np.ndarray, ridge: float):
    """Per candidate, from the window sums (columns of _Sweep.sums): the step (after's offset
    less before's, one slope in volume and one residual resistance for both), its variance
    in units of the noise variance per sample, and the slope dp/dV."""
    nb, na = before[:, 0], after[:, 0]
    mb, ma = before[:, 1:4] / nb[:, None], after[:, 1:4] / na[:, None]

    def within(i, j, k):
        # sum over both windows of (x_i - mean)(x_j - mean), from the raw sums
        return before[:, k] - nb * mb[:, i] * mb[:, j] + after[:, k] - na * ma[:, i] * ma[:, j]

    svv, svc, sqq, sqc, sqv = within(0, 0, 4), within(0, 1, 5), within(2, 2, 6), within(2, 1, 7), \
        within(2, 0, 8)
    sqq = sqq + ridge
    det = svv * sqq - sqv * sqv
    ok = det > 1e-18 * np.maximum(svv * sqq, 1e-300)
    det = np.where(ok, det, 1.0)
    slope = np.where(ok, (svc * sqq - sqc * sqv) / det, np.where(svv > 0, svc / np.where(svv > 0, svv, 1), 0.0))
    rho = np.where(ok, (sqc * svv - svc * sqv) / det, 0.0)
    dv, dc, dq = ma[:, 0] - mb[:, 0], ma[:, 1] - mb[:, 1], ma[:, 2] - mb[:, 2]
    step = dc - slope * dv - rho * dq
    # d' M^-1 d with M the within-window scatter of (v, q) plus the ridge.
    quad = np.where(ok, (dv * dv * sqq - 2 * dv * dq * sqv + dq * dq * svv) / det,
                    np.where(svv > 0, dv * dv / np.where(svv > 0, svv, 1), 0.0))
    var_unit = 1.0 / nb + 1.0 / na + quad
    return step, var_unit, slope
