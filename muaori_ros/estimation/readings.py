"""The readings' model: what one pressure reading says about the cavity's pressure-volume curve.

A reading is the pump-side sensor's pressure `p1 = pa + R q_f` (the cavity's pressure plus the
tube's offset, the pump flow `q_f` seen through the tube's lag), plus noise, then quantised by
the ADC (one count is an interval of pressures, not a value) and censored at the sensor's
range (a reading at a rail says only "at least this"), or missing (a gap in the log). This
module holds the pieces of that model the detector uses:

- `NoiseScales`: the noise at the scale a test averages over. A 1 kHz sensor behind a
  low-pass filter, a stepper pump's ripple, a drifting offset: none of them is white, and the
  variance of a window's mean is not sigma^2 / n. Second differences of block means of m
  samples (which cancel the sweep's slope) give, per block size, the variance per sample that
  a mean over such blocks carries (an Allan-type estimate, trimmed against the few blocks a
  snap or a rate change spoils).
- `quantisation_variance`: what an ADC's grid adds to a window's mean: where the noise is
  far below a count the readings are a staircase whose mean over a window is off by up to
  half a count, however many samples it holds, unless the window spans several counts.
- `interval_log_likelihood_ratio`: the exact test on quantised readings, each an interval of
  one count with Gaussian noise inside (an ordered-probit fit of a line in volume, with and
  without a step): what a staircase step of one count is checked against before it is
  taken for a snap.
- `estimate_lsb`: the grid the readings sit on.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from scipy.special import log_ndtr

# Block sizes (samples) the noise is estimated at, and the recent block second differences
# kept for each (robust: median of their absolute values).
SCALES = (1, 4, 16, 64, 256)
KEPT = 255
# Below this many second differences a scale's estimate is not trusted (the finer one is used).
MIN_KEPT = 12
# The estimate is refreshed once this many samples (the noise moves slowly).
REFRESH = 64
# The lowest 90 % of |N(0, 1)| have an RMS of 0.7893: divide by it to undo the trimming.
TRIM_KEEP = 0.9
TRIM_RMS = 0.7893
# A scale not yet estimated is taken as the finer one times the ratio the last two estimated
# scales showed (correlated noise grows with the scale), at most this.
MAX_SCALE_RATIO = 2.0
# The noise inside a count, as a fraction of the count, is never taken below this: a perfect
# staircase would pin the line's crossings to zero width, which no real sensor does.
MIN_NOISE_LSB = 0.1


class NoiseScales:
    """Streaming estimate of the noise per sample that a mean over m samples carries."""

    def __init__(self) -> None:
        # Per scale: the latest two block means, and the partial block of the next (each
        # scale's blocks are made of the finer scale's: SCALES grow by a factor of 4).
        self._means: list[deque] = [deque(maxlen=2) for _ in SCALES]
        self._partial = [[0.0, 0] for _ in SCALES]
        self._d2: list[deque] = [deque(maxlen=KEPT) for _ in SCALES]
        self._cache: np.ndarray | None = None
        self._since = 0

    def push(self, value: float) -> None:
        self._since += 1
        if self._since >= REFRESH or (self._cache is None and len(self._d2[0]) >= MIN_KEPT):
            self._since = 0
            self._cache = None
        self._add(0, value)

    def _add(self, i: int, mean: float) -> None:
        means = self._means[i]
        if len(means) == 2:
            self._d2[i].append(abs(means[0] - 2.0 * means[1] + mean))
        means.append(mean)
        if i + 1 < len(SCALES):
            partial = self._partial[i + 1]
            partial[0] += mean
            partial[1] += 1
            if partial[1] == SCALES[i + 1] // SCALES[i]:
                block = partial[0] / partial[1]
                partial[0], partial[1] = 0.0, 0
                self._add(i + 1, block)

    def restart(self, forget_samples: int = 0) -> None:
        """The stream is interrupted (a gap, a reversal): block means do not run across it.
        After a snap, the second differences of the latest `forget_samples` (which straddle
        it) are dropped too: a step is not noise."""
        for i, m in enumerate(SCALES):
            self._partial[i] = [0.0, 0]
            self._means[i].clear()
            if forget_samples:
                for _ in range(min(len(self._d2[i]), forget_samples // m + 2)):
                    self._d2[i].pop()
        if forget_samples:
            self._cache = None

    def sigmas(self) -> np.ndarray | None:
        """Per scale, the noise per sample of a mean over that many samples (kPa); None until
        the finest scale has enough. A scale without enough blocks yet takes the finer one's."""
        if self._cache is not None:
            return self._cache
        if len(self._d2[0]) < MIN_KEPT:
            return None
        out = np.empty(len(SCALES))
        previous, ratio = 0.0, 1.0
        for i, m in enumerate(SCALES):
            kept = self._d2[i]
            if len(kept) < MIN_KEPT:
                previous *= ratio
            else:
                # A second difference of means of m samples of white noise: sd sqrt(6 / m)
                # sigma. The RMS of the lowest TRIM_KEEP of them, not their median: on an ADC's
                # grid most second differences are 0 and the median says nothing.
                d = np.sort(np.fromiter(kept, float))[:max(1, int(TRIM_KEEP * len(kept)))]
                rms = math.sqrt(float(d @ d) / len(d)) / TRIM_RMS
                estimate = max(previous, rms / math.sqrt(6.0 / m))
                ratio = min(max(estimate / previous, 1.0), MAX_SCALE_RATIO) if previous > 0 else 1.0
                previous = estimate
            out[i] = previous
        self._cache = out
        return out


