"""Tube resistance from a log: the pressure step at the sensor when the pump rate changes.

The sensor on the pump side reads `p1 = pa + R q` (NUMERICS.md): when the pump rate steps by
`dq`, the reading steps by `R dq` while the cavity pressure stays continuous. Each rate change
in a log is one measurement of R; the median over them ignores the odd change that coincides
with a snap. The snap detector and the calibration need R to remove the flow-dependent offset.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import units


@dataclass(frozen=True)
class TubeEstimate:
    resistance_kpa_per_ml_min: float
    n_changes: int
    spread_kpa_per_ml_min: float
    tau_s: float = 0.0          # tube time constant from the relaxation after each change


def _line_at(t: np.ndarray, p: np.ndarray, t0: float) -> float:
    if len(t) < 2 or np.ptp(t) == 0:
        return float(np.mean(p))
    slope, intercept = np.polyfit(t - t0, p, 1)
    return float(intercept)


def flow_ml_min(t_s: np.ndarray, volume_ml: np.ndarray) -> np.ndarray:
    """Pump flow over each sample interval (mL/min); the first sample gets the second's."""
    t_s, volume_ml = np.asarray(t_s, float), np.asarray(volume_ml, float)
    flow = np.empty_like(t_s)
    flow[1:] = units.flow_ml_min(np.diff(volume_ml), np.diff(t_s))
    flow[0] = flow[1] if len(flow) > 1 else 0.0
    return flow


def estimate_tube_resistance(t_s, volume_ml, pressure_kpa, window: int = 40, guard: int = 20,
                             min_change_ml_min: float = 1.0) -> TubeEstimate | None:
    """Median of (pressure step / flow step) over the log's rate changes; None if there are none.

    A rate change is a sample where the flow moves by more than `min_change_ml_min` and stays
    there for `window + guard` samples; the pressure on each side is a straight line in time
    over `window` samples (after `guard` samples of tube relaxation), extrapolated to the change.
    """
    t = np.asarray(t_s, float)
    p = np.asarray(pressure_kpa, float)
    flow = flow_ml_min(t, volume_ml)
    ratios, taus = [], []
    n = len(t)
    k = window + 1
    while k < n - window - guard - 1:
        change = flow[k] - flow[k - 1]
        if abs(change) < min_change_ml_min:
            k += 1
            continue
        before_flow = flow[k - window:k]
        # The backward difference smears a change over one sample: take the settled flow.
        after_flow = flow[k + guard:k + guard + window]
        if np.ptp(before_flow) > 0.05 * abs(change) or np.ptp(after_flow) > 0.05 * abs(change):
            k += 1
            continue
        dq = float(np.mean(after_flow) - np.mean(before_flow))
        if abs(dq) < min_change_ml_min:
            k += 1
            continue
        t0 = t[k - 1]
        p_before = _line_at(t[k - window:k], p[k - window:k], t0)
        p_after = _line_at(t[k + guard:k + guard + window], p[k + guard:k + guard + window], t0)
        ratios.append((p_after - p_before) / dq)
        taus.extend(_relaxation_times(t, p, k, guard, window, p_before, p_after))
        k += guard + window
    if not ratios:
        return None
    ratios = np.array(ratios)
    median = float(np.median(ratios))
    spread = float(1.4826 * np.median(np.abs(ratios - median)))
    return TubeEstimate(max(median, 0.0), len(ratios), spread,
                        float(np.median(taus)) if taus else 0.0)


def _relaxation_times(t, p, k, guard, window, p_before, p_after) -> list[float]:
    """First-order time constants implied by the samples between a change and the settled line.

    The change happened somewhere in (t[k-1], t[k]]: take the middle. Only samples that are
    clearly between the two levels (5..95 % of the way) say anything about the time constant."""
    step = p_after - p_before
    if step == 0:
        return []
    after = slice(k + guard, k + guard + window)
    slope, intercept = np.polyfit(t[after] - t[k - 1], p[after], 1)
    t0 = 0.5 * (t[k - 1] + t[k])
    taus = []
    for j in range(k, k + guard):
        settled = intercept + slope * (t[j] - t[k - 1])
        remaining = (settled - p[j]) / step
        if 0.05 < remaining < 0.95:
            taus.append((t[j] - t0) / -np.log(remaining))
    return taus
