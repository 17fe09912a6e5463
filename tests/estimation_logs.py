"""Short logs from the bench's two generators for the estimation tests (seeded, a few seconds
of CPU each): bench/sweep_generator.py ("sweep") and bench/rig_generator.py ("rig")."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from bench.estimator_cases import clipped, units_of, with_frozen_count, with_gap
from bench.rig_generator import RigTube, generate_rig
from bench.sweep_generator import Leg, generate
from muaori_ros.estimation.replay import replay
from muaori_ros.io.pump_log import PumpLog, PumpLogRow
from muaori_ros.model.actuator import load_actuator

GENERATORS = ("sweep", "rig")


def short_log(design: str, legs, generator: str, seed: int = 0, *, hz: float = 50.0,
              noise_kpa: float = 0.05, adc_bits: int | None = 12, resistance: float = 0.1,
              tau_s: float = 0.05, broken_delta_mm: int | None = None):
    """A log of `legs` on the design's units (drawn about the library from the seed); the
    units of `broken_delta_mm` never snap (a broken panel: thresholds out of reach)."""
    actuator = load_actuator(design)
    rng = np.random.default_rng(seed)
    units = [replace(u, plus_kpa=1e9, minus_kpa=-1e9) if u.delta_mm == broken_delta_mm else u
             for u in units_of(actuator, rng, generator)]
    if generator == "sweep":
        log = generate(units, legs, resistance_kpa_per_ml_min=resistance, tau_s=tau_s,
                       period_s=1.0 / hz, noise_kpa=noise_kpa, adc_bits=adc_bits, seed=seed)
    else:
        tube = RigTube(resistance, tau_s, zeta=0.7, motor_step_ul=0.3, sensor_tau_s=1.5 / hz,
                       drift_kpa=0.03, drift_time_s=300.0)
        log = generate_rig(units, legs, tube, period_s=1.0 / hz, noise_kpa=noise_kpa,
                           adc_bits=adc_bits, seed=seed)
    return actuator, log


def to_pump_log(log) -> PumpLog:
    rows = [PumpLogRow(*r) for r in zip(log.t_s.tolist(), log.volume_ml.tolist(),
                                        log.pressure_kpa.tolist())]
    pump_log = PumpLog(rows, origin="generated")
    pump_log.report_gaps()
    return pump_log


def replayed(actuator, log, **options):
    return replay(actuator, to_pump_log(log), **options)


__all__ = ["GENERATORS", "Leg", "clipped", "replayed", "short_log", "to_pump_log",
           "with_frozen_count", "with_gap"]
