"""Tube resistance and lag from a log: the pump's rate, and the pressure step when it changes.

The sensor on the pump side reads `p1 = pa + R q` (docs/numerics.md): when the pump rate steps by
`dq` (a start, a stop, a reversal or a rate change), the reading steps by `R dq` while the
cavity pressure stays continuous, and relaxes to it with the tube's time constant.

The rate must be known first. A bag carries it (pump status and command topics). A CSV log
has only the pump's volume column, which pumps round (to 0.001 mL, say): at 10 mL/min and
50 Hz the per-sample flow then alternates between 9 and 12 mL/min, and any test on
per-sample flow sees a rate change at every sample. So the rate is reconstructed: a pump
runs at piecewise-constant rates, and a run of samples is one rate as long as some line
passes within the rounding of every volume in it (the feasible rates narrow as the run
grows; when none is left, the rate changed). Each run's rate is the least-squares slope over
the run, exact to `resolution / duration`.

Each rate change is then one measurement of R: lines in time fitted to the pressure on each
side (after a guard for the tube's relaxation), extrapolated to the change. A single start
or stop is enough; several give a median and a spread. The estimate carries its standard
error so the report can say how sure it is.

On a coarse ADC (a step R dq of a count or two) those lines are off by a good part of a
count; there R comes from the pump's reversals instead: the volumes at which the same count
boundary is crossed on either side of a turn (resistance_from_reversals).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import units

# Extra slack on the volume rounding: a pump's counter may lag its motor by a count.
ROUNDING_SLACK = 1.5
# A time constant is read off a rate change only where its step spans this many ADC counts.
TAU_MIN_STEP_LSB = 4.0


@dataclass(frozen=True)
class TubeEstimate:
    resistance_kpa_per_ml_min: float
    n_changes: int
    spread_kpa_per_ml_min: float
    tau_s: float = 0.0          # tube time constant from the relaxation after each change
    standard_error_kpa_per_ml_min: float = math.nan   # of the resistance
    flow_source: str = "volume"  # where the pump rate came from: "volume" or "pump status"
    # What R was read from: "rate changes" (the pressure step at each) or "reversals" (where
    # a coarse ADC's counts are crossed either side of each: resistance_from_reversals).
    method: str = "rate changes"

    @property
    def relative_error(self) -> float:
        """Standard error over the estimate (inf when the estimate is 0)."""
        r = self.resistance_kpa_per_ml_min
        return self.standard_error_kpa_per_ml_min / r if r > 0 else math.inf


def volume_resolution(volume_ml) -> float:
    """The step a volume column is rounded to (0 when it is not on a grid).

    Pumps report decimal volumes (0.001 mL, 0.01 uL): the coarsest decimal grid, 1, 2 or 5
    times a power of ten, that holds every value. Consecutive differences alone would not
    do: at a steady rate they may all be 7 and 8 counts, never one."""
    v = np.asarray(volume_ml, float)
    v = v[np.isfinite(v)]
    if len(v) < 2 or np.ptp(v) == 0:
        return 0.0
    for exponent in range(0, -10, -1):
        for mantissa in (5.0, 2.0, 1.0):
            quantum = mantissa * 10.0 ** exponent
            multiples = v / quantum
            if np.all(np.abs(multiples - np.round(multiples)) < 1e-6):
                if quantum < np.ptp(v):
                    return quantum
                break
    return 0.0


def flow_ml_min(t_s: np.ndarray, volume_ml: np.ndarray) -> np.ndarray:
    """Pump flow over each sample interval (mL/min); the first sample gets the second's."""
    t_s, volume_ml = np.asarray(t_s, float), np.asarray(volume_ml, float)
    flow = np.empty_like(t_s)
    flow[1:] = units.flow_ml_min(np.diff(volume_ml), np.diff(t_s))
    flow[0] = flow[1] if len(flow) > 1 else 0.0
    return flow


