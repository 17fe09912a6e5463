"""An independent generator of rig-like sweep logs, for judging the estimator.

Deliberately not the project's simulator (sim_driver): a different formulation, written
from docs/model.md, section 6 and docs/numerics.md only, so that the estimator is not graded on the
model it was tuned with. What it puts in a log:

- cavity: each module's volume is `C S tanh(p / S)` (S the stiffening pressure on that side)
  plus the popped volume when its panel is out, with the compliance C larger by
  `branch_compliance_gain` on the popped branch (a snap changes the slope as well as the
  level); C and the pop volume drawn per module around the library's values;
- thresholds drawn per unit, `threshold_offset_kpa` (uniform) around the library's means;
  optionally units of one group coupled (they let go in the same instant: a defect);
- tube: the flow into the cavity lags the pump's with time constant tau, the sensor reads
  `pa + R q_a`; at a snap the cavity volume is kept, the cavity pressure jumps, the sensor
  pressure stays continuous and relaxes to the new level with tau (the C_t -> 0 limit of the
  two-node model, solved in closed form between events);
- pump: piecewise-constant rates, changed between samples at any time; a leg ends when the
  cavity pressure reaches its set-point; the volume column is the pump's displaced volume
  rounded to `volume_resolution_ml` (what pumps report);
- sensor: Gaussian noise, then an ASDX-like transfer (10..90 % of the ADC's range over
  +-103.4 kPa) quantised to `adc_bits`.

Truth kept per snap: time, direction, group, unit, the unit's own threshold and the cavity
pressure at which it let go (the same, except for a unit dragged along by a coupled partner,
which lets go at the partner's), plus each unit's final state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SENSOR_SPAN_KPA = 206.8   # +-15 psi
SENSOR_MIN_KPA = -103.4
REST_S = 3.0   # at rest before the first leg and after the last


@dataclass(frozen=True)
class UnitTruth:
    delta_mm: int
    plus_kpa: float
    minus_kpa: float
    compliance_ml_per_kpa: float
    pop_ml: float
    stiff_plus_kpa: float
    stiff_minus_kpa: float
    coupled_to: int | None = None     # index of a unit that lets go in the same instant


@dataclass(frozen=True)
class SnapTruth:
    t_s: float
    direction: str
    delta_mm: int
    unit: int
    threshold_kpa: float           # the unit's own threshold
    # The cavity pressure at which it let go: its threshold, or for a unit dragged along by
    # a coupled partner (a defect) the partner's, its own never having been reached.
    let_go_kpa: float


@dataclass
class GeneratedLog:
    t_s: np.ndarray
    volume_ml: np.ndarray          # rounded, as the pump reports it
    pressure_kpa: np.ndarray       # sensor reading (noise, ADC)
    flow_ml_min: np.ndarray        # pump rate in force at each sample (what a status topic says)
    snaps: list[SnapTruth]
    units: list[UnitTruth]
    final_out: dict[int, int]      # delta -> units out at the end
    resistance_kpa_per_ml_min: float
    tau_s: float
    lsb_kpa: float
    period_s: float
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Leg:
    """Pump at `rate_ml_min` (signed) until the cavity pressure reaches `until_kpa` in the
    rate's direction, or for `duration_s` (a pause when the rate is 0)."""

    rate_ml_min: float
    until_kpa: float | None = None
    duration_s: float | None = None


class _Cavity:
    def __init__(self, units: list[UnitTruth], gain: float):
        self.units = units
        self.out = [False] * len(units)
        self.c = [u.compliance_ml_per_kpa for u in units]
        self.pop = [u.pop_ml for u in units]
        self.sp = [u.stiff_plus_kpa for u in units]
        self.sm = [u.stiff_minus_kpa for u in units]
        self.gain = gain

    def _terms(self, p: float):
        for c, pop, sp, sm, out in zip(self.c, self.pop, self.sp, self.sm, self.out):
            yield (c * (1.0 + self.gain) if out else c), (sp if p >= 0 else sm), (pop if out else 0.0)

    def volume(self, p: float) -> float:
        return sum(c * s * math.tanh(p / s) + pop for c, s, pop in self._terms(p))

    def compliance(self, p: float) -> float:
        return sum(c / math.cosh(p / s) ** 2 for c, s, _ in self._terms(p))

    def pressure(self, v: float, guess: float) -> float:
        p = guess
        for _ in range(50):
            f = self.volume(p) - v
            step = f / self.compliance(p)
            p -= step
            if abs(step) < 1e-10:
                return p
        raise RuntimeError("cavity pressure did not converge")


