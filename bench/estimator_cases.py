"""The estimator's test matrix: one case per situation a rig puts in a log, drawn from either
generator (bench/sweep_generator.py, "sweep"; bench/rig_generator.py, "rig").

A case says what the log holds (design, ADC, sample rates, pump program, noise) and which
fault of the log itself it carries (a sensor clipped at a rail, a gap with a snap in it, a pump
counter frozen while the flow goes on). The same case drawn from the two generators gives two
physically unlike logs of the same situation. bench/estimator.py scores every case on both;
the estimator tests draw a few short logs from them.

Seeds: each case's logs come from seeds `offset .. offset + seeds - 1`; the estimator was
developed on offset 0 (TUNING_SEEDS) and scored at the end on HELD_OUT_SEEDS, which nothing
was looked at on before.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from bench.rig_generator import RigTube, generate_rig
from bench.sweep_generator import (SENSOR_MIN_KPA, SENSOR_SPAN_KPA, GeneratedLog, Leg, UnitTruth,
                                   generate)

TUNING_SEEDS = 0
HELD_OUT_SEEDS = 100
GENERATORS = ("sweep", "rig")
THRESHOLD_OFFSET_KPA = 1.5     # the sweep generator's units: uniform about the library's mean
STACK_12 = "[2//1;3//2;4//3;2//4;3//5;4//6;2//1;3//2;4//3;2//4;3//5;4//6]"


@dataclass(frozen=True)
class Case:
    name: str
    design: str
    seeds: int = 4
    noise_kpa: float = 0.05
    adc_bits: int | None = 10
    rate_ml_min: float = 10.0
    program: str = "cycle"          # cycle | rate_steps | stops | long
    hz: tuple[float, float] = (20.0, 100.0)
    rail_kpa: float | None = None   # the sensor's output clips here
    gap_s: float = 0.0              # a gap this long around the first outward snap of the
    gap_group: int = -1             # ... largest group (index into the sorted groups)
    frozen_s: float = 0.0           # the pump's counter frozen this long mid-inflation
    coupled: bool = False           # two units of the largest group let go together
    required: bool = True           # under "what must hold" point 1's figures
    note: str = ""


CASES = (
    Case("adc10_slow", "paper_2unit", rate_ml_min=5.0, note="10-bit ADC, 20-100 Hz, one slow cycle"),
    Case("rate_steps", "paper_2unit", program="rate_steps", note="3 -> 10 -> 20 mL/min mid-leg"),
    Case("flicker", "paper_2unit", noise_kpa=0.12, note="10-bit, noise half a count: two-sided flicker"),
    Case("khz_30", "paper_2unit", rate_ml_min=30.0, adc_bits=12, hz=(1000.0, 1000.0),
         note="1 kHz sampling, 30 mL/min, 12-bit"),
    Case("adc8", "paper_2unit", adc_bits=8, noise_kpa=0.05, note="8-bit ADC (1 kPa a count)"),
    Case("adc16", "paper_2unit", adc_bits=16, noise_kpa=0.1, rate_ml_min=20.0, note="16-bit ADC"),
    Case("two_units", "paper_3unit", program="stops", note="two units a group, pump stops and restarts"),
    Case("stack_12", STACK_12, noise_kpa=0.1, rate_ml_min=30.0, program="stops", hz=(30.0, 100.0),
         note="12 modules, 0.1-0.7 kPa steps, starts, stops and reversals"),
    Case("clip_30", "paper_2unit", rail_kpa=30.0, required=False,
         note="sensor clipped at 30 kPa: Delta 4's p+ above it"),
    Case("clip_38", "paper_2unit", rail_kpa=38.0, required=False, note="sensor clipped at 38 kPa"),
    Case("gap_snap", "paper_2unit", gap_s=30.0, required=False, note="a 30 s gap with a snap in it"),
    Case("frozen_count", "paper_2unit", frozen_s=30.0, required=False,
         note="the pump's count frozen 30 s while the flow goes on"),
    Case("small_inward", "[2//1;2//4;K//;K//]", noise_kpa=0.3, hz=(20.0, 30.0), required=False,
         note="0.5 kPa inward snaps in 0.3 kPa noise"),
)


def case(name: str) -> Case:
    for c in CASES:
        if c.name == name:
            return c
    raise KeyError(name)


def units_of(actuator, rng, generator: str) -> list[UnitTruth]:
    """Each module's own thresholds, compliance and popped volume about the library's."""
    library = actuator.library
    units = []
    for k, _ in enumerate(actuator.design.modules):
        group_index = actuator.module_groups[k]
        if group_index < 0:       # a plain Kresling module: no thresholds, only compliance
            cavity = library.module_type(None).cavity
            units.append(UnitTruth(0, 1e9, -1e9, cavity.compliance_ml_per_kpa * rng.uniform(0.8, 1.2),
                                   0.0, 60.0, 40.0))
            continue
        group = actuator.diagram.groups[group_index]
        cavity = library.module_type(group.delta_mm).cavity
        if generator == "sweep":
            plus = group.p_plus.mean_kpa + rng.uniform(-THRESHOLD_OFFSET_KPA, THRESHOLD_OFFSET_KPA)
            minus = group.p_minus.mean_kpa + rng.uniform(-THRESHOLD_OFFSET_KPA, THRESHOLD_OFFSET_KPA)
            units.append(UnitTruth(group.delta_mm, plus, minus,
                                   cavity.compliance_ml_per_kpa * rng.uniform(0.8, 1.2),
                                   cavity.pop_volume_ml * rng.uniform(0.85, 1.15), 60.0, 40.0))
        else:
            plus = group.p_plus.mean_kpa + rng.normal(0.0, group.p_plus.spread_kpa)
            minus = group.p_minus.mean_kpa + rng.normal(0.0, group.p_minus.spread_kpa)
            units.append(UnitTruth(group.delta_mm, plus, minus,
                                   cavity.compliance_ml_per_kpa * rng.uniform(0.7, 1.3),
                                   cavity.pop_volume_ml * rng.uniform(0.75, 1.25),
                                   rng.uniform(45.0, 80.0), rng.uniform(30.0, 50.0)))
    return units


def program(c: Case, units: list[UnitTruth]) -> list[Leg]:
    real = [u for u in units if u.delta_mm > 0]
    top = max(u.plus_kpa for u in real) + 4.0
    bottom = min(u.minus_kpa for u in real) - 4.0
    q = c.rate_ml_min
    if c.program == "rate_steps":
        return [Leg(3.0, 0.3 * top), Leg(10.0, 0.6 * top), Leg(20.0, top),
                Leg(-3.0, 0.3 * bottom), Leg(-10.0, 0.6 * bottom), Leg(-20.0, bottom), Leg(10.0, 0.0)]
    if c.program == "stops":
        return [Leg(q, 0.5 * top), Leg(0.0, duration_s=3.0), Leg(q, top), Leg(0.0, duration_s=2.0),
                Leg(-q, 0.5 * bottom), Leg(0.0, duration_s=3.0), Leg(-q, bottom),
                Leg(0.0, duration_s=2.0), Leg(q, 0.0)]
    return [Leg(q, top), Leg(-q, bottom), Leg(q, 0.0)]


def case_log(c: Case, actuator, seed: int, generator: str = "sweep") -> GeneratedLog:
    """One log of a case from one generator, everything drawn from the seed."""
    rng = np.random.default_rng((1000 if generator == "sweep" else 5000) + seed)
    units = units_of(actuator, rng, generator)
    if c.coupled:
        delta = max(u.delta_mm for u in units)
        a, b = [k for k, u in enumerate(units) if u.delta_mm == delta][:2]
        units[b] = replace(units[b], plus_kpa=units[a].plus_kpa + 0.5, minus_kpa=units[a].minus_kpa - 0.5)
        units[a] = replace(units[a], coupled_to=b)
    legs = program(c, units)
    hz = rng.uniform(*c.hz) if c.hz[1] > c.hz[0] else c.hz[0]
    r = rng.uniform(0.5, 2.0) / 10.0        # kPa per mL/min: 0.5-2 kPa at 10 mL/min
    tau = rng.uniform(0.02, 0.2)
    if generator == "sweep":
        log = generate(units, legs, resistance_kpa_per_ml_min=r, tau_s=tau, period_s=1.0 / hz,
                       noise_kpa=c.noise_kpa, adc_bits=c.adc_bits, seed=seed)
    else:
        tube = RigTube(r, tau, zeta=rng.uniform(0.5, 1.0), motor_step_ul=rng.uniform(0.05, 0.5),
                       sensor_tau_s=rng.uniform(0.5, 3.0) / hz, drift_kpa=rng.uniform(0.02, 0.06),
                       drift_time_s=rng.uniform(120.0, 600.0))
        log = generate_rig(units, legs, tube, period_s=1.0 / hz, noise_kpa=c.noise_kpa,
                           adc_bits=c.adc_bits, seed=seed, branch_gain=0.04)
    if c.rail_kpa is not None:
        log = clipped(log, c.rail_kpa, c.adc_bits)
    if c.gap_s > 0:
        log = with_gap(log, c.gap_s, rng)
    if c.frozen_s > 0:
        log = with_frozen_count(log, c.frozen_s, rng)
    log.info.update({"case": c.name, "seed": seed, "generator": generator})
    return log


def clipped(log: GeneratedLog, rail_kpa: float, adc_bits: int | None) -> GeneratedLog:
    """The sensor's output clips at `rail_kpa` (on the ADC's grid where there is one)."""
    rail = rail_kpa
    if adc_bits is not None:
        full = (1 << adc_bits) - 1
        count = np.floor((0.1 + 0.8 * (rail_kpa - SENSOR_MIN_KPA) / SENSOR_SPAN_KPA) * full)
        rail = ((count / full) - 0.1) / 0.8 * SENSOR_SPAN_KPA + SENSOR_MIN_KPA
    out = replace(log, pressure_kpa=np.minimum(log.pressure_kpa, rail))
    out.info = {**log.info, "rail_kpa": float(rail)}
    return out


def with_gap(log: GeneratedLog, gap_s: float, rng) -> GeneratedLog:
    """No rows for `gap_s` around the first outward snap of the log's largest group."""
    largest = max(s.delta_mm for s in log.snaps)
    snap = next(s for s in log.snaps if s.direction == "+" and s.delta_mm == largest)
    start = snap.t_s - rng.uniform(0.25, 0.75) * gap_s
    keep = (log.t_s < start) | (log.t_s > start + gap_s)
    out = replace(log, t_s=log.t_s[keep], volume_ml=log.volume_ml[keep],
                  pressure_kpa=log.pressure_kpa[keep], flow_ml_min=log.flow_ml_min[keep])
    out.info = {**log.info, "gap": (float(start), float(start + gap_s))}
    return out


def with_frozen_count(log: GeneratedLog, frozen_s: float, rng) -> GeneratedLog:
    """The pump's volume counter stops for `frozen_s` in the first inflation (the motor does
    not), then shows the volume again: a stalled encoder, or a counter polled from a pump
    that stopped answering while it ran."""
    inflating = np.flatnonzero(log.flow_ml_min > 0)
    first = inflating[0]
    run_end = first + int(np.argmax(log.flow_ml_min[first:] <= 0))
    span = log.t_s[run_end] - log.t_s[first]
    start = log.t_s[first] + rng.uniform(0.2, 0.5) * max(span - frozen_s, 0.0)
    frozen = (log.t_s >= start) & (log.t_s < start + frozen_s)
    volume = log.volume_ml.copy()
    held = volume[np.flatnonzero(frozen)[0]] if frozen.any() else 0.0
    volume[frozen] = held
    out = replace(log, volume_ml=volume)
    out.info = {**log.info, "frozen": (float(start), float(start + frozen_s))}
    return out
