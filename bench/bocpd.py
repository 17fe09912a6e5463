"""Bayesian online change-point detection (Adams and MacKay, 2007): a baseline for the bench only.

A short implementation, because no maintained PyPI package runs it with a regression model:
each run (the points since the last change) is a Bayesian line y = a + b x with known noise
sigma and a Gaussian prior on (a, b) centred on the whole stretch's least-squares line; a
constant hazard. The run-length posterior is carried forward point by point (truncated at
MAX_RUN runs); the change points are the starts of the runs that the most probable run length
points back to for at least SUPPORT points in a row.
"""
from __future__ import annotations

import numpy as np

HAZARD = 1.0 / 1000.0     # prior probability of a change at each point
MAX_RUN = 600             # run lengths kept
SUPPORT = 3               # points a change must be the MAP run's start for
PRIOR_LEVEL_KPA = 5.0     # prior sd of a run's intercept about the stretch's line
PRIOR_SLOPE_FRACTION = 0.5   # ... and of its slope, as a fraction of the stretch's slope


def change_points(x: np.ndarray, y: np.ndarray, sigma: float) -> list[int]:
    """Indices where a new run begins (first point after the change)."""
    n = len(y)
    if n < 4:
        return []
    xc = x - x.mean()
    slope, level = np.polyfit(xc, y, 1)
    prior_mean = np.array([level, slope])
    prior_precision = np.diag([1.0 / PRIOR_LEVEL_KPA ** 2,
                               1.0 / max(abs(slope) * PRIOR_SLOPE_FRACTION, 1e-6) ** 2])
    # Per run: the precision matrix and precision-weighted mean of (a, b), as sums.
    precision = prior_precision[None].copy()
    weighted = (prior_precision @ prior_mean)[None].copy()
    log_run = np.array([0.0])
    starts = []
    s2 = sigma * sigma
    for t in range(n):
        phi = np.array([1.0, xc[t]])
        cov = np.linalg.inv(precision)
        mean = np.einsum("rij,rj->ri", cov, weighted)
        predicted = mean @ phi
        variance = s2 + np.einsum("i,rij,j->r", phi, cov, phi)
        log_pred = -0.5 * ((y[t] - predicted) ** 2 / variance + np.log(2 * np.pi * variance))
        growth = log_run + log_pred + np.log1p(-HAZARD)
        change = np.logaddexp.reduce(log_run + log_pred) + np.log(HAZARD)
        log_run = np.concatenate([[change], growth])
        log_run -= np.logaddexp.reduce(log_run)
        outer = np.outer(phi, phi) / s2
        precision = np.concatenate([prior_precision[None], precision + outer])
        weighted = np.concatenate([(prior_precision @ prior_mean)[None], weighted + phi * y[t] / s2])
        if len(log_run) > MAX_RUN:
            log_run, precision, weighted = log_run[:MAX_RUN], precision[:MAX_RUN], weighted[:MAX_RUN]
        starts.append(t - int(np.argmax(log_run)) + 1)
    found, run = [], 1
    for k in range(1, n):
        run = run + 1 if starts[k] == starts[k - 1] else 1
        if run == SUPPORT and 0 < starts[k] < n and (not found or starts[k] - found[-1] > 2):
            found.append(starts[k])
    return found
