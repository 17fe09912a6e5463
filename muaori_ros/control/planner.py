"""The planner: from a target point or a named state to a pressure path the sequencer can run.

For a target point it picks the holdable configuration (the paper's discrete set and, by
default, the continuum along every branch) whose tip is nearest the target, and plans the
pressure path to it from the current belief with `plan_pressure_path`, costed by time at the
configured flow rate. Among configurations that meet the target equally well (within
`tie_mm`), the quickest wins. A configuration whose path needs more volume than the syringe
can give or take, or pressures beyond the limits, is skipped and the reason kept, so a
rejection always says why.

Sequences of targets make a tour: in the given order, in the quickest order, or in order
along decreasing pressure (the paper's closed loops, Fig. S17): every target after the first
is then met during one monotone fall from the previous one, which is what makes a cycle such
as the rowing stroke of `[4\\2;3//6;4\\2]` repeatable.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import PathError, PlanError
from ..pump_rates import check_rate
from ..model.actuator import Actuator
from ..model.pressure_path import PressurePath, Sweep, plan_pressure_path, sweep_result
from .configurations import Configuration, ConfigurationSet

ORDERS = ("given", "shortest", "decreasing")
# Held-Karp is exact but exponential: above this many targets the tour is built greedily.
EXACT_TOUR_MAX_TARGETS = 9
# A configuration search tries at most this many candidates before giving up on a target.
MAX_CANDIDATES = 400
VOLUME_TOLERANCE_ML = 1e-9


@dataclass(frozen=True)
class PlannerSettings:
    """How the planner trades and bounds. Pressures in kPa, volumes in mL, flow in mL/min."""

    k_sigma: float = 2.0
    flow_ml_min: float = 10.0
    pressure_limits_kpa: tuple[float, float] | None = None   # None: the modules' structural limits
    max_error_mm: float = 5.0
    continuum: bool = True
    grid_kpa: float = 0.5
    tie_mm: float = 0.05

    def check(self) -> None:
        for name in ("k_sigma", "flow_ml_min", "max_error_mm", "grid_kpa", "tie_mm"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise PlanError(f"planner setting {name} must be a finite number, got {value!r}")
        if self.k_sigma < 0 or self.tie_mm < 0:
            raise PlanError("planner settings k_sigma and tie_mm must be >= 0")
        for name in ("flow_ml_min", "max_error_mm", "grid_kpa"):
            if getattr(self, name) <= 0:
                raise PlanError(f"planner setting {name} must be > 0, got {getattr(self, name)}")
        check_rate("planner setting flow_ml_min", self.flow_ml_min, PlanError)
        if self.pressure_limits_kpa is not None:
            low, high = self.pressure_limits_kpa
            if math.isnan(low) or math.isnan(high) or not low < 0 < high:
                raise PlanError(f"pressure limits must satisfy min < 0 < max kPa, got "
                                f"{self.pressure_limits_kpa!r}")


@dataclass(frozen=True)
class Syringe:
    """What the pump can still give (remaining) and take back (capacity - remaining)."""

    capacity_ml: float
    remaining_ml: float

    def check(self) -> None:
        if not (math.isfinite(self.capacity_ml) and self.capacity_ml > 0):
            raise PlanError(f"syringe capacity must be > 0 mL, got {self.capacity_ml!r}")
        if not (math.isfinite(self.remaining_ml) and 0 <= self.remaining_ml <= self.capacity_ml):
            raise PlanError(f"syringe content must lie in [0, {self.capacity_ml:g}] mL, "
                            f"got {self.remaining_ml!r}")


@dataclass(frozen=True)
class PointGoal:
    """A target for the tip, mm in the actuator's base frame."""

    target_mm: tuple[float, float, float]


@dataclass(frozen=True)
class StateGoal:
    """A named state, held at a pressure (0 kPa: the stable configuration)."""

    state: int
    pressure_kpa: float = 0.0


@dataclass(frozen=True)
class ExpectedSnap:
    group: int
    delta_mm: int
    direction: str           # "+" out on a rise, "-" in on a fall
    threshold_kpa: float