def sigma_for_windows(sigmas: np.ndarray, n: np.ndarray) -> np.ndarray:
    """The noise per sample for a mean over n samples: the largest block size within n (its
    blocks are means over as many samples as the window's, or fewer)."""
    index = np.searchsorted(np.asarray(SCALES), np.maximum(n, 1), side="right") - 1
    return sigmas[np.clip(index, 0, len(SCALES) - 1)]


def quantisation_variance(lsb: float, sigma_inside: float, counts_spanned: np.ndarray) -> np.ndarray:
    """Variance a grid of `lsb` adds to a window's mean: lsb^2 / 12 for a window on one count,
    less as it spans more counts (its errors cancel over whole counts), and damped by the noise
    inside a count (which dithers the grid away)."""
    if lsb <= 0:
        return np.zeros_like(counts_spanned, dtype=float)
    dither = math.exp(-2.0 * math.pi ** 2 * (sigma_inside / lsb) ** 2)
    return lsb * lsb / 12.0 * dither / np.maximum(counts_spanned, 1.0) ** 2


def noise_inside_count(sigma_observed: float, lsb: float) -> float:
    """The noise before quantisation, from the noise seen on the grid (which adds lsb^2/12)."""
    if lsb <= 0:
        return sigma_observed
    inside = math.sqrt(max(sigma_observed ** 2 - lsb * lsb / 12.0, 0.0))
    return max(inside, MIN_NOISE_LSB * lsb)


def _interval_fit(X: np.ndarray, lo: np.ndarray, hi: np.ndarray, sigma: float,
                  beta: np.ndarray) -> tuple[float, np.ndarray]:
    """Maximum log-likelihood of readings known only to intervals [lo, hi] (kPa; inf for a
    censored end) for a mean X beta with Gaussian noise sigma: Newton on the concave
    ordered-probit log-likelihood from `beta`, halving a step that does not improve it."""
    def value_at(b):
        mu = X @ b
        return float(np.sum(_log_interval((lo - mu) / sigma, (hi - mu) / sigma)))

    best = value_at(beta)
    for _ in range(30):
        mu = X @ beta
        a, b = (lo - mu) / sigma, (hi - mu) / sigma
        log_p = _log_interval(a, b)
        # phi(x) / P in log space: a reading far outside its interval does not underflow.
        ra, rb = _phi_over(a, log_p), _phi_over(b, log_p)
        g = (ra - rb) / sigma
        curvature = (_finite(a) * ra - _finite(b) * rb) / (sigma * sigma) - g * g
        hessian = X.T @ (X * curvature[:, None])
        try:
            step = np.linalg.solve(hessian - 1e-9 * np.eye(len(beta)), X.T @ g)
        except np.linalg.LinAlgError:
            break
        for _ in range(8):
            trial = beta - step
            value = value_at(trial)
            if value >= best:
                break
            step = 0.5 * step
        else:
            break
        improved = value - best
        beta, best = trial, value
        if improved < 1e-7:
            break
    return best, beta


def _finite(x: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(x), x, 0.0)


def _phi_over(x: np.ndarray, log_p: np.ndarray) -> np.ndarray:
    """phi(x) / P from log P; 0 at an infinite end."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.exp(-0.5 * x * x - 0.5 * math.log(2.0 * math.pi) - log_p)
    return np.where(np.isfinite(x), out, 0.0)


def _log_interval(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """log(Phi(b) - Phi(a)) for a < b, accurate in either tail."""
    upper = a > 0        # both in the upper tail: use the mirrored form
    lo = np.where(upper, -b, a)
    hi = np.where(upper, -a, b)
    log_hi = log_ndtr(hi)
    with np.errstate(divide="ignore", invalid="ignore"):
        gap = np.minimum(log_ndtr(lo) - log_hi, 0.0)
        return log_hi + np.log(-np.expm1(gap) + 1e-300)


def interval_log_likelihood_ratio(volume: np.ndarray, reading: np.ndarray, flow: np.ndarray,
                                  position: int, lsb: float, sigma: float, resistance: float,
                                  censored_above: float = math.inf) -> tuple[float, float]:
    """(2 log likelihood ratio, step) of a step at `position` against none, for readings on
    a grid of `lsb` (each the interval of its count), the cavity a line in volume on either
    side plus the tube's offset `resistance` times the flow. Readings at or above
    `censored_above` say only that the pressure was at least there."""
    half = 0.5 * lsb
    offset = resistance * flow
    lo = reading - half - offset
    hi = np.where(reading >= censored_above, math.inf, reading + half) - offset
    n = len(reading)
    x = volume - volume.mean()
    after = (np.arange(n) >= position).astype(float)
    X0 = np.column_stack([np.ones(n), x])
    X1 = np.column_stack([np.ones(n), x, after])
    y = reading - offset
    start0 = np.linalg.lstsq(X0, y, rcond=None)[0]
    start1 = np.linalg.lstsq(X1, y, rcond=None)[0]
    null, _ = _interval_fit(X0, lo, hi, sigma, start0)
    alternative, beta = _interval_fit(X1, lo, hi, sigma, start1)
    return max(0.0, 2.0 * (alternative - null)), float(beta[2])


def estimate_lsb(pressure_kpa, tolerance: float = 1e-6) -> float:
    """The quantisation step of readings that sit on a grid (an ADC's), else 0."""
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