def generate(units: list[UnitTruth], legs: list[Leg], *, resistance_kpa_per_ml_min: float,
             tau_s: float, period_s: float, noise_kpa: float, adc_bits: int | None,
             seed: int, volume_resolution_ml: float = 0.001, branch_compliance_gain: float = 0.05) -> GeneratedLog:
    rng = np.random.default_rng(seed)
    cavity = _Cavity(units, branch_compliance_gain)
    R = resistance_kpa_per_ml_min
    t, vp, vc, qa, pa = 0.0, 0.0, 0.0, 0.0, 0.0     # time, pump volume, cavity volume, flow
    times, vols, sensor, flows = [], [], [], []
    snaps: list[SnapTruth] = []
    phase = rng.uniform(0.0, period_s)   # the pump's clock is not the sensor's

    def advance(dt: float, q: float) -> tuple[float, float, float]:
        """(pump volume, cavity volume, cavity flow) after dt at pump rate q (mL/min)."""
        decay = math.exp(-dt / tau_s) if tau_s > 0 else 0.0
        qs = q / 60.0
        cav = vc + qs * dt + (qa / 60.0 - qs) * tau_s * (1.0 - decay)
        return vp + qs * dt, cav, q + (qa - q) * decay

    def run(duration: float, q: float) -> None:
        """Pump at q for `duration`, snapping every unit whose threshold the cavity crosses."""
        nonlocal t, vp, vc, qa, pa
        remaining = duration
        while remaining > 0:
            nvp, nvc, nqa = advance(remaining, q)
            npa = cavity.pressure(nvc, pa)
            crossing = _first_crossing(cavity, pa, npa)
            if crossing is None:
                vp, vc, qa, pa = nvp, nvc, nqa, npa
                t += remaining
                return
            k, threshold = crossing
            lo, hi = 0.0, remaining        # when in the interval: bisection
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                _, mvc, _ = advance(mid, q)
                if (cavity.pressure(mvc, pa) - threshold) * (npa - pa) >= 0:
                    hi = mid
                else:
                    lo = mid
            vp, vc, qa = advance(hi, q)
            t += hi
            remaining -= hi
            p_before = cavity.pressure(vc, pa)
            p1 = p_before + R * qa
            direction = "-" if cavity.out[k] else "+"
            let_go = [k]
            partner = units[k].coupled_to
            if partner is not None and cavity.out[partner] == cavity.out[k]:
                let_go.append(partner)
            for j in let_go:
                cavity.out[j] = not cavity.out[j]
                snaps.append(SnapTruth(t, direction, units[j].delta_mm, j,
                                       units[j].plus_kpa if direction == "+" else units[j].minus_kpa,
                                       p_before))
            # Cavity volume kept, its pressure jumps; the sensor's stays continuous.
            pa = cavity.pressure(vc, p_before)
            if R > 0:
                qa = (p1 - pa) / R

    def sample(q: float) -> None:
        times.append(t + phase)
        vols.append(vp)
        sensor.append(pa + R * qa)
        flows.append(q)

    rate = 0.0
    sample(rate)
    for _ in range(int(round(REST_S / period_s))):   # logging starts before the pump does
        run(period_s, 0.0)
        sample(0.0)
    for leg in legs:
        previous, rate = rate, leg.rate_ml_min
        # The pump switches somewhere between two samples, not on one.
        switch = rng.uniform(0.0, period_s)
        run(switch, previous)
        run(period_s - switch, rate)
        sample(rate)
        start = t
        while True:
            if leg.duration_s is not None and t - start >= leg.duration_s - 1e-12:
                break
            if leg.until_kpa is not None and (pa - leg.until_kpa) * np.sign(rate) >= 0:
                break
            run(period_s, rate)
            sample(rate)
    # Stop, and a rest so the tail is settled.
    switch = rng.uniform(0.0, period_s)
    run(switch, rate)
    run(period_s - switch, 0.0)
    sample(0.0)
    for _ in range(int(round(REST_S / period_s))):
        run(period_s, 0.0)
        sample(0.0)
    t_arr = np.array(times)
    true_sensor = np.array(sensor)
    reading = true_sensor + rng.normal(0.0, noise_kpa, len(true_sensor)) if noise_kpa > 0 else true_sensor
    lsb = 0.0
    if adc_bits is not None:
        full = (1 << adc_bits) - 1
        counts = np.round((0.1 + 0.8 * (reading - SENSOR_MIN_KPA) / SENSOR_SPAN_KPA) * full)
        reading = ((counts / full) - 0.1) / 0.8 * SENSOR_SPAN_KPA + SENSOR_MIN_KPA
        lsb = SENSOR_SPAN_KPA / 0.8 / full
    volume = np.round(np.array(vols) / volume_resolution_ml) * volume_resolution_ml \
        if volume_resolution_ml > 0 else np.array(vols)
    final_out: dict[int, int] = {}
    for u, out in zip(units, cavity.out):
        final_out[u.delta_mm] = final_out.get(u.delta_mm, 0) + int(out)
    return GeneratedLog(t_arr, volume, reading, np.array(flows), snaps, units, final_out,
                        R, tau_s, lsb, period_s, {"noise_kpa": noise_kpa})


def _first_crossing(cavity: _Cavity, p0: float, p1: float) -> tuple[int, float] | None:
    """The unit whose threshold lies between p0 and p1 (in the direction of travel) nearest p0."""
    best = None
    for k, unit in enumerate(cavity.units):
        threshold = unit.minus_kpa if cavity.out[k] else unit.plus_kpa
        if not cavity.out[k] and p1 > p0 and p0 < threshold <= p1:
            distance = threshold - p0
        elif cavity.out[k] and p1 < p0 and p1 <= threshold < p0:
            distance = p0 - threshold
        else:
            continue
        if best is None or distance < best[0]:
            best = (distance, k, threshold)
    return None if best is None else (best[1], best[2])
