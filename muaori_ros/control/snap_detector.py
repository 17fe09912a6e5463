"""Snap detection: a step in pressure against pumped volume, against the sweep's sign.

Under volume control a panel snapping out drops the pressure at (almost) constant pumped
volume, and snapping in raises it (docs/model.md, section 6). Between snaps, pressure is a smooth
increasing function of volume. So the detector works in the pressure-volume plane, one sweep
(a run of samples pumping the same way) at a time:

- Flow compensation. The sensor sits on the pump side of the tubing and reads
  `p1 = pa + R q` (docs/numerics.md): a rate change shifts the reading at constant volume, which
  would look like a snap. The detector subtracts `R q_f`, where `q_f` is the pump flow (from
  the volume stream) passed through the tube's first-order lag `tau`, so rate changes, stops
  and restarts leave the compensated pressure continuous. What remains is the cavity pressure.
  What a slightly wrong R (or a flow signal a little off in time) leaves follows `q_f`, so
  the step test fits it as a residual resistance with a prior of `flow_change_tolerance R`:
  a rate change alone then widens the step's uncertainty instead of passing as a snap, and
  a flow that jitters from sample to sample (a sequencer slowing near its set-point) costs
  a small snap in a long stack nothing.
- Step test. For each candidate boundary c it fits one common slope and two offsets to the
  `window` samples before c and the `window` samples after a `guard` (which lets the tube
  relax after the snap): the offset difference is the step, and its standard deviation
  follows from the noise level and the volume spread of the windows (ordinary least
  squares, with the residual resistance). A snap is a run of boundaries whose step, signed
  against the sweep, exceeds `k_sigma` standard deviations and `min_step_kpa`.
- Long scale. Where the noise hides steps from the short windows (k_sigma of their standard
  deviations above `min_step_kpa`: a unit of a 12-module stack, 0.1-0.3 kPa; an inward snap
  in 0.3 kPa noise), the same test runs on long windows: everything since the last snap
  before the boundary, back to `long_history_kpa` of pressure (capped in samples and
  seconds), and `long_window` after it (capped in seconds), one curve in volume through
  both -- a line and its bend, since over many seconds the cavity's stiffening bends the
  curve and a line would take the bend for a step -- with an intercept each side and the
  residual resistance. The curve also runs through the sweep's earlier segments (between
  its earlier snaps, an intercept each; not past a step of `long_segment_step_kpa`, beyond
  which the curve is another): a segment of a few seconds between two units of a stack
  cannot pin a slope and a bend on its own. Every window sum comes from prefix sums, so a
  test costs the same at any length; the long scale tests every `long_stride`-th boundary.
  Its step is placed where it explains one fixed stretch of data best (the z of moving
  windows stays high well past a step and peaks late); a run that holds a second step on
  its own, the first emitted, is split; and a long run holding an earlier step goes out
  before a short-scale snap that would otherwise drop it.
- Coarse ADC (staircase.py). Where the noise is far below a count the readings are a
  staircase; a count crossed against the sweep away from the flicker zones, and held, is a
  snap, its pressure read off the staircase; a snap that crosses no count is reported from
  the dwell it lengthened, with `earliest_t_s` (its time known only to that dwell).
- Noise level. Estimated online from second differences (which cancel the local slope),
  trimmed so snaps do not inflate it, floored at the quantisation noise `lsb / sqrt(12)`.
- Timing. The snap is placed where a template (a step relaxing with the tube time constant,
  on the history's slope) best explains the samples around the run: within a sample or two
  of the true snap even though the sensor only shows part of the drop on the first sample.
- Size. The popped volume is the step over dp/dV, the slope taken as a chord over about a
  millilitre before the snap; the belief uses it to count units in one event.

It is streaming (`push` one sample, get the snaps confirmed by it), so the estimator node and
offline replay run the same code; the decision comes about `1.5 window + guard` samples after
the snap (up to `long_window + guard` more on the long scale). A stop inside a sweep is skipped over (the volume does not move); a reversal starts
a new sweep.
"""
from __future__ import annotations

import bisect
import math
import operator
from collections import deque
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr
from .. import units
from .staircase import StaircaseTracker
from .step_scan import best_pair, best_step, best_steps
from .tubing import TUBE_SETTLE_S

# Trimmed RMS of |N(0,1)| keeping the lowest 98 %: divide by it to undo the trimming bias.
_TRIM_KEEP = 0.98
_TRIM_RMS = 0.9349
_D2_SCALE = math.sqrt(6.0)  # a second difference of white noise has std sqrt(6) sigma
# Smallest step, in ADC counts, taken for a snap. Measured on 8-bit logs: a staircase
# crossing fits as a step of 0.8-1.2 counts at z ~ 7 where the noise is far below a count.
LSB_STEP_FRACTION = 1.5
# ... when the noise level is below this many counts (the lsb / sqrt(12) floor is 0.29).
STAIRCASE_NOISE_LSB = 0.4


# Windows of samples before a snap that give its pressure (the threshold estimate).
BEFORE_WINDOWS = 4
# ... or, where the sweep since the last snap holds more, a line fitted through up to this
# much pressure before it (a cavity's bend over 1 kPa moves a line by a few Pa). Measured on
# the estimator bench: a 12-module stack's worst threshold error 0.083 -> 0.066 kPa, 0.3 kPa
# noise 0.157 -> 0.133; on a staircase (coarse ADC) not used.
BEFORE_KPA = 1.0
# A noise given below this is taken as this (1 mPa, far under any pressure sensor's): the
# fits' normal equations square it, and 1e-20 kPa made them singular.
NOISE_FLOOR_KPA = 1e-6
# Lags (in samples) a short-scale step's place is fitted with where the tube's is not known.
UNKNOWN_LAG_SAMPLES = (0, 2, 5, 10, 20)
# A chord slope (the popped volume's dp/dV) must rise this many sigmas of a block's mean (16
# samples); below, the fit's own slope is used (the long scale's is pinned by many seconds).
CHORD_MIN_SIGMAS = 10.0
# Samples of a sweep kept for search_finished_sweep beyond what the windows need (the
# windows keep about a minute at 100 Hz; a 12-module stack's inward leg runs for minutes):
# half an hour at 100 Hz, about 30 MB.
MAX_SWEEP_ARCHIVE = 180_000