def pump_rate_runs(t_s, volume_ml, resolution_ml: float | None = None) -> list[tuple[int, int]]:
    """(first, last) sample index of each run at one pump rate; see the module docstring."""
    t = np.asarray(t_s, float)
    v = np.asarray(volume_ml, float)
    if resolution_ml is None:
        resolution_ml = volume_resolution(v)
    slack = ROUNDING_SLACK * resolution_ml + 1e-9 * max(1.0, float(np.max(np.abs(v))) if len(v) else 1.0)
    runs = []
    start, n = 0, len(t)
    lo, hi = -math.inf, math.inf
    k = 1
    while k < n:
        dt = t[k] - t[start]
        dv = v[k] - v[start]
        lo_k, hi_k = (dv - slack) / dt, (dv + slack) / dt
        new_lo, new_hi = max(lo, lo_k), min(hi, hi_k)
        if new_lo > new_hi:
            runs.append((start, k - 1))
            start = k - 1
            lo, hi = -math.inf, math.inf
            continue      # the same sample again, against the new anchor
        lo, hi = new_lo, new_hi
        k += 1
    runs.append((start, n - 1))
    return runs


def reconstructed_flow_ml_min(t_s, volume_ml, resolution_ml: float | None = None) -> np.ndarray:
    """Pump rate (mL/min) over each sample interval, from a rounded volume column.

    Sample k gets the rate of the interval (t[k-1], t[k]]; an interval in which the rate
    changed gets the mean of the two runs' lines over it (they meet somewhere inside)."""
    t = np.asarray(t_s, float)
    v = np.asarray(volume_ml, float)
    n = len(t)
    flow = np.zeros(n)
    if n < 2:
        return flow
    if resolution_ml is None:
        resolution_ml = volume_resolution(v)
    runs = pump_rate_runs(t, v, resolution_ml)
    lines = []
    for first, last in runs:
        tt, vv = t[first:last + 1], v[first:last + 1]
        if last - first >= 2:
            slope, intercept = np.polyfit(tt - tt[0], vv, 1)
        else:
            slope = (vv[-1] - vv[0]) / (tt[-1] - tt[0]) if last > first else 0.0
            intercept = vv[0]
        # A pump at rest: the line is flat within the rounding.
        if abs(slope) * (tt[-1] - tt[0]) <= ROUNDING_SLACK * resolution_ml and np.ptp(vv) <= resolution_ml:
            slope, intercept = 0.0, float(np.mean(vv))
        lines.append((float(slope), float(intercept), float(tt[0])))
        flow[first + 1:last + 1] = units.flow_ml_min(slope, 1.0)
    # Where two runs meet the boundary sample belongs to both: use the next run's rate for the
    # interval after it (set above) and the mean of the lines over the interval before the
    # meeting point, which is where the change most likely fell.
    for (first, _), line, previous in zip(runs[1:], lines[1:], lines[:-1]):
        k = first
        if k < 1:
            continue
        slope_b, intercept_b, t0_b = line
        slope_a, intercept_a, t0_a = previous
        va = intercept_a + slope_a * (t[k - 1] - t0_a)
        vb = intercept_b + slope_b * (t[k] - t0_b)
        # ... which lies between the two runs' rates (the lines' rounding may say otherwise).
        low, high = sorted((units.flow_ml_min(slope_a, 1.0), units.flow_ml_min(slope_b, 1.0)))
        flow[k] = min(max(units.flow_ml_min(vb - va, t[k] - t[k - 1]), low), high)
    flow[0] = flow[1]
    return flow


@dataclass(frozen=True)
class _Line:
    """A straight line fitted in time to one side of a rate change, read anywhere."""

    t_mean: float
    mean: float
    slope: float        # 0 for a side too short for a line (then its mean)
    s2: float           # residual variance
    n: int
    sxx: float

    def at(self, t0: float) -> tuple[float, float]:
        """(value at t0, its standard error)."""
        if self.sxx <= 0:
            return self.mean, math.sqrt(self.s2 / max(1, self.n))
        x = self.t_mean - t0
        return self.mean - self.slope * x, math.sqrt(self.s2 * (1.0 / self.n + x * x / self.sxx))


def _fit_line(t: np.ndarray, p: np.ndarray) -> _Line:
    t_mean, mean = float(np.mean(t)), float(np.mean(p))
    if len(t) < 3 or np.ptp(t) == 0:
        return _Line(t_mean, mean, 0.0, float(np.var(p)), len(p), 0.0)
    x = t - t_mean
    sxx = float(x @ x)
    slope = float(x @ (p - mean)) / sxx
    residual = p - mean - slope * x
    return _Line(t_mean, mean, slope, float(residual @ residual) / max(1, len(x) - 2), len(x), sxx)