@dataclass(frozen=True)
class Waypoint:
    """One monotone sweep's set-point, the state expected there and the snaps on the way."""

    pressure_kpa: float
    expected_state: int
    state_before: int
    snaps: tuple[ExpectedSnap, ...]
    leg: int                 # index of the leg (target) this waypoint belongs to
    volume_ml: float         # model's net pumped volume at the set-point, from the plan's start
    ends_leg: bool


@dataclass(frozen=True)
class Leg:
    goal: Configuration
    path: PressurePath
    target_mm: tuple[float, float, float] | None
    error_mm: float | None
    seconds: float
    rejected: tuple[str, ...] = ()
    passed_over: tuple[str, ...] = ()   # why closer configurations were not planned


@dataclass(frozen=True)
class Plan:
    design: str
    start_state: int
    start_kpa: float
    legs: tuple[Leg, ...]
    waypoints: tuple[Waypoint, ...]
    flow_ml_min: float
    k_sigma: float
    limits_kpa: tuple[float, float]
    order: str = "given"
    notes: tuple[str, ...] = field(default=())

    @property
    def goal_state(self) -> int:
        return self.legs[-1].goal.state if self.legs else self.start_state

    @property
    def predicted_seconds(self) -> float:
        return float(sum(leg.seconds for leg in self.legs))

    @property
    def predicted_error_mm(self) -> float | None:
        """The worst leg's predicted error (None when no leg has a target point)."""
        errors = [leg.error_mm for leg in self.legs if leg.error_mm is not None]
        return max(errors) if errors else None

    @property
    def snaps_expected(self) -> int:
        return sum(len(w.snaps) for w in self.waypoints)

    def to_dict(self, actuator: Actuator) -> dict:
        diagram = actuator.diagram
        label = diagram.label
        volumes = [0.0] + [w.volume_ml for w in self.waypoints]
        last = self.legs[-1].goal if self.legs else None
        return {
            "design": self.design,
            "start_state": label(self.start_state),
            "start_pressure_kpa": self.start_kpa,
            "goal_state": label(self.goal_state),
            "goal_pressure_kpa": last.pressure_kpa if last else self.start_kpa,
            "predicted_tip_mm": list(last.tip_mm) if last else None,
            "predicted_error_mm": self.predicted_error_mm,
            "predicted_seconds": self.predicted_seconds,
            "snaps_expected": self.snaps_expected,
            "waypoints": [{"pressure_kpa": w.pressure_kpa, "expected_state": label(w.expected_state),
                           "snaps": [{"delta_mm": s.delta_mm, "direction": s.direction,
                                      "threshold_kpa": s.threshold_kpa} for s in w.snaps],
                           "leg": w.leg, "volume_ml": w.volume_ml} for w in self.waypoints],
            "legs": [{"target_mm": list(leg.target_mm) if leg.target_mm is not None else None,
                      "goal_state": label(leg.goal.state), "goal_pressure_kpa": leg.goal.pressure_kpa,
                      "configuration": leg.goal.kind, "predicted_tip_mm": list(leg.goal.tip_mm),
                      "predicted_error_mm": leg.error_mm, "predicted_seconds": leg.seconds,
                      "steps": leg.path.describe(diagram), "rejected": list(leg.rejected),
                      "passed_over": list(leg.passed_over)}
                     for leg in self.legs],
            "order": self.order,
            "flow_ml_min": self.flow_ml_min,
            "margin_sigma": self.k_sigma,
            "pressure_limits_kpa": list(self.limits_kpa),
            "volume_ml": {"max_infused": max(volumes), "max_withdrawn": -min(volumes)},
            "notes": list(self.notes),
        }