@dataclass(frozen=True)
class DetectorConfig:
    """Settings of the snap detector; windows in samples, the rest in the units named."""

    window: int = 12                 # samples each side of a candidate step
    slope_window: int = 96           # samples of history for dp/dV
    chord_ml: float = 1.0            # volume baseline of the chord slope (popped volume)
    guard: int = 3                   # samples skipped after a boundary: >= 3 tube time constants
    k_sigma: float = 6.0             # detection threshold in step standard deviations
    min_step_kpa: float = 0.1        # and in kPa, so a noiseless log does not trip on rounding
    min_flow_ml_min: float = 0.05    # below this the pump counts as stopped
    tube_resistance_kpa_per_ml_min: float = 0.0   # R: sensor offset per unit of flow
    tube_tau_s: float = 0.0          # tube time constant R C
    noise_kpa: float | None = None   # sensor noise (one sigma); None: estimate online
    lsb_kpa: float = 0.0             # quantisation step of the readings (floors the noise)
    # R is known to this fraction (one sigma): what an imperfect R leaves at a rate change
    # is fitted as a residual resistance with this prior, not taken for a snap. Measured: 0.1
    # keeps 30 mL/min closed loops free of false events and a 12-module stack's 0.18 kPa
    # unit snaps above threshold; 0.3 made the last of those z = 5.6 < k_sigma.
    flow_change_tolerance: float = 0.1
    min_noise_history: int = 32      # second differences needed before the noise is trusted
    # The long scale, for steps too small for `window` (a unit in a long stack, an inward
    # snap in 0.3 kPa noise): one curve (line plus bend) in volume through up to
    # `long_history` samples before the boundary and `long_window` after it, an intercept
    # each side. 0 turns it off.
    long_window: int = 128
    long_window_s: float = 3.0       # ... and at most this long (slow logs: not past the next snap)
    long_history: int = 4096
    long_history_s: float = 60.0     # ... and at most this long
    long_history_kpa: float = 3.0    # ... and over at most this much pressure (the bend holds)
    long_segment_step_kpa: float = 1.0   # the curve runs on past snaps up to this step only
    long_min_step_kpa: float = 0.05  # min_step_kpa of the long scale (its windows average more)
    long_stride: int = 6             # the long scale tests every this many boundaries (its
                                     # z moves slowly along the sweep; the snap is then placed
                                     # to the sample by the template, as for the short scale)
    # Two steps seconds apart in one long-scale run (step_scan.py): each must pass k_sigma by
    # this much, the second being the best of a scan over every position. Measured on the
    # estimator bench's 12-module stack: 0 and 0.5 split one unit's step in two (an unseen
    # seed) until a pair pressed against its closest was refused; with that, 0.5 splits
    # none; 1.0 left a pair 2 s apart (z 9.7 and 6.6) one event. None: no pairs.
    pair_margin_sigma: float | None = 0.5

    def __post_init__(self) -> None:
        if self.window < 3 or self.guard < 0:
            raise ValueError("window must be >= 3 samples and guard >= 0")
        if self.noise_kpa is not None and not self.noise_kpa > 0:
            raise ValueError("noise_kpa must be > 0 (None: estimated online)")


@dataclass(frozen=True)
class Snap:
    """One detected snap. Pressures are flow-compensated (cavity) estimates in kPa."""

    index: int                  # input index (0-based, every push) of the first sample after the snap
    t_s: float
    volume_ml: float
    direction: str              # "+" snap out (drop while inflating), "-" snap in
    pressure_before_kpa: float  # where the snap happened: the threshold estimate
    pressure_after_kpa: float
    sensor_pressure_kpa: float  # raw reading of the last sample before the snap
    step_kpa: float             # after - before (negative for "+")
    z: float                    # step in standard deviations, signed against the sweep
    confidence: float           # Phi(z - k_sigma): 0.5 at the threshold, -> 1 above
    slope_kpa_per_ml: float     # dp/dV around the snap
    flow_ml_min: float
    # A snap whose time the readings do not show (on a coarse ADC, one that crossed no count:
    # staircase.py) happened somewhere from this time to t_s; None for every other snap.
    earliest_t_s: float | None = None

    @property
    def popped_volume_ml(self) -> float:
        """Volume the snap added (or removed) at constant pressure: |step| / (dp/dV)."""
        return abs(self.step_kpa) / self.slope_kpa_per_ml if self.slope_kpa_per_ml > 0 else math.nan


@dataclass(frozen=True)
class _FinishedSweep:
    samples: list            # its samples (_Sample), the archived ones first
    offset: int              # sweep position of samples[0]
    snaps: list[int]         # sweep positions of the snaps reported on it
    direction: int
    number: int              # sweeps finished so far, this one included


@dataclass(slots=True)
class _Sample:
    index: int
    t: float
    v: float
    p: float          # compensated
    raw: float
    flow: float
    flow_filtered: float  # the flow that reaches the sensor through the tube's lag (mL/min)