def estimate_tube_resistance(t_s, volume_ml, pressure_kpa, flow_ml_min_given=None,
                             min_change_ml_min: float = 1.0, window_s: float = 1.5,
                             guard_s: float = 0.8, lsb_kpa: float = 0.0,
                             excluded=()) -> TubeEstimate | None:
    """R from each pump rate change (median), with its spread and standard error; None if the
    log has no rate change with settled pressure on both sides. Changes whose windows reach
    into an `excluded` (start, end) span are not read (a frozen counter's, a stall's).

    The flow is `flow_ml_min_given` (a bag's pump status) or reconstructed from the volume
    column. The pressure on each side is a straight line in time over `window_s` (at least 5
    samples) after `guard_s` (at least 3 samples) of relaxation. The lag is read only off
    changes whose pressure step spans at least TAU_MIN_STEP_LSB steps of the readings' grid
    (`lsb_kpa`): on a coarse ADC the samples between the two levels are a count or two, and
    the time constant they imply is noise (an 8-bit log read 0.53 s for 0.17 s)."""
    t = np.asarray(t_s, float)
    p = np.asarray(pressure_kpa, float)
    n = len(t)
    if n < 8:
        return None
    source = "pump status" if flow_ml_min_given is not None else "volume"
    flow = np.asarray(flow_ml_min_given, float) if flow_ml_min_given is not None \
        else reconstructed_flow_ml_min(t, volume_ml)
    period = float(np.median(np.diff(t)))
    if not period > 0:
        return None
    window = max(5, int(round(window_s / period)))
    guard = max(3, int(round(guard_s / period)))
    # Rate changes: where the settled flow on each side differs.
    changes = np.flatnonzero(np.abs(np.diff(flow)) >= min_change_ml_min) + 1
    ratios, errors, taus = [], [], []
    changes_used = []        # (line before, line after, t0, dq) of each change read
    last_used = -1
    i = 0
    while i < len(changes):
        k = int(changes[i])
        # A change smeared over one interval (the meeting interval) has two steps: take both.
        j = i
        while j + 1 < len(changes) and changes[j + 1] - changes[j] <= 1:
            j += 1
        k_end = int(changes[j])
        i = j + 1
        before = slice(max(last_used + 1, k - window), k)
        after = slice(k_end + guard, k_end + guard + window)
        if before.stop - before.start < 5 or after.stop > n:
            continue
        next_change = changes[i] if i < len(changes) else n
        if after.stop > next_change:
            continue
        t_lo, t_hi = t[before.start], t[after.stop - 1]
        if any(t_hi >= a - window_s and t_lo <= b + window_s for a, b in excluded):
            continue
        q_before, q_after = flow[before], flow[after]
        if np.ptp(q_before) > 0.05 * abs(q_after.mean() - q_before.mean()) + 1e-9 or \
                np.ptp(q_after) > 0.05 * abs(q_after.mean() - q_before.mean()) + 1e-9:
            continue
        dq = float(np.mean(q_after) - np.mean(q_before))
        if abs(dq) < min_change_ml_min:
            continue
        t0 = 0.5 * (t[k - 1] + t[k_end])
        line_before, line_after = _fit_line(t[before], p[before]), _fit_line(t[after], p[after])
        p_before, p_after = line_before.at(t0)[0], line_after.at(t0)[0]
        if abs(p_after - p_before) >= TAU_MIN_STEP_LSB * lsb_kpa:
            taus.extend(_relaxation_times(t, p, k, k_end, guard, line_after, p_before, p_after))
        changes_used.append((line_before, line_after, t0, dq))
        last_used = k_end
    if not changes_used:
        return None
    tau = float(np.median(taus)) if taus else 0.0
    # Each side's line is read at t0 + tau, not t0: the cavity follows the pump through the
    # tube's lag, so on either side, settled, the reading is the cavity's curve at the pump's
    # volume of tau earlier plus R q, and the two meet, less R dq, tau after the change. Read
    # at t0 they differ by the cavity's dp/dt times tau as well (R 1 % low for a 12-module
    # stack at 30 mL/min, tau 0.19 s).
    for line_before, line_after, t0, dq in changes_used:
        p_before, se_before = line_before.at(t0 + tau)
        p_after, se_after = line_after.at(t0 + tau)
        ratios.append((p_after - p_before) / dq)
        errors.append(math.hypot(se_before, se_after) / abs(dq))
    ratios = np.array(ratios)
    median = float(np.median(ratios))
    spread = _robust_spread(ratios, median) if len(ratios) > 1 else float(errors[0])
    if len(ratios) >= 3:
        standard_error = max(1.2533 * spread / math.sqrt(len(ratios)),
                             float(np.median(errors)) / math.sqrt(len(ratios)))
    else:
        standard_error = max(float(np.std(ratios)) / math.sqrt(len(ratios)),
                             float(np.sqrt(np.mean(np.square(errors)) / len(ratios))))
    return TubeEstimate(max(median, 0.0), len(ratios), spread, tau, standard_error, source)


