"""A second, physically unlike generator of rig-like sweep logs (the estimator's "second world").

bench/sweep_generator.py and this file share nothing but the log they write (and the truth
they keep, GeneratedLog). Where that one is a first-order tube in front of a tanh cavity read
by a white-noise sensor, this one is what a lab bench adds on top:

- cavity: another compliance law. Each module's volume change is `C S (1 - exp(-p / S))`
  above 0 (it saturates exponentially towards its structural limit) and
  `-C S log(1 - p / S)` below (it folds flat logarithmically under vacuum), C and the popped
  volume drawn per module; the popped branch is softer by `branch_gain`;
- thresholds: each unit's own, drawn from a normal distribution about the library's mean
  with the library's spread (not uniform);
- tube: second order. Syringe and fittings are a compliance C1 at the pump, the tube a
  resistance R and an inertance L in series, so the flow into the cavity rings after a rate
  change or a snap (damping ratio `zeta`, 0.5-1), and the sensor (at the pump) reads p1;
- pump: a stepper. The plunger moves in whole motor steps of `motor_step_ul` (a lead screw
  and a microstep: 0.05-0.5 uL), so the flow is a train of pulses that the syringe's compliance
  smooths into a ripple; the pump's volume counter reports the commanded volume rounded to
  0.001 mL and may be read at the pump's own poll rate (held between polls);
- sensor: the ASDX's output through a first-order low-pass filter (`sensor_tau_s`: an RC
  before the ADC, or the bridge's averaging) with the noise added before it (so the noise the
  log shows is correlated from sample to sample, as a real filtered stream is), plus an offset
  that drifts slowly (an Ornstein-Uhlenbeck process: temperature), then the ADC (10..90 % of
  its range over +-103.4 kPa), which clips at its ends.

Solved with a fixed internal step of a few milliseconds: backward Euler on the linear tube
(exact enough for a benchmark: the step is a tenth of the fastest time constant), the cavity's
pressure from its volume by Newton at each step, snaps resolved to the step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from bench.sweep_generator import (REST_S, SENSOR_MIN_KPA, SENSOR_SPAN_KPA, GeneratedLog, Leg,
                                   SnapTruth, UnitTruth)


@dataclass(frozen=True)
class RigTube:
    resistance_kpa_per_ml_min: float
    tau_s: float                 # R C1
    zeta: float                  # damping ratio of the tube's ringing
    motor_step_ul: float
    sensor_tau_s: float
    drift_kpa: float             # the offset's stationary sigma
    drift_time_s: float          # ... and its correlation time
    volume_poll_s: float = 0.0   # the pump counter is read this often (0: at every sample)


class _Cavity:
    """Sum of the modules' exponential / logarithmic volume laws, popped units offset."""

    def __init__(self, units: list[UnitTruth], branch_gain: float):
        self.units = units
        self.out = np.zeros(len(units), bool)
        self.c = np.array([u.compliance_ml_per_kpa for u in units])
        self.pop = np.array([u.pop_ml for u in units])
        self.sp = np.array([u.stiff_plus_kpa for u in units])
        self.sm = np.array([u.stiff_minus_kpa for u in units])
        self.gain = branch_gain

    def _branch(self, p: float):
        c = np.where(self.out, self.c * (1.0 + self.gain), self.c)
        if p >= 0:
            s = self.sp
            dv = c * s * -np.expm1(-p / s)
            dc = c * np.exp(-p / s)
        else:
            s = self.sm
            dv = -c * s * np.log1p(-p / s)
            dc = c / (1.0 - p / s)
        dv = dv + np.where(self.out, self.pop, 0.0)
        return float(dv.sum()), float(dc.sum())

    def volume(self, p: float) -> float:
        return self._branch(p)[0]

    def pressure(self, v: float, guess: float) -> float:
        p = guess
        for _ in range(60):
            value, slope = self._branch(p)
            step = (value - v) / slope
            p -= step
            if abs(step) < 1e-9:
                return p
        raise RuntimeError("rig cavity pressure did not converge")


