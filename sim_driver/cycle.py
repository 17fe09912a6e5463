"""A pressure cycle on the plant: inflate to PMAX, deflate to PMIN, back to 0, stop.

Each reversal is pressure-triggered at the sensor (the plant locates the crossing as an
event, no polling overshoot). A phase also ends when the pump stalls (syringe empty or
full, occlusion, over-pressure) or when it runs out of time; the outcome says which. When
the cavity reaches a structural limit the plant latches a fault and the cycle ends there.
`check_cycle_run` checks a finished run against itself and, where it can, the exact engine.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from muaori_ros.errors import SimulationError
from muaori_ros.model.actuator import Actuator

from .cavity import CavityStack
from .parameters import PlantParameters
from .plant import FaultEvent, Plant, SnapEvent


@dataclass
class Phase:
    name: str
    flow_ml_min: float
    target_kpa: float
    t_start_s: float
    t_end_s: float = math.nan
    outcome: str = ""          # "reached", "stalled: <reason>", "fault: <limit>", "timeout"
    sensor_pressure_kpa: float = math.nan


@dataclass
class CycleResult:
    phases: list[Phase]
    snaps: list[SnapEvent]
    faults: list[FaultEvent]
    wall_seconds: float
    trace: dict[str, np.ndarray] | None = None
    extremes_kpa: tuple[float, float] = (math.nan, math.nan)
    notes: list[str] = field(default_factory=list)


def default_cycle_kpa(actuator: Actuator, k_sigma: float = 4.0, clearance_kpa: float = 3.0):
    """(PMAX, PMIN) that clear every group's thresholds by k sigma plus a clearance."""
    groups = actuator.diagram.groups
    if not groups:
        return 20.0, -20.0
    high = max(g.p_plus.mean_kpa + k_sigma * g.p_plus.spread_kpa for g in groups)
    low = min(g.p_minus.mean_kpa - k_sigma * g.p_minus.spread_kpa for g in groups)
    return high + clearance_kpa, low - clearance_kpa


def syringe_for_cycle(actuator: Actuator, params: PlantParameters, pmax_kpa: float,
                      pmin_kpa: float, rate_ml_min: float, margin: float = 0.25):
    """(capacity, fill) mL of a syringe that holds enough for the cycle, with a margin.

    Net pumped volume peaks at PMAX with every unit out and bottoms at PMIN with every unit
    in (quasi-static bookkeeping plus the resistive drop at the rate)."""
    cavity = CavityStack([t.cavity for t in actuator.module_types])
    drop = params.tube_resistance_kpa_s_per_ml * abs(rate_ml_min) / 60.0
    c1 = params.node_compliance_ml_per_kpa
    start = float(cavity.volume_ml(0.0, np.zeros(cavity.n_units)))

    def volume(p, branches):
        return c1 * p + float(cavity.volume_ml(p, branches))

    top = volume(pmax_kpa + drop, np.ones(cavity.n_units)) - start
    bottom = volume(pmin_kpa - drop, np.zeros(cavity.n_units)) - start
    fill = max(top, 0.0) * (1 + margin) + 1.0
    capacity = fill + max(-bottom, 0.0) * (1 + margin) + 1.0
    return capacity, fill


def check_cycle(pmax_kpa: float, pmin_kpa: float, rate_ml_min: float,
                limits_kpa: tuple[float, float] | None = None) -> None:
    """Refuse a cycle that cannot run, naming the bad argument; `limits_kpa` are the
    structural limits (min, max) of the design's modules that the turn-arounds must respect."""
    for name, value in (("PMAX", pmax_kpa), ("PMIN", pmin_kpa), ("rate", rate_ml_min)):
        if not math.isfinite(value):
            raise SimulationError(f"cycle {name} must be finite, got {value}")
    if not pmin_kpa < 0.0 < pmax_kpa:
        raise SimulationError(f"cycle needs PMIN < 0 < PMAX kPa, got {pmax_kpa}, {pmin_kpa}")
    if limits_kpa is not None:
        low, high = limits_kpa
        if not low < pmin_kpa or not pmax_kpa < high:
            raise SimulationError(f"cycle {pmax_kpa:g},{pmin_kpa:g} kPa goes beyond the "
                                  f"modules' structural limits {low:g}..{high:g} kPa "
                                  "(library structural_limits_kpa): choose PMIN > "
                                  f"{low:g} and PMAX < {high:g}")
    if rate_ml_min <= 0:
        raise SimulationError(f"cycle rate must be > 0 mL/min, got {rate_ml_min}")