def assemble_plan(actuator: Actuator, start: tuple[int, float], legs, flow_ml_min: float,
                  k_sigma: float, limits_kpa: tuple[float, float], order: str = "given",
                  notes: tuple[str, ...] = ()) -> Plan:
    """The plan of some legs: their sweeps as waypoints, with the snaps each expects and the
    model's net pumped volume at each set-point."""
    diagram = actuator.diagram
    origin_ml = float(actuator.cavity_volume_ml(*start))
    waypoints = []
    for index, leg in enumerate(legs):
        for k, sweep in enumerate(leg.path.sweeps):
            snaps = tuple(ExpectedSnap(g, diagram.groups[g].delta_mm, sweep.direction, threshold)
                          for g, threshold in sweep.crossed)
            volume = float(actuator.cavity_volume_ml(sweep.state_after, sweep.setpoint_kpa)) - origin_ml
            waypoints.append(Waypoint(sweep.setpoint_kpa, sweep.state_after, sweep.state_before,
                                      snaps, index, volume, k == len(leg.path.sweeps) - 1))
    leg_notes = []
    for index, leg in enumerate(legs, 1):
        for note in leg.passed_over:
            text = f"leg {index}: {note}" if len(legs) > 1 else note
            if text not in leg_notes:
                leg_notes.append(text)
    return Plan(str(actuator.design), start[0], start[1], tuple(legs), tuple(waypoints),
                flow_ml_min, k_sigma, limits_kpa, order, tuple(notes) + tuple(leg_notes))


def plan_from_setpoints(actuator: Actuator, start_state: int, start_kpa: float,
                        setpoints: list[tuple[float, int]], *, k_sigma: float,
                        limits_kpa: tuple[float, float], flow_ml_min: float) -> Plan:
    """A plan rebuilt from set-points and expected states (a PressurePath message): the snaps
    each sweep expects follow from the state diagram; a waypoint whose expected state a
    monotone sweep cannot give is a PlanError."""
    diagram = actuator.diagram
    diagram.check_state(start_state)
    state, pressure = start_state, float(start_kpa)
    sweeps = []
    for index, (setpoint, expected) in enumerate(setpoints, 1):
        if not math.isfinite(setpoint):
            raise PlanError(f"waypoint {index}: set-point must be finite, got {setpoint!r}")
        diagram.check_state(expected)
        result = sweep_result(diagram, state, pressure, setpoint, k_sigma) if setpoint != pressure else (state, ())
        if result is None or result[0] != expected:
            got = "a set-point inside a threshold's margin" if result is None else diagram.label(result[0])
            raise PlanError(f"waypoint {index}: a sweep from {diagram.label(state)} at {pressure:g} kPa "
                            f"to {setpoint:g} kPa gives {got}, not {diagram.label(expected)}")
        volume = actuator.cavity_volume_ml
        sweeps.append(Sweep(pressure, setpoint, state, expected, result[1],
                            abs(float(volume(expected, setpoint)) - float(volume(state, pressure)))
                            / flow_ml_min * 60.0))
        state, pressure = expected, float(setpoint)
    path = PressurePath(start_state, float(start_kpa), state, pressure, tuple(sweeps),
                        sum(s.cost for s in sweeps), "time")
    tip = tuple(map(float, actuator.pose(state, pressure).tip_mm))
    leg = Leg(Configuration(state, pressure, "continuum", tip), path, None, None, path.cost)
    return assemble_plan(actuator, (start_state, float(start_kpa)), [leg] if sweeps else [],
                         flow_ml_min, k_sigma, limits_kpa)