def generate_rig(units: list[UnitTruth], legs: list[Leg], tube: RigTube, *, period_s: float,
                 noise_kpa: float, adc_bits: int | None, seed: int,
                 volume_resolution_ml: float = 0.001, branch_gain: float = 0.04) -> GeneratedLog:
    """A log of the legs on this rig."""
    rng = np.random.default_rng(seed)
    cavity = _Cavity(units, branch_gain)
    r_s = tube.resistance_kpa_per_ml_min * 60.0      # kPa s / mL
    c1 = tube.tau_s / r_s                            # mL / kPa
    omega = 2.0 * tube.zeta / tube.tau_s              # natural frequency of the ringing
    inertance = 1.0 / (omega ** 2 * c1)               # kPa s^2 / mL
    h = min(period_s, tube.tau_s / 10.0, 2.0 * math.pi / omega / 20.0)
    substeps = max(1, math.ceil(period_s / h))
    h = period_s / substeps
    step_ml = tube.motor_step_ul * 1e-3
    state = {"t": 0.0, "cmd": 0.0, "pumped": 0.0, "vc": 0.0, "pa": 0.0, "p1": 0.0, "q": 0.0}
    snaps: list[SnapTruth] = []
    times, pump_volumes, sensor_true, flows = [], [], [], []

    def substep(rate_ml_min: float) -> None:
        s = state
        s["cmd"] += rate_ml_min / 60.0 * h
        # The motor moves in whole steps: what it displaced this step.
        pumped = math.floor(s["cmd"] / step_ml + 1e-9) * step_ml if step_ml > 0 else s["cmd"]
        inflow = (pumped - s["pumped"]) / h
        s["pumped"] = pumped
        # Backward Euler on C1 p1' = Q - q, L q' = p1 - pa - R q.
        q = (inertance * s["q"] / h + s["p1"] + h * inflow / c1 - s["pa"]) / \
            (inertance / h + h / c1 + r_s)
        s["p1"] += h / c1 * (inflow - q)
        s["q"] = q
        s["vc"] += q * h
        before = s["pa"]
        s["pa"] = cavity.pressure(s["vc"], before)
        s["t"] += h
        crossing = _crossing(cavity, units, before, s["pa"])
        if crossing is not None:
            k, threshold = crossing
            direction = "-" if cavity.out[k] else "+"
            cavity.out[k] = not cavity.out[k]
            snaps.append(SnapTruth(s["t"], direction, units[k].delta_mm, k, threshold, s["pa"]))
            # Volume kept, the cavity pressure jumps to the other branch.
            s["pa"] = cavity.pressure(s["vc"], s["pa"])

    def sample(rate_ml_min: float) -> None:
        times.append(state["t"])
        pump_volumes.append(state["cmd"])
        sensor_true.append(state["p1"])
        flows.append(rate_ml_min)

    def run_period(rate_ml_min: float) -> None:
        for _ in range(substeps):
            substep(rate_ml_min)
        sample(rate_ml_min)

    rate = 0.0
    sample(0.0)
    for _ in range(int(round(REST_S / period_s))):
        run_period(0.0)
    for leg in legs:
        rate = leg.rate_ml_min
        start = state["t"]
        while True:
            if leg.duration_s is not None and state["t"] - start >= leg.duration_s - 1e-12:
                break
            if leg.until_kpa is not None and (state["pa"] - leg.until_kpa) * np.sign(rate) >= 0:
                break
            run_period(rate)
    for _ in range(int(round(REST_S / period_s))):
        run_period(0.0)
    t = np.array(times) + rng.uniform(0.0, period_s)
    true = np.array(sensor_true)
    n = len(t)
    # Sensor: noise before a first-order filter, a drifting offset after it.
    a = math.exp(-period_s / tube.sensor_tau_s) if tube.sensor_tau_s > 0 else 0.0
    white = rng.normal(0.0, noise_kpa, n) if noise_kpa > 0 else np.zeros(n)
    raw = true + white
    filtered = np.empty(n)
    acc = raw[0]
    for i in range(n):
        acc = a * acc + (1.0 - a) * raw[i]
        filtered[i] = acc
    if tube.drift_kpa > 0:
        b = math.exp(-period_s / tube.drift_time_s)
        kicks = rng.normal(0.0, tube.drift_kpa * math.sqrt(1.0 - b * b), n)
        drift = np.empty(n)
        d = rng.normal(0.0, tube.drift_kpa)
        for i in range(n):
            d = b * d + kicks[i]
            drift[i] = d
        filtered = filtered + drift - drift[0]     # zeroed to atmosphere at the start
    reading, lsb = filtered, 0.0
    if adc_bits is not None:
        full = (1 << adc_bits) - 1
        counts = np.clip(np.round((0.1 + 0.8 * (filtered - SENSOR_MIN_KPA) / SENSOR_SPAN_KPA) * full),
                         0, full)
        reading = ((counts / full) - 0.1) / 0.8 * SENSOR_SPAN_KPA + SENSOR_MIN_KPA
        lsb = SENSOR_SPAN_KPA / 0.8 / full
    volume = np.array(pump_volumes)
    if tube.volume_poll_s > 0:
        polls = np.floor((t - t[0]) / tube.volume_poll_s)
        first = np.concatenate([[0], np.flatnonzero(np.diff(polls)) + 1])
        volume = volume[first[np.searchsorted(first, np.arange(n), side="right") - 1]]
    if volume_resolution_ml > 0:
        volume = np.round(volume / volume_resolution_ml) * volume_resolution_ml
    final_out: dict[int, int] = {}
    for u, out in zip(units, cavity.out):
        final_out[u.delta_mm] = final_out.get(u.delta_mm, 0) + int(out)
    snaps = [SnapTruth(s.t_s + (t[0] - times[0]), s.direction, s.delta_mm, s.unit,
                       s.threshold_kpa, s.let_go_kpa) for s in snaps]
    return GeneratedLog(t, volume, reading, np.array(flows), snaps, units, final_out,
                        tube.resistance_kpa_per_ml_min, tube.tau_s, lsb, period_s,
                        {"noise_kpa": noise_kpa, "generator": "rig",
                         "sensor_tau_s": tube.sensor_tau_s, "drift_kpa": tube.drift_kpa,
                         "zeta": tube.zeta, "motor_step_ul": tube.motor_step_ul})


def _crossing(cavity: _Cavity, units, p0: float, p1: float):
    """The unit whose threshold the cavity pressure crossed from p0 to p1 (nearest p0)."""
    best = None
    for k, unit in enumerate(units):
        if cavity.out[k]:
            threshold, crossed, distance = unit.minus_kpa, p1 < p0 and p1 <= unit.minus_kpa < p0, \
                p0 - unit.minus_kpa
        else:
            threshold, crossed, distance = unit.plus_kpa, p1 > p0 and p0 < unit.plus_kpa <= p1, \
                unit.plus_kpa - p0
        if crossed and (best is None or distance < best[0]):
            best = (distance, k, threshold)
    return None if best is None else (best[1], best[2])