def run_cycle(plant: Plant, pmax_kpa: float, pmin_kpa: float, rate_ml_min: float,
              record_period_s: float | None = None,
              progress: Callable[[str], None] | None = None) -> CycleResult:
    """Inflate to PMAX, deflate to PMIN, return to 0 kPa at the sensor, then stop."""
    check_cycle(pmax_kpa, pmin_kpa, rate_ml_min, plant.structural_limits_kpa)
    if record_period_s is not None:
        plant.start_recording(record_period_s)
    wall = time.perf_counter()
    phases, snaps = [], []
    extremes = [plant.sensor_pressure_kpa, plant.sensor_pressure_kpa]
    for name, sign, target in (("inflate", 1, pmax_kpa), ("deflate", -1, pmin_kpa),
                               ("return", 1, 0.0)):
        phase = Phase(name, sign * rate_ml_min, target, plant.t_s)
        plant.set_flow(sign * rate_ml_min)
        # Generous time limit: the whole syringe at this rate, plus a minute.
        limit = plant.t_s + 60.0 * plant.parameters.syringe_capacity_ml / rate_ml_min + 60.0
        new = plant.advance(limit, until_sensor_kpa=target, until_stalled=True)
        snaps.extend(new)
        for snap in new:
            extremes = [min(extremes[0], snap.sensor_pressure_kpa),
                        max(extremes[1], snap.sensor_pressure_kpa)]
        if plant.stopped_at_level:
            phase.outcome = "reached"
        elif plant.structural_fault is not None:
            phase.outcome = f"fault: {plant.structural_fault.detail}"
        elif plant.stalled:
            phase.outcome = f"stalled: {plant.faults[-1].detail}"
        else:
            phase.outcome = "timeout"
        phase.t_end_s, phase.sensor_pressure_kpa = plant.t_s, plant.sensor_pressure_kpa
        extremes = [min(extremes[0], plant.sensor_pressure_kpa),
                    max(extremes[1], plant.sensor_pressure_kpa)]
        phases.append(phase)
        if progress:
            progress(f"{name}: {phase.outcome} at t = {plant.t_s:.2f} s, "
                     f"{plant.sensor_pressure_kpa:.2f} kPa, {len(snaps)} snaps so far")
        if plant.structural_fault is not None:
            break       # latched: the plant will not move again, the cycle is over
    plant.set_flow(0.0)
    # Let the tube relax after the stop (a few time constants; quasi-static: nothing to do).
    settle = 10.0 * plant.parameters.tube_time_constant_s if plant.engine.dynamic else 0.0
    snaps.extend(plant.advance(plant.t_s + settle))
    wall = time.perf_counter() - wall
    trace = plant.recording() if record_period_s is not None else None
    if trace is not None and len(trace["t_s"]):
        extremes = [min(extremes[0], float(np.min(trace["sensor_pressure_kpa"]))),
                    max(extremes[1], float(np.max(trace["sensor_pressure_kpa"])))]
    return CycleResult(phases, snaps, list(plant.faults), wall, trace, tuple(extremes))


# A run's own numbers are checked to 1e-6 of the volume moved and of the run's length: 100
# times the solvers' default rtol (1e-8), far above what a sound integration leaves at it
# (about 1e-8 measured, docs/numerics.md) and far below what a user could see.
SELF_CHECK_RELATIVE = 1e-6


@dataclass
class SelfCheck:
    """What a cycle checked of itself: the volume balance (fluid kept against pumped less
    leaked), and for an ODE method where the exact engine can run the same scene (piecewise-
    linear cavity curves), the end time and snaps against it. `warnings`: one line each."""

    volume_balance_error_ml: float
    volume_tolerance_ml: float
    reference: str | None = None         # "exact" when compared, else None
    end_time_error_s: float = math.nan   # largest difference of a phase's end
    time_tolerance_s: float = math.nan
    snaps_match: bool | None = None
    warnings: list[str] = field(default_factory=list)


def check_cycle_run(plant: Plant, result: CycleResult, pmax_kpa: float, pmin_kpa: float,
                    rate_ml_min: float) -> SelfCheck:
    """Check a finished `run_cycle` on `plant` (see SelfCheck); the exact reference is the
    same scene and cycle run again with the exact engine (a few ms)."""
    from dataclasses import replace

    from .engines import IvpEngine

    relative = SELF_CHECK_RELATIVE
    moved_ml = sum(abs(p.flow_ml_min) / 60.0 * (p.t_end_s - p.t_start_s) for p in result.phases)
    balance = plant.volume_balance_error_ml
    check = SelfCheck(balance, relative * moved_ml + 1e-12)
    if not abs(balance) <= check.volume_tolerance_ml:
        check.warnings.append(
            f"volume balance off by {balance:.3g} mL, more than {relative:.0e} of the "
            f"{moved_ml:.3g} mL moved ({plant.engine.name} lost or made fluid)")
    if not (isinstance(plant.engine, IvpEngine) and plant.cavity.is_piecewise_linear):
        return check
    exact = Plant(plant.actuator, replace(plant.parameters, mode="dynamic", method="exact"),
                  seed=plant.seed)
    try:
        reference = run_cycle(exact, pmax_kpa, pmin_kpa, rate_ml_min)
    except SimulationError as exc:
        check.warnings.append(f"the exact engine could not run the same scene to check "
                              f"this one: {exc}")
        return check
    check.reference = "exact"
    check.time_tolerance_s = relative * exact.t_s
    ends = [(a.t_end_s, b.t_end_s) for a, b in zip(result.phases, reference.phases)]
    ends.append((plant.t_s, exact.t_s))
    check.end_time_error_s = max(abs(a - b) for a, b in ends) \
        if len(result.phases) == len(reference.phases) else math.inf
    check.snaps_match = ([(s.unit, s.direction) for s in result.snaps]
                         == [(s.unit, s.direction) for s in reference.snaps])
    if not check.end_time_error_s <= check.time_tolerance_s:
        check.warnings.append(
            f"end times off by {check.end_time_error_s:.3g} s from the exact engine's, more "
            f"than {relative:.0e} of the {exact.t_s:.4g} s run")
    if not check.snaps_match:
        check.warnings.append(f"the snap sequence differs from the exact engine's "
                              f"({len(result.snaps)} snaps against {len(reference.snaps)})")
    return check
