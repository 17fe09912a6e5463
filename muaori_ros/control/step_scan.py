"""Steps scanned over a whole stretch of a sweep: a pair seconds apart, or the snaps a sweep
should hold and the detector did not report.

The stretch is fitted with one curve in volume, a residual resistance on the flow (with its
prior), and steps that relax with the tube's time constant (the sensor sees a snap through
the tube's lag).

- `best_pair`: two units of a long stack whose thresholds lie close let go a few seconds
  apart (the first drops the pressure, the sweep climbs back, the second goes). Seen through
  the long scale's moving windows the pair is one step of about their sum, placed between
  them. Does a second step explain what the first leaves? The best position of a second
  step with the first held, then the first again with the second held.
- `best_step`: where one step lies (the long scale's moving windows say there is one, not
  to the sample where).
- `best_steps`: the best `count` further steps, one at a time, with the snaps already known
  held: what the estimator asks of a finished sweep where the belief says units must have
  snapped and no event showed them (estimator.py).

Every candidate position of a step is scored at once: adding one column to a least-squares
fit changes its residual by `(u'e)^2 / (u'u - u'A M^-1 A'u)`, and for a relaxing step `u`
starting at sample c all the sums over samples after c come from reverse cumulative sums
and one first-order recursion (`_decayed_tail_sums`, in blocks of numpy sums), so a scan
over n positions costs O(n) whatever the stretch's length.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Smallest weight a^k within one block of _decayed_tail_sums (far from underflow).
_BLOCK_WEIGHT_FLOOR = 1e-100
# Highest degree of best_steps' curve in volume: a cubic holds over a group's threshold range.
CURVE_DEGREES = 3


@dataclass(frozen=True)
class StepFit:
    position: int       # index of the first sample after the step
    step: float         # kPa, after - before
    sd: float           # its standard deviation
    signed_z: float     # step / sd, signed against the sweep (positive: a snap)


def best_step(volume, pressure, flow, *, period_s: float, tau_s: float, sigma: float,
              direction: int, prior_sd: float, first: int, last: int, centre: int,
              segments: list[int] = ()) -> StepFit | None:
    """The best single step in [first, last) of the stretch (arrays and `segments` as for
    best_pair, the curve's volume taken from `centre`): where a step relaxing with the
    tube's lag explains the stretch best. None where no position is allowed."""
    if len(pressure) < 8 or last <= first:
        return None
    base, ridge = _curve(volume, flow, centre, segments, 2, sigma, prior_sd)
    return _scan(base, ridge, np.asarray(pressure, float), [], _lag_factor(period_s, tau_s),
                 sigma, direction, first, last, (0, -1))[1]


def best_pair(volume, pressure, flow, *, period_s: float, tau_s: float, sigma: float,
              direction: int, prior_sd: float, first: int, last: int,
              min_separation: int, start: int, segments: list[int] = ()
              ) -> tuple[StepFit, StepFit] | None:
    """The best two steps in [first, last) of the stretch (arrays of one sweep's samples:
    volume mL, flow-compensated pressure kPa, filtered flow mL/min), starting from a step at
    `start`; None where the stretch is too short. `prior_sd` is the residual resistance's
    prior (0: no flow term). The arrays may begin with earlier segments of the sweep (between
    its earlier snaps), `segments` giving where each of them and then the stretch begins:
    the curve runs through them, an intercept each, which pins its slope and bend; positions
    are indices into the arrays. The steps come back in order, each scored with the other
    held."""
    n = len(pressure)
    if n < 8 or last - first < 2 * min_separation:
        return None
    base, ridge = _curve(volume, flow, start, segments, 2, sigma, prior_sd)
    y = np.asarray(pressure, float)
    a = _lag_factor(period_s, tau_s)
    c1 = start
    for _ in range(2):
        held = _relaxing_step(n, c1, a)
        c2, fit2 = _scan(base, ridge, y, held, a, sigma, direction, first, last,
                         exclude=(c1 - min_separation, c1 + min_separation))
        if fit2 is None:
            return None
        c1, fit1 = _scan(base, ridge, y, _relaxing_step(n, c2, a), a, sigma, direction, first,
                         last, exclude=(c2 - min_separation, c2 + min_separation))
        if fit1 is None:
            return None
    fit2 = _scan(base, ridge, y, _relaxing_step(n, c1, a), a, sigma, direction, c2, c2 + 1,
                 exclude=(0, -1))[1]
    if fit2 is None:
        return None
    return (fit1, fit2) if fit1.position < fit2.position else (fit2, fit1)


def best_steps(volume, pressure, flow, *, period_s: float, tau_s: float, sigma: float,
               direction: int, prior_sd: float, held: list[int], count: int, first: int,
               last: int, min_separation: int) -> list[StepFit]:
    """Up to `count` steps in [first, last) of the stretch (arrays as for best_pair), each the
    best against the sweep with the steps at `held` (known snaps) and those found before it
    fitted alongside, at least `min_separation` samples from all of them. The curve is a
    polynomial in volume of the degree (1 to CURVE_DEGREES) that the stretch asks for with
    those steps in it (_criterion): the stretch may span a group's whole threshold
    range, over which a cavity's stiffening may bend it or not. Each comes back scored with
    every other step held; the caller decides which pass."""
    n = len(pressure)
    if n < 8 or last - first < min_separation:
        return []
    y = np.asarray(pressure, float)
    a = _lag_factor(period_s, tau_s)
    searches = []
    for base, ridge in _candidate_curves(volume, flow, n, sigma, prior_sd):
        found: list[int] = []
        for _ in range(count):
            steps = list(held) + found
            position, fit = _scan(base, ridge, y, [_relaxing_step(n, c, a) for c in steps], a,
                                  sigma, direction, first, last,
                                  [(c - min_separation, c + min_separation) for c in steps] or [(0, -1)])
            if fit is None:
                break
            found.append(position)
        searches.append((base, ridge, found))
    base, ridge, found = min(searches, key=lambda s: _criterion(
        s[0], s[1], y, [_relaxing_step(n, c, a) for c in list(held) + s[2]], sigma))
    fits = [_fit_at(base, ridge, y, a, sigma, direction, position,
                    list(held) + found[:k] + found[k + 1:]) for k, position in enumerate(found)]
    return sorted((f for f in fits if f is not None), key=lambda f: f.position)


def steps_at(volume, pressure, flow, *, period_s: float, tau_s: float, sigma: float,
             direction: int, prior_sd: float, positions: list[int]) -> list[StepFit | None]:
    """Each step at `positions` scored with all the others fitted alongside, on the curve
    best_steps would choose with those steps: how well the stretch shows steps whose places
    are known (the estimator bench's oracle: what a detector told every snap's time could
    make of each)."""
    n = len(pressure)
    y = np.asarray(pressure, float)
    a = _lag_factor(period_s, tau_s)
    steps = [_relaxing_step(n, c, a) for c in positions]
    base, ridge = min(_candidate_curves(volume, flow, n, sigma, prior_sd),
                      key=lambda c: _criterion(c[0], c[1], y, steps, sigma))
    return [_fit_at(base, ridge, y, a, sigma, direction, c, positions[:k] + positions[k + 1:])
            for k, c in enumerate(positions)]


def _candidate_curves(volume, flow, n: int, sigma: float, prior_sd: float) -> list:
    """best_steps' curves, degree 1 to CURVE_DEGREES, each from the stretch's middle."""
    return [_curve(volume, flow, n // 2, (), degree, sigma, prior_sd)
            for degree in range(1, CURVE_DEGREES + 1)]


def _criterion(base, ridge, y, steps, sigma) -> float:
    """Bayesian information criterion of the curve `base` with `steps` fitted alongside, the
    noise's sigma known: the residual's chi-square plus log(n) per column. A higher degree
    must buy its column's worth of fit."""
    fitted = _least_squares(base, ridge, y, list(steps))
    if fitted is None:
        return math.inf
    A, _, e = fitted
    return float(e @ e) / sigma ** 2 + A.shape[1] * math.log(len(y))


def _least_squares(base, ridge, y, held):
    """(design matrix, its ridged normal matrix, residual) of `y` on the base columns and the
    `held` steps; None where the normal matrix is singular."""
    A = np.column_stack([base] + held)
    M = A.T @ A + np.diag(list(ridge) + [0.0] * len(held))
    try:
        beta = np.linalg.solve(M, A.T @ y)
    except np.linalg.LinAlgError:
        return None
    return A, M, y - A @ beta


def _fit_at(base, ridge, y, a, sigma, direction, position, others) -> StepFit | None:
    n = len(y)
    return _scan(base, ridge, y, [_relaxing_step(n, c, a) for c in others], a, sigma,
                 direction, position, position + 1, [(0, -1)])[1]


def _curve(volume, flow, centre: int, segments, degree: int, sigma: float, prior_sd: float):
    """Columns of the curve (an intercept per segment, powers of the volume from `centre` up
    to `degree`, the flow where it varies) and their ridge terms (the flow's prior)."""
    v = np.asarray(volume, float)
    n = len(v)
    span = float(np.ptp(v)) or 1.0
    x = (v - v[centre]) / span
    bounds = list(segments) + [n] if segments else [0, n]
    columns = []
    for k0, k1 in zip(bounds[:-1], bounds[1:]):
        own = np.zeros(n)
        own[k0:k1] = 1.0
        columns.append(own)
    columns += [x ** k for k in range(1, degree + 1)]
    ridge = [0.0] * len(columns)
    q = np.asarray(flow, float)
    if prior_sd > 0 and np.ptp(q) > 0:
        columns.append(q - q.mean())
        ridge.append((sigma / prior_sd) ** 2)
    return np.column_stack(columns), ridge


def _lag_factor(period_s: float, tau_s: float) -> float:
    """The tube's lag per sample, exp(-period / tau); 0 for no lag."""
    return math.exp(-period_s / tau_s) if tau_s > 0 and period_s > 0 else 0.0


def _decayed_tail_sums(values: np.ndarray, a: float) -> np.ndarray:
    """g[c] = sum over j >= c of a^(j - c) values[j] (rows), for 0 < a < 1: the recursion
    g[c] = values[c] + a g[c + 1], as reverse cumulative sums of values weighted by a^(j - s)
    within blocks short enough that no weight underflows, carried from block to block."""
    n = len(values)
    out = np.empty_like(values, dtype=float)
    block = max(1, int(math.log(_BLOCK_WEIGHT_FLOOR) / math.log(a))) if a < 1 else n
    carry = np.zeros(values.shape[1:])
    for end in range(n, 0, -block):
        start = max(0, end - block)
        weights = a ** np.arange(end - start, dtype=float)
        shape = (-1,) + (1,) * (values.ndim - 1)
        weighted = values[start:end] * weights.reshape(shape)
        sums = np.cumsum(weighted[::-1], axis=0)[::-1] / weights.reshape(shape)
        # ... plus what lies past the block, a^(end - c) times the carry at `end`.
        out[start:end] = sums + carry * (a ** (end - start - np.arange(end - start))).reshape(shape)
        carry = out[start]
    return out


def _relaxing_step(n: int, c: int, a: float) -> np.ndarray:
    """A unit step at sample c seen through the tube's lag: 1 - a^(k + 1/2), k samples on."""
    u = np.zeros(n)
    k = np.arange(n - c, dtype=float)
    u[c:] = 1.0 - a ** (k + 0.5) if a > 0 else 1.0
    return u


def _scan(base, ridge, y, held, a, sigma, direction, first, last, exclude):
    """(position, StepFit) of the best step in [first, last) outside `exclude` (an open
    interval, or a list of them), with the base columns and `held` (a step already in the
    model, or a list of them) fitted alongside."""
    held = [held] if isinstance(held, np.ndarray) else list(held)
    fitted = _least_squares(base, ridge, y, held)
    if fitted is None:
        return None, None
    A, M, e = fitted
    try:
        m_inv = np.linalg.inv(M)
    except np.linalg.LinAlgError:
        return None, None
    stacked = np.column_stack([e, A])
    tail = np.cumsum(stacked[::-1], axis=0)[::-1]
    if a > 0:
        ut = tail - math.sqrt(a) * _decayed_tail_sums(stacked, a)
    else:
        ut = tail
    m = len(y) - np.arange(len(y), dtype=float)   # samples from c to the end
    b = math.sqrt(a)
    if a > 0:
        uu = m - 2.0 * b * (1.0 - a ** m) / (1.0 - a) + a * (1.0 - a ** (2.0 * m)) / (1.0 - a * a)
    else:
        uu = m
    ue, au = ut[:, 0], ut[:, 1:]
    den = uu - np.einsum("ij,jk,ik->i", au, m_inv, au)
    candidates = np.arange(len(y))
    allowed = (candidates >= first) & (candidates < last) & (den > 1e-9)
    for lo, hi in [exclude] if np.ndim(exclude[0]) == 0 else exclude:
        allowed &= ~((candidates > lo) & (candidates < hi))
    if not np.any(allowed):
        return None, None
    step = np.where(allowed, ue / np.where(allowed, den, 1.0), 0.0)
    sd = sigma / np.sqrt(np.where(allowed, den, 1.0))
    z = np.where(allowed, -direction * step / sd, -np.inf)
    best = int(np.argmax(z))
    return best, StepFit(best, float(step[best]), float(sd[best]), float(z[best]))