def _relaxation_times(t, p, k, k_end, guard, settled_line: _Line, p_before, p_after) -> list[float]:
    """First-order time constants implied by the samples between a change and the settled line
    (the line fitted after the guard).

    The change happened somewhere in (t[k-1], t[k_end]]: take the middle. Only samples that are
    clearly between the two levels (10..90 % of the way) say anything about the time constant."""
    step = p_after - p_before
    if step == 0:
        return []
    t0 = 0.5 * (t[k - 1] + t[k_end])
    taus = []
    for j in range(k_end, k_end + guard):
        settled = settled_line.at(t[j])[0]
        remaining = (settled - p[j]) / step
        if remaining < 0.1:
            break     # relaxed: what follows is noise about the settled line
        if remaining < 0.9 and t[j] > t0:
            taus.append((t[j] - t0) / -np.log(remaining))
    return taus


# The tube's offset has settled this long after the pump started, turned or changed rate
# (five of the slowest tube time constants measured on a rig-like tube, 0.2 s): reversals
# used by the staircase estimate are read after it, over at most REVERSAL_COUNTS counts each
# side, and the snap detector follows a staircase only after it.
TUBE_SETTLE_S = 1.0
REVERSAL_COUNTS = 4


def resistance_from_reversals(t_s, volume_ml, pressure_kpa, flow_ml_min, lsb_kpa: float,
                              settle_s: float = TUBE_SETTLE_S) -> TubeEstimate | None:
    """R from where a coarse ADC's counts are crossed on either side of each pump reversal.

    On a grid of counts far coarser than the noise (an 8-bit converter: 1 kPa a count) the
    pressure step at a rate change is a count or two, and lines fitted to it are off by a
    good part of a count. But the volume at which the reading crosses from one count to the
    next is known to the volume column's grain. Around a reversal (rate q_a, then q_b) the
    cavity follows one curve (no snap lies there: a sweep turns past the last threshold), so
    the same sensor reading b = p_a + R q is crossed at two volumes whose cavity pressures
    differ by R (q_a - q_b): dp/dV (a count over the volume between crossings) times the
    volume between the two crossings. The counts nearest the turn on the way back, once the
    tube has settled, give one value each; the median over all reversals is the estimate,
    its standard error from their spread. None without a reversal that shows it."""
    t = np.asarray(t_s, float)
    v = np.asarray(volume_ml, float)
    p = np.asarray(pressure_kpa, float)
    q = np.asarray(flow_ml_min, float)
    if lsb_kpa <= 0 or len(t) < 8:
        return None
    counts = np.round(p / lsb_kpa).astype(int)
    moving = np.sign(np.where(np.abs(q) < 0.05, 0.0, q))
    values = []
    pumping = np.flatnonzero(moving != 0)
    # A reversal: the pump's last sample one way and its next the other (a pause between
    # them, where the flow is 0, is no matter: the cavity holds its volume).
    for last, first in zip(pumping[:-1], pumping[1:]):
        if moving[last] == moving[first]:
            continue
        # The samples next to the turn carry the interval the rate changed in: skipped.
        before = _steady_side(q, moving, int(last) - 1, -1)
        after = _steady_side(q, moving, int(first) + 1, +1, t, t[first] + settle_s)
        if before is not None and after is not None:
            value = _reversal_resistance(t, v, counts, q, lsb_kpa, before, after)
            if value is not None:
                values.append(value)
    if not values:
        return None
    values = np.array(values)
    median = float(np.median(values))
    spread = _robust_spread(values, median) if len(values) > 1 else 0.0
    # One reversal's value rests on a few counts: its error is about the crossings' grain.
    standard_error = max(spread / math.sqrt(len(values)), 0.02 * median)
    return TubeEstimate(max(median, 0.0), len(values), spread, 0.0, standard_error,
                        method="reversals")


