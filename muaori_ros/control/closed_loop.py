"""Run a plan's sequencer against a simulated plant in lockstep, without ROS.

The plant (sim_driver.plant.Plant, or anything with its interface) is advanced one control
period at a time under the sequencer's last flow command; after each period the sequencer
is fed the sensor pressure, the pump's volume counter and stall flag, and a believed state.
The believed state comes from a callable: the default reads the plant's true unit branches
(`true_group_state`), an ideal estimator; pass the real estimator's belief to test both
together. Used by the tests and the closed-loop benchmark; the ROS graph wires the same
sequencer to topics instead.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..model.actuator import Actuator
from .planner import Plan
from .sequencer import Progress, Sequencer, SequencerSettings


def true_group_state(actuator: Actuator, unit_states) -> int | None:
    """Actuator state from per-unit branches: a group's bit is 1 when all its units are out,
    0 when all are in, and the state is None while a group is split."""
    groups = actuator.module_groups
    units = np.asarray(unit_states, dtype=int)
    state = 0
    for g in range(len(actuator.diagram.groups)):
        branches = set(units[groups == g].tolist())
        if len(branches) > 1:
            return None
        if branches == {1}:
            state |= 1 << g
    return state


@dataclass(frozen=True)
class LegOutcome:
    leg: int
    t_s: float
    state: int | None
    pressure_kpa: float          # cavity pressure when the sequencer declared the leg done
    tip_mm: tuple[float, float, float] | None   # model tip at the plant's true state there
    target_mm: tuple[float, float, float] | None
    error_mm: float | None
    predicted_error_mm: float | None


@dataclass(frozen=True)
class ClosedLoopResult:
    progress: Progress
    legs: tuple[LegOutcome, ...]
    snaps: tuple            # the plant's SnapEvents
    trace: dict             # arrays: t_s, sensor_kpa, cavity_kpa, flow_ml_min, pumped_ml, state
    sim_seconds: float
    events: tuple[str, ...]


def run_on_plant(plan: Plan, actuator: Actuator, plant, settings: SequencerSettings = SequencerSettings(),
                 *, period_s: float = 0.05, max_seconds: float | None = None,
                 believed_state=None,
                 cancel_at_s: float | None = None,
                 sensor: Callable[[object], float | None] | None = None) -> ClosedLoopResult:
    """Step plant and sequencer until the sequencer finishes (or `max_seconds` of sim time).

    `believed_state` is a callable `plant -> state | None`, or an estimator (anything with
    `push(t_s, volume_ml, pressure_kpa)` and `state`) that is fed the sensor stream.

    `sensor(plant)` may return None to model a dropped sample (default: the plant's sensor
    pressure, noise-free)."""
    if sensor is None:
        def sensor(p):
            return p.sensor_pressure_kpa
    if believed_state is None:
        def believed_state(p):
            return true_group_state(actuator, p.unit_states)
    elif hasattr(believed_state, "push"):   # an Estimator: feed it the sensor stream
        estimator = believed_state

        def believed_state(p):
            pressure = sensor(p)
            if pressure is not None:
                estimator.push(p.t_s, p.pumped_volume_ml, pressure)
            return estimator.state
    if max_seconds is None:
        max_seconds = 10.0 * plan.predicted_seconds + 600.0
    sequencer = Sequencer(plan, actuator, settings)
    leg_pressures: dict[int, tuple[float, int | None, tuple | None]] = {}
    trace = {k: [] for k in ("t_s", "sensor_kpa", "cavity_kpa", "flow_ml_min", "pumped_ml", "state")}
    snaps = []
    events = []

    def feed(t):
        sequencer.on_pressure(t, sensor(plant))
        sequencer.on_pump(t, plant.pumped_volume_ml, "stalled" if plant.stalled else None)
        sequencer.on_state(t, believed_state(plant))

    t0 = plant.t_s
    feed(t0)
    sequencer.start(t0)
    done_legs = 0
    t = t0
    while not sequencer.finished and t - t0 < max_seconds:
        if cancel_at_s is not None and t - t0 >= cancel_at_s:
            sequencer.cancel(f"cancelled at t = {t:.2f} s")
            cancel_at_s = None
        flow = sequencer.tick(t)
        if flow != plant.commanded_flow_ml_min or plant.stalled and flow != 0.0:
            plant.set_flow(flow)
        for name, value in (("t_s", t), ("sensor_kpa", plant.sensor_pressure_kpa),
                            ("cavity_kpa", plant.cavity_pressure_kpa), ("flow_ml_min", flow),
                            ("pumped_ml", plant.pumped_volume_ml)):
            trace[name].append(value)
        trace["state"].append(true_group_state(actuator, plant.unit_states))
        t += period_s
        snaps.extend(plant.advance(t))
        feed(t)
        while done_legs < len(sequencer.legs_done):
            leg = sequencer.legs_done[done_legs]
            true_state = true_group_state(actuator, plant.unit_states)
            tip = (tuple(map(float, actuator.pose(true_state, plant.cavity_pressure_kpa).tip_mm))
                   if true_state is not None else None)
            leg_pressures[leg.leg] = (plant.cavity_pressure_kpa, true_state, tip)
            done_legs += 1
        events.extend(sequencer.drain_events())
    if not sequencer.finished:
        events.append(f"stopped by the harness after {max_seconds:g} s of simulated time")
        plant.set_flow(0.0)
    outcomes = []
    for leg_result in sequencer.legs_done:
        pressure, state, tip = leg_pressures[leg_result.leg]
        planned = plan.legs[leg_result.leg]
        target = planned.target_mm
        error = (float(math.dist(tip, target)) if tip is not None and target is not None else None)
        outcomes.append(LegOutcome(leg_result.leg, leg_result.t_s, state, pressure, tip, target,
                                   error, planned.error_mm))
    return ClosedLoopResult(sequencer.progress(), tuple(outcomes), tuple(snaps),
                            {k: np.asarray(v, dtype=float if k != "state" else object) for k, v in trace.items()},
                            plant.t_s - t0, tuple(events))