def check_target(target_mm) -> tuple[float, float, float]:
    """A target point as three finite floats, or a PlanError saying what is wrong."""
    try:
        values = tuple(float(v) for v in target_mm)
    except (TypeError, ValueError):
        raise PlanError(f"target must be three numbers x, y, z in mm, got {target_mm!r}") from None
    if len(values) != 3:
        raise PlanError(f"target must be three numbers x, y, z in mm, got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise PlanError(f"target must be finite, got {values!r}")
    return values


def structural_limits_kpa(actuator: Actuator) -> tuple[float, float]:
    """The pressure window every module of the design survives."""
    return (max(t.structural_min_kpa for t in actuator.module_types),
            min(t.structural_max_kpa for t in actuator.module_types))


class Planner:
    """Plans for one actuator; settings fixed, start and syringe given per request."""

    def __init__(self, actuator: Actuator, settings: PlannerSettings = PlannerSettings()):
        settings.check()
        self.actuator = actuator
        self.settings = settings
        low, high = structural_limits_kpa(actuator)
        if settings.pressure_limits_kpa is not None:
            low, high = max(low, settings.pressure_limits_kpa[0]), min(high, settings.pressure_limits_kpa[1])
        self.limits_kpa = (low, high)
        self.configurations = ConfigurationSet(actuator, settings.k_sigma, self.limits_kpa,
                                               settings.grid_kpa)
        self._unconstrained: ConfigurationSet | None = None   # no margin: built on first need

    # -- single paths ---------------------------------------------------------------------------
    def _label(self, state: int) -> str:
        return self.actuator.diagram.label(state)

    def path(self, start_state: int, start_kpa: float, goal_state: int, goal_kpa: float) -> PressurePath:
        """Quickest path within the limits; the PlanError says why there is none."""
        diagram = self.actuator.diagram
        kwargs = dict(k_sigma=self.settings.k_sigma, cost="time",
                      volume_ml=self.actuator.cavity_volume_ml, flow_ml_min=self.settings.flow_ml_min)
        try:
            return plan_pressure_path(diagram, start_state, start_kpa, goal_state, goal_kpa,
                                      limits_kpa=self.limits_kpa, **kwargs)
        except PathError as exc:
            reason = str(exc)
            low, high = self.limits_kpa
            if low <= goal_kpa <= high:
                try:  # would it work without the limits? then the limits are the reason
                    free = plan_pressure_path(diagram, start_state, start_kpa, goal_state, goal_kpa, **kwargs)
                except PathError:
                    free = None
                if free is not None:
                    worst = max(free.sweeps, key=lambda s: max(s.setpoint_kpa - high, low - s.setpoint_kpa))
                    bound = high if worst.setpoint_kpa > high else low
                    reason = (f"{self._label(goal_state)} at {goal_kpa:g} kPa needs a set-point of "
                              f"{worst.setpoint_kpa:.2f} kPa, beyond the pressure limit {bound:g} kPa")
            raise PlanError(reason) from None

    def _volume_problem(self, path: PressurePath, origin_ml: float, syringe: Syringe) -> str | None:
        """Why the path needs more than the syringe can give or take back, or None."""
        for sweep in path.sweeps:
            net = float(self.actuator.cavity_volume_ml(sweep.state_after, sweep.setpoint_kpa)) - origin_ml
            if net > syringe.remaining_ml + VOLUME_TOLERANCE_ML:
                return (f"needs {net:.2f} mL infused at {sweep.setpoint_kpa:.2f} kPa but the syringe "
                        f"holds {syringe.remaining_ml:.2f} mL")
            if -net > syringe.capacity_ml - syringe.remaining_ml + VOLUME_TOLERANCE_ML:
                return (f"needs {-net:.2f} mL withdrawn at {sweep.setpoint_kpa:.2f} kPa but the syringe "
                        f"has room for {syringe.capacity_ml - syringe.remaining_ml:.2f} mL")
        return None

    def _feasible_path(self, start: tuple[int, float], goal: Configuration, origin_ml: float,
                       syringe: Syringe) -> PressurePath:
        path = self.path(start[0], start[1], goal.state, goal.pressure_kpa)
        problem = self._volume_problem(path, origin_ml, syringe)
        if problem:
            raise PlanError(problem)
        return path

    # -- choosing a configuration ---------------------------------------------------------------
    def _leg_to_point(self, target: tuple[float, float, float], start: tuple[int, float],
                      origin_ml: float, syringe: Syringe) -> Leg:
        settings = self.settings
        ranked = self.configurations.ranked(target, settings.continuum)
        if not ranked:
            raise PlanError("no configuration of this design can be held within the pressure "
                            f"limits [{self.limits_kpa[0]:g}, {self.limits_kpa[1]:g}] kPa")
        nearest_error, nearest = ranked[0]
        if nearest_error > settings.max_error_mm:
            raise PlanError(f"target {_mm(target)} is out of reach: the nearest configuration "
                            f"({self._label(nearest.state)} at {nearest.pressure_kpa:.2f} kPa, tip "
                            f"{_mm(nearest.tip_mm)}) is {nearest_error:.2f} mm away, more than the "
                            f"allowed {settings.max_error_mm:g} mm")
        rejected: dict[tuple[int, str], str] = {}
        passed: dict[int, str] = {}   # per state, why its closest configuration was passed over
        chosen: tuple[float, Configuration, PressurePath] | None = None
        first: tuple[float, Configuration, PressurePath] | None = None
        for error, candidate in ranked[:MAX_CANDIDATES]:
            if error > settings.max_error_mm:
                break
            if chosen is not None and error > chosen[0] + settings.tie_mm:
                break
            try:
                path = self._feasible_path(start, candidate, origin_ml, syringe)
            except PlanError as exc:
                if chosen is None:
                    why = (f"{self._label(candidate.state)} at {candidate.pressure_kpa:.2f} kPa "
                           f"({candidate.kind}, {error:.2f} mm): {exc}")
                    rejected.setdefault((candidate.state, candidate.kind), why)
                    passed.setdefault(candidate.state, why)
                continue
            if first is None:
                first = (error, candidate, path)
            if chosen is None or path.cost < chosen[2].cost:
                chosen = (error, candidate, path) if chosen is None else (chosen[0], candidate, path)
        if chosen is None:
            raise PlanError(f"no feasible configuration within {settings.max_error_mm:g} mm of target "
                            f"{_mm(target)}: " + "; ".join(rejected.values()))
        _, goal, path = chosen
        error = goal.error_mm(target)
        if first[1] is not goal:
            passed.setdefault(first[1].state, (
                f"{self._label(first[1].state)} at {first[1].pressure_kpa:.2f} kPa ({first[0]:.2f} mm) "
                f"is within the tie of {settings.tie_mm:g} mm and slower ({first[2].cost:.1f} s, "
                f"against {path.cost:.1f} s)"))
        free = self._closest_unconstrained(target, start[0])
        if free is not None and free[0] < error - max(settings.tie_mm, 1e-6) \
                and free[1].state not in passed:
            passed[free[1].state] = free[2]
        notes = ()
        if passed:
            notes = (f"{self._label(goal.state)} at {goal.pressure_kpa:.2f} kPa ({error:.2f} mm from "
                     f"the target) is planned over closer configurations: " + "; ".join(passed.values()),)
        return Leg(goal, path, target, error, path.cost, tuple(rejected.values()), notes)

    def _closest_unconstrained(self, target, start_state: int):
        """(error, configuration, why it is not held) for the configuration nearest the target
        with no margin and only the structural limits, when margins, limits or the state
        diagram keep the planner from it; None when the planner could hold it."""
        if self._unconstrained is None:
            self._unconstrained = ConfigurationSet(self.actuator, 0.0, structural_limits_kpa(self.actuator),
                                                   self.settings.grid_kpa)
        found = self._unconstrained.nearest(target, self.settings.continuum)
        if found is None:
            return None
        error, nearest = found
        diagram, label = self.actuator.diagram, self._label(nearest.state)
        where = f"{label} at {nearest.pressure_kpa:.2f} kPa ({nearest.kind}, {error:.2f} mm)"
        if not diagram.is_reachable(nearest.state):
            return error, nearest, f"{where}: {diagram.unreachable_reason(nearest.state)}"
        if nearest.state not in diagram.reachable_from(start_state):
            return error, nearest, (f"{where}: no sequence of snaps leads there from "
                                    f"{self._label(start_state)}")
        low, high = self.limits_kpa
        if not low <= nearest.pressure_kpa <= high:
            return error, nearest, f"{where}: beyond the pressure limits [{low:g}, {high:g}] kPa"
        if not self.configurations.holds(nearest.state, nearest.pressure_kpa):
            interval = self.configurations.intervals.get(nearest.state)
            held = (f"holds {label} only in [{interval[0]:.2f}, {interval[1]:.2f}] kPa" if interval
                    else f"cannot hold {label} at all")
            return error, nearest, (f"{where}: within the {self.settings.k_sigma:g}-sigma margin of a "
                                    f"threshold; the planner {held}")
        return None

    def _leg_to_state(self, goal: StateGoal, start: tuple[int, float], origin_ml: float,
                      syringe: Syringe) -> Leg:
        diagram = self.actuator.diagram
        diagram.check_state(goal.state)
        if not math.isfinite(goal.pressure_kpa):
            raise PlanError(f"goal pressure must be finite, got {goal.pressure_kpa!r}")
        tip = self.actuator.pose(goal.state, goal.pressure_kpa).tip_mm
        configuration = Configuration(goal.state, float(goal.pressure_kpa), "stable"
                                      if goal.pressure_kpa == 0.0 else "continuum", tuple(map(float, tip)))
        path = self._feasible_path(start, configuration, origin_ml, syringe)
        return Leg(configuration, path, None, None, path.cost)

    def _leg(self, goal, start, origin_ml, syringe) -> Leg:
        if isinstance(goal, PointGoal):
            return self._leg_to_point(check_target(goal.target_mm), start, origin_ml, syringe)
        if isinstance(goal, StateGoal):
            return self._leg_to_state(goal, start, origin_ml, syringe)
        raise PlanError(f"a goal is a PointGoal or a StateGoal, got {type(goal).__name__}")

    # -- plans -----------------------------------------------------------------------------------
    def _check_start(self, start_state: int) -> None:
        """A start state must be one that can occur from rest."""
        diagram = self.actuator.diagram
        diagram.check_state(start_state)
        if not diagram.is_reachable(start_state):
            raise PlanError(f"start state refused: {diagram.unreachable_reason(start_state)}")

    def plan(self, goals, start_state: int, start_kpa: float, syringe: Syringe, *,
             order: str = "given", cycles: int = 1) -> Plan:
        """A plan through `goals` from the believed (state, pressure).

        order: "given", "shortest" (quickest tour) or "decreasing" (every target after the first
        met during one monotone fall from the previous: the paper's ordered variant). cycles > 1
        repeats the sequence, returning to the first goal each time (a closed loop)."""
        goals = list(goals)
        if not goals:
            raise PlanError("a plan needs at least one goal")
        if order not in ORDERS:
            raise PlanError(f"order must be one of {', '.join(ORDERS)}, got {order!r}")
        if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
            raise PlanError(f"cycles must be a whole number >= 1, got {cycles!r}")
        if not math.isfinite(start_kpa):
            raise PlanError(f"start pressure must be finite, got {start_kpa!r}")
        self._check_start(start_state)
        syringe.check()
        for goal in goals:
            if isinstance(goal, PointGoal):
                check_target(goal.target_mm)
        origin_ml = float(self.actuator.cavity_volume_ml(start_state, start_kpa))
        start = (start_state, float(start_kpa))
        notes = []
        if order == "decreasing":
            configurations = self._ordered_configurations(goals, start, origin_ml, syringe)
        elif order == "shortest":
            goals, note = self._quickest_order(goals, start, origin_ml, syringe)
            notes.append(note)
            configurations = None
        else:
            configurations = None
        legs: list[Leg] = []
        position = start
        for cycle in range(cycles):
            for index, goal in enumerate(goals):
                if configurations is None:
                    leg = self._leg(goal, position, origin_ml, syringe)
                else:
                    leg = self._fixed_leg(goal, configurations[index], position, origin_ml, syringe,
                                          ordered=order == "decreasing" and cycle == 0)
                    if order == "decreasing" and index > 0 and any(
                            s.direction != "-" for s in leg.path.sweeps):
                        raise PlanError(f"goal {index + 1} is not met by one monotone fall from goal {index}")
                legs.append(leg)
                position = (leg.goal.state, leg.goal.pressure_kpa)
            if configurations is None and cycles > 1:
                configurations = [leg.goal for leg in legs[-len(goals):]]
        return self._assemble(start, legs, order, tuple(notes))

    def _fixed_leg(self, goal, configuration: Configuration, position, origin_ml, syringe,
                   ordered: bool = False) -> Leg:
        """A leg to a configuration chosen before: a later cycle repeats the first (whose legs
        carry the notes); `ordered` legs say what meeting the goals along one fall cost."""
        path = self._feasible_path(position, configuration, origin_ml, syringe)
        if isinstance(goal, PointGoal):
            target = check_target(goal.target_mm)
            error = configuration.error_mm(target)
            notes = ()
            ranked = self.configurations.ranked(target, self.settings.continuum) if ordered else []
            if ranked and ranked[0][0] < error - max(self.settings.tie_mm, 1e-6):
                best_error, best = ranked[0]
                notes = (f"{self._label(configuration.state)} at {configuration.pressure_kpa:.2f} kPa "
                         f"({error:.2f} mm from the target) is planned over a closer configuration, "
                         f"{self._label(best.state)} at {best.pressure_kpa:.2f} kPa ({best.kind}, "
                         f"{best_error:.2f} mm): the goals are met in order along one fall of pressure",)
            return Leg(configuration, path, target, error, path.cost, (), notes)
        return Leg(configuration, path, None, None, path.cost)

    def _assemble(self, start, legs, order, notes) -> Plan:
        return assemble_plan(self.actuator, start, legs, self.settings.flow_ml_min,
                             self.settings.k_sigma, self.limits_kpa, order, notes)

    def leg_from(self, configuration: Configuration, start_state: int, start_kpa: float,
                 syringe: Syringe, target_mm=None) -> Plan:
        """A one-leg plan to a configuration chosen before (a tour's next leg), re-planned from
        the current belief."""
        self._check_start(start_state)
        origin_ml = float(self.actuator.cavity_volume_ml(start_state, start_kpa))
        path = self._feasible_path((start_state, start_kpa), configuration, origin_ml, syringe)
        error = configuration.error_mm(target_mm) if target_mm is not None else None
        leg = Leg(configuration, path, tuple(target_mm) if target_mm is not None else None, error, path.cost)
        return self._assemble((start_state, float(start_kpa)), [leg], "given", ())

    # -- tours -----------------------------------------------------------------------------------
    def _quickest_order(self, goals, start, origin_ml, syringe):
        """Goals reordered for the least predicted time (each goal's configuration chosen from
        the start; Held-Karp up to EXACT_TOUR_MAX_TARGETS goals, nearest-next beyond)."""
        legs = [self._leg(goal, start, origin_ml, syringe) for goal in goals]
        points = [(leg.goal.state, leg.goal.pressure_kpa) for leg in legs]
        m = len(goals)

        def seconds(a, b):
            try:
                return self._feasible_path(a, legs[b].goal, origin_ml, syringe).cost
            except PlanError:
                return math.inf

        from_start = [seconds(start, j) for j in range(m)]
        between = [[0.0 if i == j else seconds(points[i], j) for j in range(m)] for i in range(m)]
        if m <= EXACT_TOUR_MAX_TARGETS:
            order = _held_karp(from_start, between)
            how = "quickest order (exact)"
        else:
            order, here, left = [], None, set(range(m))
            while left:
                nxt = min(left, key=lambda j: from_start[j] if here is None else between[here][j])
                order.append(nxt)
                left.discard(nxt)
                here = nxt
            how = "quickest order (nearest next, not exact above "f"{EXACT_TOUR_MAX_TARGETS} goals)"
        return [goals[i] for i in order], f"{how}: goals visited as {[i + 1 for i in order]}"

    def _ordered_configurations(self, goals, start, origin_ml, syringe) -> list[Configuration]:
        """One configuration per goal, minimising the summed error, such that each after the
        first is reached from the previous by a single monotone fall (dynamic programming over
        the discrete configurations and the continuum grid)."""
        diagram = self.actuator.diagram
        candidates = list(self.configurations.discrete)
        if self.settings.continuum:
            states, pressures, tips = self.configurations.grid()
            candidates += [Configuration(int(s), float(p), "continuum", tuple(map(float, t)))
                           for s, p, t in zip(states, pressures, tips)]
            for goal in goals:
                if isinstance(goal, PointGoal):
                    candidates += self.configurations.continuum_optima(check_target(goal.target_mm))
        for goal in goals:
            if isinstance(goal, StateGoal):
                diagram.check_state(goal.state)
                tip = self.actuator.pose(goal.state, goal.pressure_kpa).tip_mm
                candidates.append(Configuration(goal.state, float(goal.pressure_kpa), "stable",
                                                tuple(map(float, tip))))
        n = len(candidates)
        goal_costs = []   # per goal: error of each candidate (state goals: 0 on their own, else inf)
        for goal in goals:
            if isinstance(goal, PointGoal):
                target = check_target(goal.target_mm)
                goal_costs.append(np.array([c.error_mm(target) for c in candidates]))
            else:
                goal_costs.append(np.array([0.0 if (c.state, c.pressure_kpa) == (goal.state, float(goal.pressure_kpa))
                                            else math.inf for c in candidates]))
        cand_states = np.array([c.state for c in candidates])
        cand_p = np.array([c.pressure_kpa for c in candidates])
        # the state a monotone fall from `state` to each candidate's pressure ends in (-1: none)
        fall_to = {}
        for state in diagram.states:
            ends = np.full(n, -1)
            for j, p in enumerate(cand_p):
                result = sweep_result(diagram, state, math.inf, p, self.settings.k_sigma)
                if result is not None:
                    ends[j] = result[0]
            fall_to[state] = ends
        total = np.full(n, math.inf)
        reasons: dict[int, str] = {}
        for j, c in enumerate(candidates):
            if not goal_costs[0][j] <= self._goal_tolerance(goals[0]):
                continue
            try:
                self._feasible_path(start, c, origin_ml, syringe)
            except PlanError as exc:
                reasons.setdefault(c.state, f"{self._label(c.state)}: {exc}")
                continue
            total[j] = goal_costs[0][j]
        if not np.isfinite(total).any():
            raise PlanError("the first goal has no feasible configuration"
                            + (": " + "; ".join(reasons.values()) if reasons else
                               f" within {self.settings.max_error_mm:g} mm"))
        back = []
        for k in range(1, len(goals)):
            new_total = np.full(n, math.inf)
            pointer = np.full(n, -1)
            allowed = goal_costs[k] <= self._goal_tolerance(goals[k])
            for a in np.flatnonzero(np.isfinite(total)):
                reachable = (cand_p < cand_p[a]) & (fall_to[int(cand_states[a])] == cand_states) & allowed
                value = total[a] + goal_costs[k]
                better = reachable & (value < new_total)
                new_total[better] = value[better]
                pointer[better] = a
            back.append(pointer)
            total = new_total
            if not np.isfinite(total).any():
                raise PlanError(f"goals 1..{k + 1} cannot be met in order along decreasing pressure "
                                f"within {self.settings.max_error_mm:g} mm each")
        j = int(np.argmin(total))
        chain = [j]
        for pointer in reversed(back):
            j = int(pointer[j])
            chain.append(j)
        chain.reverse()
        return [candidates[j] for j in chain]

    def _goal_tolerance(self, goal) -> float:
        return self.settings.max_error_mm if isinstance(goal, PointGoal) else 0.0


def _held_karp(from_start: list[float], between: list[list[float]]) -> list[int]:
    """Order of visits (open path from the start) of least total cost; raises if none is finite."""
    m = len(from_start)
    best = {(1 << j, j): (from_start[j], None) for j in range(m)}
    for size in range(2, m + 1):
        for subset in itertools.combinations(range(m), size):
            mask = sum(1 << j for j in subset)
            for j in subset:
                prev_mask = mask & ~(1 << j)
                options = [(best[(prev_mask, i)][0] + between[i][j], i) for i in subset
                           if i != j and (prev_mask, i) in best]
                best[(mask, j)] = min(options)
    full = (1 << m) - 1
    cost, last = min((best[(full, j)][0], j) for j in range(m))
    if not math.isfinite(cost):
        raise PlanError("no order of the goals is feasible")
    order, mask = [], full
    while last is not None:
        order.append(last)
        _, previous = best[(mask, last)]
        mask &= ~(1 << last)
        last = previous
    return order[::-1]


def _mm(point) -> str:
    # 0.01 mm is the resolution that matters; an absurd coordinate (1e308) stays short
    return "(" + ", ".join(f"{v:.2f}" if abs(v) < 1e6 else f"{v:.3g}" for v in point) + ") mm"
