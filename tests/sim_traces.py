"""Sweeps on the real simulator (sim_driver.Plant + the ASDX sensor model) for estimator tests.

Nothing canned: each trace is the plant's own response to a pump schedule, read through the
simulated sensor (noise, 10-bit ADC on the analog output by default)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.library import load_library
from sim_driver.cycle import default_cycle_kpa, syringe_for_cycle
from sim_driver.plant import Plant, PlantParameters, SnapEvent
from sim_driver.sensor import SensorModel

THREE_GROUPS = "[2//1;3//2;4//3]"
THREE_GROUPS_TWO_UNITS_EACH = "[2//1;3//2;4//3;2//4;3//5;4//6]"


@dataclass
class SimTrace:
    actuator: Actuator
    plant: Plant
    t_s: np.ndarray
    volume_ml: np.ndarray
    pressure_kpa: np.ndarray          # what the sensor reported (NaN where saturated)
    true_sensor_kpa: np.ndarray
    snaps: list[SnapEvent]
    resistance_kpa_per_ml_min: float
    tau_s: float


def sweep_schedule(pmax: float, pmin: float, rate: float, cycles: int = 1, rate_changes: bool = True):
    """(flow mL/min, stop at sensor kPa or None, duration s or None) steps of a sweep program.

    With rate_changes: the inflation slows down half-way and pauses, the deflation speeds up,
    so the log has rate steps and a stop inside sweeps, not only at reversals."""
    steps = []
    for _ in range(cycles):
        if rate_changes:
            steps += [(rate, 0.45 * pmax, None), (0.5 * rate, 0.7 * pmax, None), (0.0, None, 3.0),
                      (rate, pmax, None), (-0.6 * rate, 0.5 * pmin, None), (-rate, pmin, None),
                      (rate, 0.0, None)]
        else:
            steps += [(rate, pmax, None), (-rate, pmin, None), (rate, 0.0, None)]
    return steps + [(0.0, None, 2.0)]


def simulate(design: str = THREE_GROUPS, seed: int = 0, cycles: int = 1, rate: float = 10.0,
             noise_kpa: float = 0.1, adc_bits: int = 10, output: str = "analog",
             period_s: float = 0.01, rate_changes: bool = True, library=None) -> SimTrace:
    actuator = Actuator(parse_design(design), library or load_library())
    pmax, pmin = default_cycle_kpa(actuator)
    params = PlantParameters(output_period_s=period_s)
    capacity, fill = syringe_for_cycle(actuator, params, pmax, pmin, 2 * rate)
    params = dataclasses.replace(params, syringe_capacity_ml=capacity, syringe_fill_ml=fill)
    plant = Plant(actuator, params, seed=seed)
    plant.start_recording(period_s)
    snaps = []
    for flow, level, duration in sweep_schedule(pmax, pmin, rate, cycles, rate_changes):
        plant.set_flow(flow)
        if level is None:
            snaps += plant.advance(plant.t_s + duration)
        else:
            snaps += plant.advance(plant.t_s + 3600.0, until_sensor_kpa=level)
            assert plant.stopped_at_level, f"schedule step to {level} kPa did not get there"
    trace = plant.recording()
    sensor = SensorModel(output=output, adc_bits=adc_bits, noise_kpa=noise_kpa, seed=seed + 1000)
    reading = sensor.read(np.arange(len(trace["t_s"])), trace["t_s"], trace["sensor_pressure_kpa"])
    return SimTrace(actuator, plant, trace["t_s"], trace["pumped_volume_ml"], reading.pressure_kpa,
                    trace["sensor_pressure_kpa"], snaps,
                    params.tube_resistance_kpa_s_per_ml / 60.0, params.tube_time_constant_s)