class SnapDetector:
    """Streaming snap detector; see the module docstring."""

    def __init__(self, config: DetectorConfig | None = None):
        self.config = config or DetectorConfig()
        self._sweep: list[_Sample] = []
        # Prefix sums over the kept part of the sweep of (v, p, q, vv, vp, qq, qp, qv), v, p
        # and q taken from a reference (the first kept sample) so the sums stay small: any
        # window's means and (co)variances then cost O(1) whatever its length.
        self._sums: list[tuple] = [(0.0,) * 12]
        self._ref = (0.0, 0.0, 0.0)
        self._slope_start = 0           # sweep position where the slope history may begin
        # (start, end) sweep positions of the sweep's earlier segments (between its snaps,
        # the settling after each left out): the long scale's curve runs through them too,
        # an intercept each, so the slope and bend rest on more than the current segment.
        self._segments: deque[tuple[int, int]] = deque(maxlen=16)
        self._staircase: StaircaseTracker | None = None   # on a coarse ADC (staircase.py)
        self._staircase_flow = 0.0     # the pump rate the staircase was read at
        self._in_staircase = False     # the staircase regime, as of the latest noise level
        self._floor: tuple[int, int] | None = None   # (refresh it was found at, pressure floor)
        # Block means of (volume, pressure) since the sweep began or the last snap settled:
        # a chord over about a millilitre gives dp/dV for the popped volume far better than
        # a fit over the few samples around a snap.
        self._blocks: deque[tuple[float, float]] = deque(maxlen=512)
        self._block: list[tuple[float, float]] = []
        self._offset = 0              # sweep position of self._sweep[0]
        # The sweep's samples dropped from self._sweep (the windows no longer need them), for
        # search_finished_sweep: the MAX_SWEEP_ARCHIVE latest, up to self._offset.
        self._archive: list[_Sample] = []
        self._direction = 0
        self._previous: tuple[float, float] | None = None
        self._flow_filtered = 0.0
        self._index = -1
        self._period = 0.0            # running mean of the sample interval (s)
        # The long scale's (on, after, before), refreshed every 32 samples (noise and period
        # move slowly), and the input index it is next due at.
        self._long = (False, 0, 0)
        self._long_due = 0
        self._settling = 0
        self.skipped = 0
        self._moving = 0
        self._compensated: float | None = None
        self._d2: deque[float] = deque(maxlen=1024)
        self._sigma: float | None = None
        self._since_sigma = 0
        self._runs: list[dict | None] = [None, None]   # a run in progress per scale
        # Sweep positions of the snaps emitted on this sweep, and the last sweep finished
        # (what `search_finished_sweep` looks through).
        self._sweep_snaps: list[int] = []
        self._finished = _FinishedSweep([], 0, [], 0, 0)
        self._next = [0, 0]           # per scale: sweep position of the first boundary to test

    # -- public -----------------------------------------------------------------------------
    @property
    def noise_kpa(self) -> float | None:
        """Noise level in use (given, or estimated so far); None before enough samples."""
        if self.config.noise_kpa is not None:
            return max(self.config.noise_kpa, self.config.lsb_kpa / math.sqrt(12.0), NOISE_FLOOR_KPA)
        return self._sigma

    @property
    def finished_sweeps(self) -> int:
        """How many sweeps have ended (the number of the one `search_finished_sweep` reads)."""
        return self._finished.number

    def search_finished_sweep(self, low_kpa: float, high_kpa: float, count: int,
                              k_sigma: float, direction: int) -> list[Snap]:
        """Snaps of the last finished sweep that it did not report: up to `count` steps
        against the sweep where its (compensated) pressure lay within [low_kpa, high_kpa],
        each passing `k_sigma` and the long scale's smallest step with the reported snaps
        and each other fitted alongside (step_scan.best_steps): for a caller that knows
        snaps must be there (the belief: units past their threshold). Only if that sweep went
        in `direction` (+1, -1): a sweep the caller did not mean is not searched. In time
        order."""
        sweep = self._finished
        sigma = self.noise_kpa
        if count <= 0 or sigma is None or not sweep.samples or sweep.direction != direction:
            return []
        cfg = self.config
        w, g = cfg.window, cfg.guard
        pressures = np.fromiter((q.p for q in sweep.samples), float, len(sweep.samples))
        inside = np.flatnonzero((pressures >= low_kpa) & (pressures <= high_kpa))
        if len(inside) < 8 * w:
            return []
        lo, hi = int(inside[0]), int(inside[-1]) + 1
        points = sweep.samples[lo:hi]
        held = [k - sweep.offset - lo for k in sweep.snaps if 0 <= k - sweep.offset - lo < hi - lo]
        fits = best_steps([q.v for q in points], pressures[lo:hi], [q.flow_filtered for q in points],
                          period_s=self._period, tau_s=cfg.tube_tau_s, sigma=sigma,
                          direction=sweep.direction,
                          prior_sd=cfg.flow_change_tolerance * cfg.tube_resistance_kpa_per_ml_min,
                          held=held, count=count, first=4 * w, last=hi - lo - g - w,
                          min_separation=4 * w)
        found = []
        for fit in fits:
            if fit.signed_z > k_sigma and abs(fit.step) >= self._min_step_kpa(1):
                found.append(self._finished_snap(points, fit, k_sigma, sweep.direction))
        return found

    def _finished_snap(self, points: list[_Sample], fit, k_sigma: float, direction: int) -> Snap:
        """A Snap at `fit.position` of a finished sweep's samples: the pressure before it from
        a line through the samples before (BEFORE_WINDOWS windows of them)."""
        w = self.config.window
        c = fit.position
        before = points[max(0, c - BEFORE_WINDOWS * w):c]
        v = np.array([q.v for q in before])
        p = np.array([q.p for q in before])
        slope = float(np.polyfit(v, p, 1)[0]) if len(before) >= 2 * w and np.ptp(v) > 0 else 0.0
        sample, previous = points[c], points[c - 1]
        pressure = float(p[-w:].mean() + slope * (sample.v - v[-w:].mean()))
        return Snap(index=sample.index, t_s=sample.t, volume_ml=sample.v,
                    direction="+" if direction > 0 else "-",
                    pressure_before_kpa=pressure, pressure_after_kpa=pressure + fit.step,
                    sensor_pressure_kpa=previous.raw, step_kpa=fit.step, z=fit.signed_z,
                    confidence=float(ndtr(fit.signed_z - k_sigma)),
                    slope_kpa_per_ml=slope if slope > 0 else math.nan, flow_ml_min=previous.flow)

    def step_sd_kpa(self) -> float | None:
        """Standard deviation of a step fitted on the detector's widest windows as they stand
        (the long scale's after-window each side where it runs): what a snap must exceed
        k_sigma times to be reported. None before the noise is known."""
        sigma = self.noise_kpa
        if sigma is None:
            return None
        on, after, _ = self._long
        return sigma * math.sqrt(2.0 / (after if on else self.config.window))

    @property
    def direction(self) -> int:
        """+1 inflating, -1 deflating, 0 stopped (as of the latest sample)."""
        return self._moving

    @property
    def compensated_kpa(self) -> float | None:
        """Latest pressure with the tube's flow offset removed (cavity estimate)."""
        return self._compensated

    def push(self, t_s: float, volume_ml: float, pressure_kpa: float,
             flow_ml_min: float | None = None) -> list[Snap]:
        """Add one sample; returns the snaps it confirms (usually none).

        `flow_ml_min` is the pump's rate over the interval up to this sample where it is
        known (a pump status, or a rate reconstructed from a rounded volume column); without
        it the flow is the volume difference over the interval. A sample with a non-finite
        value (a saturated or dropped reading) is counted in `skipped` and ignored: it
        carries no pressure."""
        self._index += 1   # counts every sample offered, so indices match the input stream
        if not (math.isfinite(t_s) and math.isfinite(volume_ml) and math.isfinite(pressure_kpa)):
            self.skipped += 1
            return []
        cfg = self.config
        if self._previous is None:
            self._previous = (t_s, volume_ml)
            self._flow_filtered = 0.0
            return []
        t0, v0 = self._previous
        dt = t_s - t0
        if not dt > 0:
            raise ValueError(f"sample {self._index}: time must increase (got {t0} then {t_s})")
        self._previous = (t_s, volume_ml)
        self._period = dt if self._period == 0.0 else self._period + 0.01 * (dt - self._period)
        if flow_ml_min is not None and math.isfinite(flow_ml_min):
            flow = flow_ml_min
        else:
            flow = units.flow_ml_min(volume_ml - v0, dt)
        if cfg.tube_tau_s > 0:
            self._flow_filtered += -math.expm1(-dt / cfg.tube_tau_s) * (flow - self._flow_filtered)
        else:
            self._flow_filtered = flow
        compensated = pressure_kpa - cfg.tube_resistance_kpa_per_ml_min * self._flow_filtered
        direction = 0 if abs(flow) < cfg.min_flow_ml_min else (1 if flow > 0 else -1)
        self._moving, self._compensated = direction, compensated
        if direction == 0:
            return []
        found: list[Snap] = []
        if direction != self._direction:
            found += self._end_sweep()
            self._direction = direction
            self._settling = self.config.guard
        if self._settling > 0:
            # The first samples after a reversal carry the tube's transient (2 R q relaxing):
            # whatever compensation is left over must not open the sweep's first window.
            self._settling -= 1
            return found
        sample = _Sample(self._index, t_s, volume_ml, compensated, pressure_kpa, flow,
                         self._flow_filtered)
        self._append(sample)
        found += self._test_staircase(sample)
        found += self._test_latest()
        return found

    def finish(self) -> list[Snap]:
        """End of data: test what the last samples still allow."""
        return self._end_sweep()

    # -- internals --------------------------------------------------------------------------
    def _append(self, sample: _Sample) -> None:
        sweep = self._sweep
        if not sweep:
            self._ref = (sample.v, sample.p, sample.flow_filtered)
        sweep.append(sample)
        self._add_sums(sample)
        if self._offset + len(sweep) - 1 >= self._slope_start:
            self._block.append((sample.v, sample.p))
            if len(self._block) == 16:
                self._blocks.append((sum(b[0] for b in self._block) / 16,
                                     sum(b[1] for b in self._block) / 16))
                self._block = []
        if len(sweep) >= 3:
            a, b, c = sweep[-3].p, sweep[-2].p, sweep[-1].p
            self._d2.append(abs(c - 2.0 * b + a))
            self._since_sigma += 1
            if self._sigma is None or self._since_sigma >= 32:
                self._update_sigma()
        # Keep what a run in progress and the windows need.
        cfg = self.config
        keep = max(cfg.slope_window, cfg.long_history) \
            + 2 * max(cfg.window, cfg.long_window) + 2 * cfg.guard + 8
        if self._runs[0] is None and self._runs[1] is None and len(sweep) > 4 * keep:
            drop = len(sweep) - keep
            self._archive += sweep[:drop]
            del self._archive[:max(0, len(self._archive) - MAX_SWEEP_ARCHIVE)]
            del sweep[:drop]
            self._offset += drop
            while self._segments and self._segments[0][1] - self._offset < 2:
                self._segments.popleft()
            # Re-reference the sums on the first kept sample (they would grow without bound).
            first = sweep[0]
            self._ref = (first.v, first.p, first.flow_filtered)
            self._sums = [(0.0,) * 12]
            for kept in sweep:
                self._add_sums(kept)

    def _add_sums(self, sample: _Sample) -> None:
        v0, p0, q0 = self._ref
        v, p, q = sample.v - v0, sample.p - p0, sample.flow_filtered - q0
        s = self._sums[-1]
        vv = v * v
        self._sums.append((s[0] + v, s[1] + p, s[2] + q, s[3] + vv, s[4] + v * p,
                           s[5] + q * q, s[6] + q * p, s[7] + q * v,
                           s[8] + vv * v, s[9] + vv * vv, s[10] + vv * p, s[11] + vv * q))

    def _window(self, k0: int, k1: int) -> tuple:
        """Sums of (v, p, q, vv, vp, qq, qp, qv, vvv, vvvv, vvp, vvq) over sweep positions
        [k0, k1), referenced."""
        return tuple(map(operator.sub, self._sums[k1 - self._offset], self._sums[k0 - self._offset]))

    def _update_sigma(self) -> None:
        self._since_sigma = 0
        if len(self._d2) < self.config.min_noise_history:
            return
        values = np.sort(np.fromiter(self._d2, float))
        kept = values[: max(1, int(len(values) * _TRIM_KEEP))]
        sigma = math.sqrt(float(np.mean(kept ** 2))) / _TRIM_RMS / _D2_SCALE
        self._sigma = max(sigma, self.config.lsb_kpa / math.sqrt(12.0))
        self._in_staircase = self._staircase_regime()

    def _min_step_kpa(self, scale: int = 0) -> float:
        """Readings on a coarse grid with noise far below a count (an 8-bit ADC: 1 kPa a
        count) form a staircase, not white noise: where the line crosses a count the windows
        differ by about a count. There a step must also exceed LSB_STEP_FRACTION counts."""
        floor = self.config.min_step_kpa if scale == 0 else self.config.long_min_step_kpa
        if self._staircase_regime():
            return max(floor, LSB_STEP_FRACTION * self.config.lsb_kpa)
        return floor

    def _position(self, k: int) -> _Sample:
        return self._sweep[k - self._offset]

    def _scale_windows(self, scale: int) -> tuple[int, int]:
        """(most samples after the boundary, most samples before it) of a scale: the long
        scale's capped in seconds as well as in samples."""
        cfg = self.config
        if scale == 0:
            return cfg.window, cfg.window
        return self._long[1], self._long[2]

    def _refresh_long(self) -> None:
        cfg = self.config
        after, before = cfg.long_window, cfg.long_history
        if self._period > 0:
            after = min(after, max(2 * cfg.window, int(cfg.long_window_s / self._period)))
            before = min(before, max(4 * cfg.window, int(cfg.long_history_s / self._period)))
        self._long = (cfg.long_window > cfg.window and self._long_scale_needed(), after, before)
        self._long_due = self._index + 32

    def _long_scale_needed(self) -> bool:
        """The long scale is for steps the short one cannot tell from noise: where k_sigma
        short-window standard deviations lie below min_step_kpa, the short scale already sees
        every step it may report, and long windows would only add their model error (the
        curve's bend, a sequencer's ramps) to a noiseless stream."""
        sigma = self.noise_kpa
        if sigma is None:
            return False
        w = self.config.window
        return self.config.k_sigma * sigma * math.sqrt(2.0 / w) > self._min_step_kpa(0)

    def _test_latest(self) -> list[Snap]:
        cfg = self.config
        w, g = cfg.window, cfg.guard
        end = self._offset + len(self._sweep)       # one past the last sweep position
        found: list[Snap] = []
        candidate = end - w - g
        if candidate - w >= self._offset and candidate >= self._next[0]:
            found += self._consider(0, candidate, candidate + g, end)
        if self._index >= self._long_due:
            self._refresh_long()
        if self._long[0]:
            after = self._long[1]
            candidate = end - after - g
            if candidate % cfg.long_stride == 0 and candidate - 4 * w >= self._offset \
                    and candidate >= self._next[1]:
                found += self._consider(1, candidate, candidate + g, end, after)
        return found

    def _end_sweep(self) -> list[Snap]:
        """Test the tail of a sweep with shortened after-windows, then start afresh."""
        found: list[Snap] = []
        cfg = self.config
        w, g = cfg.window, cfg.guard
        end = self._offset + len(self._sweep)
        min_after = max(3, w // 2)
        self._refresh_long()
        scales = (0, 1) if self._long[0] else (0,)
        for scale in scales:
            after, _ = self._scale_windows(scale)
            before = w if scale == 0 else 4 * w
            first = max(end - after - g + 1, self._next[scale], self._offset + before)
            for candidate in range(first, end - g - min_after + 1):
                if candidate < self._next[scale]:  # an event was just emitted
                    continue
                if scale == 1 and candidate % cfg.long_stride:
                    continue
                found += self._consider(scale, candidate, candidate + g, end)
            if self._runs[scale] is not None:
                found += self._emit_run(scale)
        if self._sweep:
            self._finished = _FinishedSweep(self._archive + self._sweep,
                                            self._offset - len(self._archive),
                                            self._sweep_snaps, self._direction,
                                            self._finished.number + 1)
        self._sweep_snaps = []
        self._sweep, self._offset, self._runs = [], 0, [None, None]
        self._archive = []
        self._sums, self._slope_start = [(0.0,) * 12], 0
        self._segments.clear()
        self._staircase = None
        self._floor = None
        self._blocks.clear()
        self._block = []
        self._next = [0, 0]
        return found

    def _consider(self, scale: int, candidate: int, after_start: int, end: int,
                  after: int | None = None) -> list[Snap]:
        if after is None:
            after = self._scale_windows(scale)[0]
        if scale == 0:
            fit = self._step_fit(candidate - after, candidate, after_start,
                                 min(after_start + after, end))
        else:
            fit = self._long_fit(candidate, min(after_start + after, end))
            if fit is None:
                return []
        found: list[Snap] = []
        passes = fit is not None and fit["signed_z"] > self.config.k_sigma and \
            abs(fit["step"]) >= self._min_step_kpa(scale)
        run = self._runs[scale]
        if passes:
            second = self._second_step(run, candidate, min(after_start + after, end)) \
                if scale == 1 and run is not None else None
            if second is not None:
                # Two steps in one run (two units of a group letting go seconds apart): the
                # first is emitted, the second starts the next run.
                found += self._emit_run(scale)
                self._runs[scale] = {"start": candidate, "best": candidate, "fit": second}
                return found
            if run is None:
                self._runs[scale] = run = {"start": candidate, "best": candidate, "fit": fit}
            elif fit["signed_z"] > run["fit"]["signed_z"]:
                run["best"], run["fit"] = candidate, fit
            # A run cannot be longer than the windows explain; end it rather than grow forever.
            if candidate - run["start"] > 2 * after + self.config.guard:
                found += self._emit_run(scale)
        elif run is not None and (scale == 0 or candidate - run["best"] > self.config.guard + after // 4):
            # The long scale holds a run past a dip below the threshold: a step only partly
            # inside its after-window passes early, and the full step lies further on.
            found += self._emit_run(scale)
        return found

    def _step_fit(self, b0: int, b1: int, a0: int, a1: int) -> dict | None:
        """Step between sweep positions [b0, b1) and [a0, a1) on a common slope.

        The slope comes from the longer history [h0, b1) before the boundary (by default
        `slope_window` samples since the last snap settled): over a few samples the pressure
        barely moves with volume, so a slope fitted to the short windows alone would be
        mostly noise. Every sum comes from the prefix sums: O(1) whatever the lengths."""
        sigma = self.noise_kpa
        if sigma is None or a1 - a0 < 2:
            return None
        cfg = self.config
        n1, n2 = b1 - b0, a1 - a0
        sb, sa = self._window(b0, b1), self._window(a0, a1)
        mv1, mp1 = sb[0] / n1, sb[1] / n1
        mv2, mp2 = sa[0] / n2, sa[1] / n2
        h0 = max(self._offset, self._slope_start, b1 - cfg.slope_window)
        if b1 - h0 >= 2 * cfg.window:
            sh = sb if h0 == b0 else self._window(h0, b1)
            nh = b1 - h0
            sxx = sh[3] - sh[0] * sh[0] / nh
            sxy = sh[4] - sh[0] * sh[1] / nh
        else:  # not enough history since the last snap: pool the two windows
            sxx = (sb[3] - n1 * mv1 * mv1) + (sa[3] - n2 * mv2 * mv2)
            sxy = (sb[4] - n1 * mv1 * mp1) + (sa[4] - n2 * mv2 * mp2)
        if sxx <= 0:
            return None
        slope = sxy / sxx
        step = (mp2 - mp1) - slope * (mv2 - mv1)
        variance = 1.0 / n1 + 1.0 / n2
        prior_sd = cfg.flow_change_tolerance * cfg.tube_resistance_kpa_per_ml_min
        if prior_sd > 0:
            residual = self._residual_resistance_fit(sb, sa, n1, n2, slope, step, sigma, prior_sd)
            if residual is not None:
                step, variance = residual
        sd = sigma * math.sqrt(variance + (mv2 - mv1) ** 2 / sxx)
        return {"step": step, "slope": slope, "sd": sd, "signed_z": -self._direction * step / sd}

    def _long_fit(self, candidate: int, a1: int) -> dict | None:
        """The long scale's fit at a boundary, its after-window ending at `a1`: the curve
        through everything since the last snap settled and the sweep's earlier segments, up
        to `long_history` samples (capped in seconds) and `long_history_kpa` of pressure
        before the boundary. None where the current segment is still too short."""
        history = self._long_history(candidate)
        if history is None:
            return None
        return self._bent_step_fit(history[0], candidate, candidate + self.config.guard, a1,
                                   history[1])

    def _second_step(self, run: dict, candidate: int, a1: int) -> dict | None:
        """The long scale's fit at `candidate` as if the run had been emitted where it
        lies (its segment closed, the before-window begun after it), where that passes on
        its own: a second step, not the first seen through moving windows. None otherwise,
        or while the boundary is too close to the run's step to tell."""
        cfg = self.config
        if candidate - run["best"] <= cfg.guard + 4 * cfg.window:
            return None
        if run.get("located_for") != run["best"]:
            run["located"], run["located_for"] = self._locate_long(run["best"]), run["best"]
        located = run["located"]
        if candidate - (located + cfg.guard) < 4 * cfg.window:
            return None
        saved = self._slope_start
        self._segments.append((saved, located - 1))
        self._slope_start = located + cfg.guard
        try:
            fit = self._long_fit(candidate, a1)
        finally:
            self._segments.pop()
            self._slope_start = saved
        if fit is not None and fit["signed_z"] > cfg.k_sigma and abs(fit["step"]) >= self._min_step_kpa(1):
            return fit
        return None

    def _long_history(self, candidate: int) -> tuple[int, list[tuple[int, int]]] | None:
        """(start of the current segment's before-window, earlier segments) of the long
        scale at a boundary; None where the current segment is still too short."""
        start = max(self._offset, self._slope_start)
        history = self._scale_windows(1)[1]
        floor = max(self._offset, candidate - history, self._pressure_floor(candidate))
        b0 = max(start, floor)
        if candidate - b0 < 4 * self.config.window:
            return None
        return b0, self._earlier_segments(history - (candidate - b0), floor)

    def _locate_long(self, best: int) -> int:
        """Where a long-scale step lies: the position of a step relaxing with the tube's lag
        that explains the stretch around the run's best, the segment's history and earlier
        segments included, best (step_scan.best_step). The run's own best is not it: its
        windows move with the boundary, and a step only a few samples inside a long
        before-window hardly shows, so the z of moving windows stays high for a long way past
        the step and its noisy maximum falls late. (A plain step with a guard after it, its
        stretch's ends held, was placed early by about 2 tube time constants: the guard moved
        with the boundary and an earlier one bought more samples after it.)"""
        history = self._long_history(best)
        if history is None:
            return best
        b0, earlier = history
        cfg = self.config
        w, g = cfg.window, cfg.guard
        after = self._scale_windows(1)[0]
        end = min(best + g + after // 2, self._offset + len(self._sweep))
        arrays, starts = self._stretch(earlier, b0, end)
        lead = starts[-1] - b0     # a sweep position's index in the arrays, less the position
        fit = best_step(*arrays, **self._scan_settings(),
                        first=lead + max(b0 + 4 * w, best - after // 2),
                        last=lead + min(best + after // 4, end - w) + 1,
                        centre=lead + best, segments=starts)
        return best if fit is None else fit.position - lead

    def _stretch(self, earlier: list[tuple[int, int]], b0: int, end: int):
        """(volumes, pressures, filtered flows) of the sweep's `earlier` segments (latest
        first, as _long_history gives them) and then [b0, end), with where each begins."""
        points, starts = [], []
        for h0, h1 in list(reversed(earlier)) + [(b0, end)]:
            starts.append(len(points))
            points += self._sweep[h0 - self._offset:h1 - self._offset]
        return _columns(points), starts

    def _scan_settings(self, tau_s: float | None = None) -> dict:
        """What every step_scan fit of this sweep takes besides its stretch: the sample
        interval, the tube's lag (or `tau_s`), the noise, the direction, the residual
        resistance's prior."""
        cfg = self.config
        return {"period_s": self._period, "tau_s": cfg.tube_tau_s if tau_s is None else tau_s,
                "sigma": self.noise_kpa or 1.0, "direction": self._direction,
                "prior_sd": cfg.flow_change_tolerance * cfg.tube_resistance_kpa_per_ml_min}

    def _pressure_floor(self, candidate: int) -> int:
        """First sweep position within `long_history_kpa` of the boundary's pressure: a
        quadratic in volume follows the cavity's stiffening to about 1e-3 kPa over 3 kPa, not
        over tens."""
        # It moves slowly along a sweep: found afresh each time the long scale is refreshed.
        if self._floor is not None and self._floor[0] == self._long_due:
            return self._floor[1]
        span = self.config.long_history_kpa
        d = self._direction
        top = d * self._position(candidate).p - span
        k = bisect.bisect_left(self._sweep, top, 0, candidate - self._offset, key=lambda q: d * q.p)
        self._floor = (self._long_due, k + self._offset)
        return k + self._offset

    def _earlier_segments(self, budget: int, floor: int) -> list[tuple[int, int]]:
        """The sweep's earlier segments, latest first, clipped to `budget` samples in all and
        to start at `floor` or later."""
        out = []
        for h0, h1 in reversed(self._segments):
            if budget < 2 * self.config.window or h1 - floor < self.config.window:
                break
            h0 = max(h0, floor, h1 - budget)
            if h1 - h0 >= self.config.window:
                out.append((h0, h1))
                budget -= h1 - h0
        return out

    def _bent_step_fit(self, b0: int, b1: int, a0: int, a1: int,
                       earlier: list[tuple[int, int]] = ()) -> dict | None:
        """The long scale's step: one curve p = a + s x + k x^2 (x the volume from the
        boundary) through [b0, b1) and [a0, a1), an intercept each side, plus the residual
        resistance r q (prior as in `_residual_resistance_fit`); the step is the difference of
        the intercepts, its variance from the inverse normal matrix. The curvature term keeps
        the cavity's stiffening (a bend over a long history) from passing for a step. The
        curve also runs through the `earlier` segments of the sweep (before its last snaps),
        each with an intercept of its own: they pin the slope and bend, which a segment of a
        few seconds between two snaps of a long stack cannot."""
        sigma = self.noise_kpa
        if sigma is None or a1 - a0 < 2:
            return None
        cfg = self.config
        sb, sa = self._window(b0, b1), self._window(a0, a1)
        n1, n2 = b1 - b0, a1 - a0
        c = 0.5 * (self._position(b1 - 1).v + self._position(a0).v) - self._ref[0]

        def moments(w, n):   # sums of x, x^2, x^3, x^4, p, x p, x^2 p, q, x q, x^2 q, q q, q p
            sv, sp, sq, svv, svp, sqq, sqp, sqv, s3, s4, svvp, svvq = w
            x1 = sv - n * c
            x2 = svv - 2 * c * sv + n * c * c
            x3 = s3 - 3 * c * svv + 3 * c * c * sv - n * c ** 3
            x4 = s4 - 4 * c * s3 + 6 * c * c * svv - 4 * c ** 3 * sv + n * c ** 4
            xp = svp - c * sp
            x2p = svvp - 2 * c * svp + c * c * sp
            xq = sqv - c * sq
            x2q = svvq - 2 * c * sqv + c * c * sq
            return x1, x2, x3, x4, sp, xp, x2p, sq, xq, x2q, sqq, sqp

        # Intercepts eliminated: within-window centred sums of (x, z = x^2, q) against each
        # other and p; the slope, curvature and residual resistance solve a 3x3 system, and
        # the step is the difference of window means less what they explain.
        cxx = cxz = czz = cxp = czp = cxq = czq = cqq = cqp = 0.0
        means = []
        windows = [(sb, n1), (sa, n2)] + [(self._window(h0, h1), h1 - h0) for h0, h1 in earlier]
        for w, n in windows:
            x1, x2, x3, x4, sp, xp, x2p, sq, xq, x2q, sqq, sqp = moments(w, n)
            cxx += x2 - x1 * x1 / n
            cxz += x3 - x1 * x2 / n
            czz += x4 - x2 * x2 / n
            cxp += xp - x1 * sp / n
            czp += x2p - x2 * sp / n
            cxq += xq - x1 * sq / n
            czq += x2q - x2 * sq / n
            cqq += sqq - sq * sq / n
            cqp += sqp - sq * sp / n
            means.append((x1 / n, x2 / n, sq / n, sp / n))
        (mx1, mz1, mq1, mp1), (mx2, mz2, mq2, mp2) = means[:2]
        dx, dz, dq = mx2 - mx1, mz2 - mz1, mq2 - mq1
        prior_sd = cfg.flow_change_tolerance * cfg.tube_resistance_kpa_per_ml_min
        with_r = prior_sd > 0 and (cqq > 1e-12 * (n1 + n2) or abs(dq) > 1e-9)
        if with_r:
            # [[cxx, cxz, cxq], [cxz, czz, czq], [cxq, czq, crr]] by its adjugate.
            crr = max(cqq, 0.0) + (sigma / prior_sd) ** 2
            i11 = czz * crr - czq * czq
            i12 = cxq * czq - cxz * crr
            i13 = cxz * czq - czz * cxq
            i22 = cxx * crr - cxq * cxq
            i23 = cxz * cxq - cxx * czq
            i33 = cxx * czz - cxz * cxz
            det = cxx * i11 + cxz * i12 + cxq * i13
            if not det > 0:
                return None
            slope = (i11 * cxp + i12 * czp + i13 * cqp) / det
            bend = (i12 * cxp + i22 * czp + i23 * cqp) / det
            r = (i13 * cxp + i23 * czp + i33 * cqp) / det
            quad = (i11 * dx * dx + i22 * dz * dz + i33 * dq * dq
                    + 2.0 * (i12 * dx * dz + i13 * dx * dq + i23 * dz * dq)) / det
        else:
            det = cxx * czz - cxz * cxz
            if not det > 0:
                return None
            slope = (czz * cxp - cxz * czp) / det
            bend = (cxx * czp - cxz * cxp) / det
            r = 0.0
            quad = (czz * dx * dx - 2.0 * cxz * dx * dz + cxx * dz * dz) / det
        step = (mp2 - mp1) - slope * dx - bend * dz - r * dq
        sd = sigma * math.sqrt(1.0 / n1 + 1.0 / n2 + max(quad, 0.0))
        return {"step": step, "slope": slope, "sd": sd, "signed_z": -self._direction * step / sd}

    @staticmethod
    def _residual_resistance_fit(sb, sa, n1, n2, slope, step0, sigma, prior_sd):
        """(step, variance of the step / sigma^2) with a residual resistance fitted alongside.

        Compensation removes `R q_f` with the configured R; what an R that is a little off
        (or a flow signal a little late) leaves behind follows the flow, so it is fitted as
        `r (q_f - mean)` with the prior r ~ N(0, (tolerance R)^2). Where the flow is steady
        the prior keeps r at 0 and nothing changes; where it jitters (a sequencer slowing
        near its set-point) r is pinned by the jitter and a snap stands out from it; at a
        single rate change on the boundary r and the step share the evidence, and the step's
        variance grows by about (tolerance R dq / sigma)^2 -- a rate change alone is not a
        snap. None when there is nothing to fit (the flow never changes)."""
        mq1, mq2 = sb[2] / n1, sa[2] / n2
        # Within each window, centred: the intercepts take the window means, so the flow
        # term only sees the deviations plus the difference of the window means.
        sqq = (sb[5] - n1 * mq1 * mq1) + (sa[5] - n2 * mq2 * mq2)
        sqy = ((sb[6] - mq1 * sb[1]) - slope * (sb[7] - mq1 * sb[0])
               + (sa[6] - mq2 * sa[1]) - slope * (sa[7] - mq2 * sa[0]))
        dq = mq2 - mq1
        if sqq <= 1e-12 * (n1 + n2) and abs(dq) <= 1e-9:
            return None
        sqq = max(sqq, 0.0)
        # Model per sample: y = a + s H + r q, solved for (a, s) in closed form per window:
        # the window means give a and a + s once r is known, and r's normal equation
        # combines the within-window covariance, the prior and the mean difference.
        h = 1.0 / (1.0 / n1 + 1.0 / n2)        # information of the step from the two means
        # Joint Gaussian over (s, r), information matrix (times sigma^2)
        # [[h, h dq], [h dq, h dq^2 + sqq + sigma^2 / prior^2]]; eliminate r for the step.
        info_rr = h * dq * dq + sqq + sigma * sigma / (prior_sd * prior_sd)
        info_sr = h * dq
        b_s, b_r = h * step0, h * dq * step0 + sqy
        det = h * info_rr - info_sr * info_sr
        return (info_rr * b_s - info_sr * b_r) / det, info_rr / det   # var(step) / sigma^2

    def _line_slope(self, h0: int, h1: int) -> float | None:
        """dp/dV of a straight line fitted over sweep positions [h0, h1)."""
        n = h1 - h0
        if n < 2:
            return None
        s = self._window(h0, h1)
        sxx = s[3] - s[0] * s[0] / n
        return (s[4] - s[0] * s[1] / n) / sxx if sxx > 0 else None

    def _emit_run(self, scale: int) -> list[Snap]:
        """Emit a scale's run, and first a run of the long scale that holds an earlier step:
        emitting this one would drop it (its windows saw this step), though its own step lies
        clear before this one's -- two units of a stack letting go seconds apart, the second
        large enough for the short windows. It goes out if it still passes with its
        after-window cut before this run began."""
        out: list[Snap] = []
        run, earlier = self._runs[scale], self._runs[1]
        cfg = self.config
        if scale == 0 and earlier is not None \
                and earlier["best"] + cfg.guard + 4 * cfg.window < run["start"]:
            fit = self._long_fit(earlier["best"], run["start"])
            if fit is not None and fit["signed_z"] > cfg.k_sigma \
                    and abs(fit["step"]) >= self._min_step_kpa(1):
                earlier["fit"] = fit
                out += self._emit(1)
                self._runs[0] = run
        out += self._emit(scale)
        return out

    def _emit(self, scale: int) -> list[Snap]:
        """The run's snap; on the long scale two, where the stretch around it holds two
        steps seconds apart (step_scan.py)."""
        run = self._runs[scale]
        self._runs[scale] = None
        fit, best = run["fit"], run["best"]
        w, g = self.config.window, self.config.guard
        # Where exactly: the position of a step relaxing with the tube's time constant that
        # explains the samples around the run's best (_locate_short, _locate_long). A
        # threshold on single residuals, or a plain step split, would be late by the lag.
        last = self._offset + len(self._sweep)
        reach = g if scale == 0 else max(g, self.config.long_stride)   # the long scale's best
        first = max(best - reach, self._offset + w, self._slope_start + w)   # is one of every stride
        h0 = max(self._offset, self._slope_start, first - self.config.slope_window)
        slope = self._line_slope(h0, first) if first - h0 >= 2 * w else None
        if slope is None:
            slope = fit["slope"]
        settle = 0
        if scale == 1:
            # A step too small for the short windows needs the long scale's whole stretch.
            snap_at = run["located"] if run.get("located_for") == best else self._locate_long(best)
        else:
            # The stretch runs to the newest sample: the run goes out a guard and a window
            # past its best, and with a guard of several samples (a slow tube) its best may
            # lie anywhere up to a guard before the step, whose relaxation the fit follows.
            snap_at, lag = self._locate_short(h0, first, min(best + reach, last - w) + 1, last, best)
            settle = 5 * lag
        if scale == 1 and self.config.pair_margin_sigma is not None:
            pair = self._step_pair(snap_at)
            if pair is not None:
                return [self._snap(c, {**fit, "step": f.step, "sd": f.sd, "signed_z": f.signed_z},
                                   slope) for c, f in pair]
        return [self._snap(snap_at, fit, slope, settle)]

    def _locate_short(self, h0: int, first: int, last: int, end: int, best: int) -> tuple[int, int]:
        """Where a short-scale step lies: the position in [first, last) of a step relaxing
        with the tube's lag that explains the samples [h0, end) best (step_scan.best_step),
        `best` if none is allowed; and the lag it was fitted with where the tube's is not
        known (samples; else 0)."""
        points = self._sweep[h0 - self._offset:end - self._offset]
        if last <= first or len(points) < 8:
            return best, 0
        arrays = _columns(points)
        # A tube whose lag the log did not show (tau 0: its rate changes too small for the
        # ADC) may still lag: then the lag too is the one that fits best, of a few.
        lags = (None,) if self.config.tube_tau_s > 0 else UNKNOWN_LAG_SAMPLES
        fits = []
        for lag in lags:
            fit = best_step(*arrays, **self._scan_settings(None if lag is None else lag * self._period),
                            first=first - h0, last=last - h0, centre=best - h0)
            if fit is not None:
                fits.append((fit.signed_z, fit.position + h0, lag or 0))
        if not fits:
            return best, 0
        _, position, lag = max(fits)
        return position, lag

    def _step_pair(self, snap_at: int) -> list[tuple[int, object]] | None:
        """Two steps, at sweep positions, where the data since the current segment began (up
        to the newest sample) hold a second step beside the long scale's, each passing the
        long scale's test with the other fitted alongside; else None."""
        cfg = self.config
        history = self._long_history(snap_at)
        if history is None:
            return None
        w, g = cfg.window, cfg.guard
        b0, earlier = history
        end = min(self._offset + len(self._sweep), snap_at + g + self._long[1])
        arrays, starts = self._stretch(earlier, b0, end)
        lead = starts[-1]        # the stretch's first sample in the arrays
        separation = 4 * w
        pair = best_pair(*arrays, **self._scan_settings(), first=lead + 4 * w,
                         last=lead + end - b0 - g - w,
                         min_separation=separation, start=lead + snap_at - b0, segments=starts)
        if pair is None:
            return None
        floor = self._min_step_kpa(1)
        if any(f.signed_z <= cfg.k_sigma + cfg.pair_margin_sigma or abs(f.step) < floor for f in pair) \
                or pair[1].position - pair[0].position <= separation + 1:
            # Pressed against the closest the pair may be: what the first step's own shape
            # leaves (a lag a little off), not a second unit.
            return None
        return [(b0 + f.position - lead, f) for f in pair]

    def _snap(self, snap_at: int, fit: dict, slope: float, settle: int = 0) -> Snap:
        """The Snap at sweep position `snap_at` (the first sample after it), and what it
        changes (_after_snap; `settle`: samples it relaxes over, where longer than the
        guard)."""
        sample = self._position(snap_at)
        previous = self._position(snap_at - 1)
        # The pressure before the snap: the line through up to BEFORE_KPA of the sweep before
        # it (_line_before); where the sweep since the last snap holds less, the mean of up to
        # BEFORE_WINDOWS windows before it on the history's slope (at 0.3 kPa noise one
        # window's mean alone is 0.09 kPa off). On a staircase (a coarse ADC) one window: the
        # mean of readings on one count is off by up to half a count however many.
        before = None if self._in_staircase else self._line_before(snap_at)
        if before is None:
            w = self.config.window
            windows = 1 if self._in_staircase else BEFORE_WINDOWS
            first = min(snap_at - w, max(snap_at - windows * w, self._slope_start, self._offset))
            points = [self._position(j) for j in range(first, snap_at)]
            before = sum(q.p - slope * q.v for q in points) / len(points) + slope * sample.v
        staircase = self._staircase.pressure_before(snap_at, sample.v) \
            if self._staircase is not None else None
        if staircase is not None:
            # On a coarse ADC the windows' means sit on its counts; the staircase is finer.
            before = staircase - (previous.raw - previous.p)
        chord = self._chord_slope(sample.v, before)
        self._after_snap(snap_at, fit["step"], settle=settle)
        z = fit["signed_z"]
        return Snap(index=sample.index, t_s=sample.t, volume_ml=sample.v,
                    direction="+" if self._direction > 0 else "-",
                    pressure_before_kpa=before, pressure_after_kpa=before + fit["step"],
                    sensor_pressure_kpa=previous.raw, step_kpa=fit["step"], z=z,
                    confidence=float(ndtr(z - self.config.k_sigma)),
                    slope_kpa_per_ml=chord if chord is not None else fit["slope"],
                    flow_ml_min=previous.flow)

    def _line_before(self, snap_at: int) -> float | None:
        """The pressure just before sweep position `snap_at` from a straight line in volume
        through the samples before it, back to where the last snap settled and over at most
        BEFORE_KPA of pressure (window means against the last window's: where a line holds);
        None for fewer than BEFORE_WINDOWS windows of them."""
        w = self.config.window
        start = max(self._slope_start, self._offset, snap_at - self.config.long_history)
        if snap_at - start < BEFORE_WINDOWS * w:
            return None
        last = self._window(snap_at - w, snap_at)[1] / w
        k = snap_at - BEFORE_WINDOWS * w
        while k - w >= start and abs(self._window(k - w, k)[1] / w - last) <= BEFORE_KPA:
            k -= w
        s = self._window(k, snap_at)
        n = snap_at - k
        sxx = s[3] - s[0] * s[0] / n
        if not sxx > 0:
            return None
        b = (s[4] - s[0] * s[1] / n) / sxx
        v0, p0, _ = self._ref
        x = self._position(snap_at).v - v0
        return p0 + s[1] / n + b * (x - s[0] / n)

    def _after_snap(self, snap_at: int, step_kpa: float, restart_staircase: bool = True,
                    settle: int = 0) -> None:
        """What a snap at sweep position `snap_at` (the first sample after it) changes. The
        samples it relaxes over (the guard, or `settle` where longer: five of the lags its
        place was fitted with, where the tube's was not known) are in no window after it."""
        w, g = self.config.window, max(self.config.guard, settle)
        self._sweep_snaps.append(snap_at)
        # The segment this snap ends, less a sample it may have been placed late by. Past a
        # large step the curve is not the one before it (the cavity is stiffer at the higher
        # pressure, its popped branch more compliant): the earlier segments are let go.
        if abs(step_kpa) > self.config.long_segment_step_kpa:
            self._segments.clear()
        elif snap_at - 1 - self._slope_start >= w:
            self._segments.append((self._slope_start, snap_at - 1))
        # Each scale's next boundary leaves its before-window clear of this snap; a run of
        # a scale that began before that saw this snap and is dropped.
        self._slope_start = snap_at + g
        self._next = [snap_at + g + w, snap_at + g + 4 * w]
        for other, pending in enumerate(self._runs):
            if pending is not None and pending["start"] < self._next[other]:
                self._runs[other] = None
        self._blocks.clear()
        self._block = []
        if self._staircase is not None and restart_staircase:
            self._staircase.restart()

    def _staircase_regime(self) -> bool:
        """Readings on a grid far coarser than their noise (see _min_step_kpa)."""
        lsb, sigma = self.config.lsb_kpa, self.noise_kpa
        return lsb > 0 and sigma is not None and sigma < STAIRCASE_NOISE_LSB * lsb

    def _test_staircase(self, sample: _Sample) -> list[Snap]:
        """A count crossed against the sweep away from the flicker zones (staircase.py)."""
        if not self._in_staircase:
            self._staircase = None
            return []
        settle = max(TUBE_SETTLE_S, 5.0 * self.config.tube_tau_s)
        if self._staircase is None or self._staircase.direction != self._direction:
            self._staircase = StaircaseTracker(self.config.lsb_kpa, self._direction)
            self._staircase.restart(quiet_until_s=sample.t + settle)
            self._staircase_flow = sample.flow
        elif sample.flow != self._staircase_flow and \
                abs(sample.flow - self._staircase_flow) > max(0.05 * abs(self._staircase_flow),
                                                              self.config.min_flow_ml_min):
            # A rate change moves the raw readings by R dq: start the staircase again.
            self._staircase_flow = sample.flow
            self._staircase.restart(quiet_until_s=sample.t + settle)
        position = self._offset + len(self._sweep) - 1
        found = self._staircase.push(position, sample.t, sample.v, sample.raw)
        if found is None or found.position < self._next[0] or found.pressure_kpa is None:
            return []
        if found.untimed_from is not None and found.untimed_from < self._slope_start:
            return []      # the dwell began before the last snap settled: nothing to tell
        snap_at = found.position
        sample = self._position(snap_at)
        previous = self._position(snap_at - 1)
        # The staircase's pressure is the sensor's: less the tube's offset, the cavity's.
        before = found.pressure_kpa - (previous.raw - previous.p)
        step = -self._direction * found.step_kpa
        earliest = None if found.untimed_from is None else self._position(found.untimed_from).t
        self._after_snap(snap_at, step, restart_staircase=found.untimed_from is None)
        return [Snap(index=sample.index, t_s=sample.t, volume_ml=sample.v,
                     direction="+" if self._direction > 0 else "-",
                     pressure_before_kpa=before, pressure_after_kpa=before + step,
                     sensor_pressure_kpa=previous.raw, step_kpa=step, z=found.z,
                     confidence=float(ndtr(found.z - self.config.k_sigma)),
                     slope_kpa_per_ml=found.slope_kpa_per_ml, flow_ml_min=previous.flow,
                     earliest_t_s=earliest)]

    def _chord_slope(self, volume: float, pressure: float) -> float | None:
        """dp/dV from the block that lies about `chord_ml` back along the sweep, if any, and
        if the pressure rose over it by CHORD_MIN_SIGMAS block-mean sigmas: in a long stack
        (0.15 kPa/mL, snaps a few millilitres apart) a chord gains a tenth of a kPa in
        0.1 kPa noise, and a popped volume from it is anything from 0 to 20 mL."""
        span = self.config.chord_ml
        best = None
        for v, p in self._blocks:
            distance = (volume - v) * self._direction
            if distance >= 0.2 * span and (best is None or abs(distance - span) < abs(best[0] - span)):
                best = (distance, (pressure - p) / (volume - v), abs(pressure - p))
        if best is None or not best[1] > 0:
            return None
        sigma = self.noise_kpa or 0.0
        return best[1] if best[2] >= CHORD_MIN_SIGMAS * sigma / 4.0 else None


def _columns(points: list[_Sample]) -> tuple[list[float], list[float], list[float]]:
    """Volumes, (compensated) pressures and filtered flows of samples: what step_scan fits."""
    return [q.v for q in points], [q.p for q in points], [q.flow_filtered for q in points]


def estimate_lsb(pressure_kpa, tolerance: float = 1e-6) -> float:
    """The quantisation step of readings that sit on a grid (an ADC's), else 0.

    With little noise, quantised readings change by whole steps and mostly not at all: their
    second differences then say almost nothing about the noise, and the detector needs the
    step to floor its noise level at `lsb / sqrt(12)`."""
    p = np.asarray(pressure_kpa, float)
    p = p[np.isfinite(p)]
    if len(p) < 3:
        return 0.0
    steps = np.abs(np.diff(p))
    steps = steps[steps > tolerance * max(1.0, float(np.max(np.abs(p))))]
    if len(steps) == 0:
        return 0.0
    quantum = float(np.min(steps))
    multiples = steps / quantum
    on_grid = np.abs(multiples - np.round(multiples)) < 1e-3
    return quantum if np.mean(on_grid) > 0.99 else 0.0


def detect_snaps(t_s, volume_ml, pressure_kpa, config: DetectorConfig | None = None,
                 flow_ml_min=None) -> list[Snap]:
    """Run the streaming detector over whole arrays (flows per sample optional)."""
    detector = SnapDetector(config)
    found: list[Snap] = []
    flows = [None] * len(t_s) if flow_ml_min is None else np.asarray(flow_ml_min, float).tolist()
    for t, v, p, q in zip(np.asarray(t_s, float).tolist(), np.asarray(volume_ml, float).tolist(),
                          np.asarray(pressure_kpa, float).tolist(), flows):
        found += detector.push(t, v, p, q)
    return found + detector.finish()