def _steady_side(q, moving, k, step, t=None, not_before_s=None) -> tuple[int, int] | None:
    """(first, last) indices of the samples at one steady rate from k outwards (step -1:
    backwards), the first of them after `not_before_s` when given."""
    n = len(q)
    if not 0 <= k < n:
        return None          # the turn is at the log's end: no side there
    j = k
    while 0 <= j + step < n and moving[j + step] == moving[k] and abs(q[j + step] - q[k]) <= 0.02 * abs(q[k]):
        j += step
    first, last = (j, k) if step < 0 else (k, j)
    if t is not None and not_before_s is not None:
        while first <= last and t[first] < not_before_s:
            first += 1
    return (first, last) if last - first >= 8 else None


def _crossings(v, counts, first, last) -> dict[int, float]:
    """Median volume at which each boundary (between counts c and c+1, keyed c) is crossed
    between indices first and last; only single-count moves."""
    found: dict[int, list[float]] = {}
    for i in range(first, last):
        a, b = counts[i], counts[i + 1]
        if abs(a - b) == 1:
            found.setdefault(min(a, b), []).append(0.5 * (v[i] + v[i + 1]))
    return {c: float(np.median(x)) for c, x in found.items()}


def _reversal_resistance(t, v, counts, q, lsb, before, after) -> float | None:
    """R from one reversal: side b's crossings read against side a's staircase.

    Side a's crossings are its sensor curve s_a(V) = p(V) + R q_a at the boundaries; at the
    volume where side b crossed boundary b, s_a interpolated there less b is R (q_a - q_b).
    The values of the counts nearest the turn (one where the turn spans little more than a
    count) must agree (a snap on side a between them would not let them): else None."""
    side_a = _crossings(v, counts, *before)
    side_b = _crossings(v, counts, *after)
    qa, qb = float(np.median(q[before[0]:before[1] + 1])), float(np.median(q[after[0]:after[1] + 1]))
    if len(side_a) < 2 or not side_b or qa == qb:
        return None
    direction_b = 1 if qb > 0 else -1
    # Side a's curve: boundary pressure against crossing volume, in volume order.
    curve = sorted((volume, (c + 0.5) * lsb) for c, volume in side_a.items())
    volumes = np.array([c[0] for c in curve])
    pressures = np.array([c[1] for c in curve])
    if np.any(np.diff(pressures) <= 0):
        # Not one rising staircase (a snap, noise across counts): keep the part next to the
        # turn (side a's last volumes when it was filling, its first when emptying).
        rising = np.diff(pressures) > 0
        if qa > 0:
            start = len(curve) - 1
            while start > 0 and rising[start - 1]:
                start -= 1
            volumes, pressures = volumes[start:], pressures[start:]
        else:
            end = 0
            while end < len(rising) and rising[end]:
                end += 1
            volumes, pressures = volumes[:end + 1], pressures[:end + 1]
    if len(volumes) < 2:
        return None
    # The counts nearest the turn on the way back, in the order they are crossed after it,
    # where side a's curve reaches.
    nearest = sorted(side_b, key=lambda c: direction_b * c)
    values = []
    for c in nearest:
        volume = side_b[c]
        if volumes[0] <= volume <= volumes[-1]:
            values.append((float(np.interp(volume, volumes, pressures)) - (c + 0.5) * lsb) / (qa - qb))
        if len(values) == REVERSAL_COUNTS:
            break
    if not values:
        return None
    values = np.array(values)
    middle = float(np.median(values))
    if not middle > 0 or np.ptp(values) > 0.25 * middle:
        return None
    return middle


def _robust_spread(values: np.ndarray, median: float) -> float:
    """The median absolute deviation, scaled to a normal's standard deviation."""
    return float(1.4826 * np.median(np.abs(values - median)))
