"""Pressure paths: the cheapest sequence of monotone sweeps from one (state, pressure) to another.

A sweep is a monotone ramp to a set-point. A set-point that crosses a threshold clears it by
the margin `k sigma` of that group; a set-point must also stay that margin short of every
threshold it must not cross. So from a given (state, pressure) the useful set-points are few:
just past each reachable threshold's margin, or the goal pressure itself. Dijkstra over those
(state, set-point) nodes gives the cheapest path for an additive cost (pressure travelled,
pumped volume, or time at a flow rate). Ties go to fewer sweeps.
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import Callable

from ..errors import PathError
from .state_diagram import StateDiagram

COSTS = ("pressure", "volume", "time")
COST_UNITS = {"pressure": "kPa", "volume": "mL", "time": "s"}
# Set-points computed as threshold +- margin must count as clearing it despite rounding.
TOLERANCE_KPA = 1e-9


@dataclass(frozen=True)
class Sweep:
    start_kpa: float
    setpoint_kpa: float
    state_before: int
    state_after: int
    crossed: tuple[tuple[int, float], ...]   # (group index, nominal threshold kPa), in order
    cost: float

    @property
    def direction(self) -> str:
        return "+" if self.setpoint_kpa > self.start_kpa else "-"


@dataclass(frozen=True)
class PressurePath:
    start_state: int
    start_kpa: float
    goal_state: int
    goal_kpa: float
    sweeps: tuple[Sweep, ...]
    cost: float
    cost_kind: str

    @property
    def cost_unit(self) -> str:
        return COST_UNITS[self.cost_kind]

    def describe(self, diagram: StateDiagram) -> list[str]:
        """One line per sweep, in the paper's words ("rise above p+_4, ...")."""
        lines = []
        for sweep in self.sweeps:
            verb = "rise" if sweep.direction == "+" else "fall"
            if sweep.crossed:
                group, _ = sweep.crossed[-1]
                sign = "+" if sweep.direction == "+" else "-"
                where = "above" if sweep.direction == "+" else "below"
                what = f"{verb} {where} p{sign}_{diagram.groups[group].delta_mm}"
            else:
                what = f"{verb}"
            lines.append(f"{what} to {sweep.setpoint_kpa:.2f} kPa -> {diagram.label(sweep.state_after)}")
        return lines


def _margins(diagram: StateDiagram, k_sigma: float):
    plus = [(g.p_plus.mean_kpa, k_sigma * g.p_plus.spread_kpa) for g in diagram.groups]
    minus = [(g.p_minus.mean_kpa, k_sigma * g.p_minus.spread_kpa) for g in diagram.groups]
    return plus, minus


def sweep_result(diagram: StateDiagram, state: int, start_kpa: float, setpoint_kpa: float,
                 k_sigma: float) -> tuple[int, tuple[tuple[int, float], ...]] | None:
    """State after a monotone sweep and the thresholds it crosses; None if the set-point sits
    inside some threshold's margin band (neither cleared nor safely short of it)."""
    plus, minus = _margins(diagram, k_sigma)
    rising = setpoint_kpa > start_kpa
    crossed = []
    new_state = state
    for i in range(len(diagram.groups)):
        is_set = state >> i & 1
        if rising and not is_set:
            threshold, margin = plus[i]
            if setpoint_kpa >= threshold + margin - TOLERANCE_KPA:
                crossed.append((i, threshold))
                new_state |= 1 << i
            elif setpoint_kpa > threshold - margin + TOLERANCE_KPA:
                return None
        elif not rising and is_set:
            threshold, margin = minus[i]
            if setpoint_kpa <= threshold - margin + TOLERANCE_KPA:
                crossed.append((i, threshold))
                new_state &= ~(1 << i)
            elif setpoint_kpa < threshold + margin - TOLERANCE_KPA:
                return None
    crossed.sort(key=lambda c: c[1], reverse=not rising)
    return new_state, tuple(crossed)


def _overlap_reasons(diagram: StateDiagram, k_sigma: float) -> list[str]:
    plus, minus = _margins(diagram, k_sigma)
    reasons = []
    for sign, bands in (("+", plus), ("-", minus)):
        for i in range(len(bands)):
            for j in range(i + 1, len(bands)):
                (ti, mi), (tj, mj) = bands[i], bands[j]
                if abs(ti - tj) < mi + mj:
                    di, dj = diagram.groups[i].delta_mm, diagram.groups[j].delta_mm
                    reasons.append(f"p{sign}_{di} = {ti:g} +- {mi:g} kPa and p{sign}_{dj} = {tj:g} "
                                   f"+- {mj:g} kPa overlap at a margin of {k_sigma:g} sigma")
    return reasons


def holdable_interval(diagram: StateDiagram, state: int, k_sigma: float) -> tuple[float, float]:
    """Closed interval (kPa) of pressures at which `state` can be held as a goal: at least the
    margin clear of every group's threshold that would change it (empty if low > high).

    Set groups must stay above their `p-` band, unset groups below their `p+` band; the
    bands of thresholds further out can still reach into the stable interval when thresholds
    are close, so every group counts, not only the two that bound the interval."""
    diagram.check_state(state)
    plus, minus = _margins(diagram, k_sigma)
    low = max((t + m for i, (t, m) in enumerate(minus) if state >> i & 1), default=-math.inf)
    high = min((t - m for i, (t, m) in enumerate(plus) if not state >> i & 1), default=math.inf)
    return low, high


def plan_pressure_path(diagram: StateDiagram, start_state: int, start_kpa: float,
                       goal_state: int, goal_kpa: float = 0.0, *, k_sigma: float = 2.0,
                       cost: str = "pressure",
                       volume_ml: Callable[[int, float], float] | None = None,
                       flow_ml_min: float | None = None,
                       limits_kpa: tuple[float, float] = (-math.inf, math.inf)) -> PressurePath:
    """Cheapest path of monotone sweeps; raises PathError with the reason when there is none."""
    for name, value in (("start pressure", start_kpa), ("goal pressure", goal_kpa),
                        ("k_sigma", k_sigma)):
        if not math.isfinite(value):
            raise PathError(f"{name} must be finite, got {value!r}")
    if k_sigma < 0:
        raise PathError(f"k_sigma must be >= 0, got {k_sigma}")
    if cost not in COSTS:
        raise PathError(f"cost must be one of {', '.join(COSTS)}, got {cost!r}")
    if cost in ("volume", "time") and volume_ml is None:
        raise PathError(f"cost {cost!r} needs the actuator's cavity volume")
    if cost == "time" and not (flow_ml_min is not None and flow_ml_min > 0 and math.isfinite(flow_ml_min)):
        raise PathError(f"cost 'time' needs a positive flow rate, got {flow_ml_min!r}")
    diagram.check_state(start_state)
    diagram.check_state(goal_state)
    low, high = diagram.stable_interval(start_state)
    if not low < start_kpa < high:
        raise PathError(f"start pressure {start_kpa:g} kPa is outside the range "
                        f"({low:g}, {high:g}) kPa where {diagram.label(start_state)} is stable")
    lo_limit, hi_limit = limits_kpa
    if not lo_limit <= goal_kpa <= hi_limit:
        raise PathError(f"goal pressure {goal_kpa:g} kPa is outside the limits [{lo_limit:g}, {hi_limit:g}] kPa")
    goal_low, goal_high = diagram.stable_interval(goal_state)
    hold_low, hold_high = holdable_interval(diagram, goal_state, k_sigma)
    if not (goal_low < goal_kpa < goal_high
            and hold_low - TOLERANCE_KPA <= goal_kpa <= hold_high + TOLERANCE_KPA):
        raise PathError(f"goal pressure {goal_kpa:g} kPa cannot hold {diagram.label(goal_state)}: "
                        f"it must lie in [{hold_low:g}, {hold_high:g}] kPa, at least "
                        f"{k_sigma:g} sigma from the group thresholds")
    plus, minus = _margins(diagram, k_sigma)

    def edge_cost(state, p, new_state, setpoint):
        if cost == "pressure":
            return abs(setpoint - p)
        pumped = abs(float(volume_ml(new_state, setpoint)) - float(volume_ml(state, p)))
        return pumped if cost == "volume" else pumped / flow_ml_min * 60.0

    candidates = sorted({t + m for t, m in plus} | {t - m for t, m in minus} | {goal_kpa})
    candidates = [c for c in candidates if lo_limit <= c <= hi_limit]
    start = (start_state, start_kpa)
    best = {start: (0.0, 0)}
    previous: dict[tuple[int, float], tuple[tuple[int, float], Sweep]] = {}
    queue = [(0.0, 0, start_state, start_kpa)]
    goal = (goal_state, goal_kpa)
    while queue:
        total, n_sweeps, state, p = heapq.heappop(queue)
        node = (state, p)
        if best.get(node, (math.inf, 0)) < (total, n_sweeps):
            continue
        if node == goal:
            break
        for setpoint in candidates:
            if setpoint == p:
                continue
            result = sweep_result(diagram, state, p, setpoint, k_sigma)
            if result is None:
                continue
            new_state, crossed = result
            if setpoint == goal_kpa or crossed:  # a sweep that crosses nothing only ends a path
                if not crossed and (new_state, setpoint) != goal:
                    continue
                step = edge_cost(state, p, new_state, setpoint)
                key = (total + step, n_sweeps + 1)
                target = (new_state, setpoint)
                if key < best.get(target, (math.inf, 0)):
                    best[target] = key
                    previous[target] = (node, Sweep(p, setpoint, state, new_state, crossed, step))
                    heapq.heappush(queue, (key[0], key[1], new_state, setpoint))
    if goal not in best and goal_state not in diagram.reachable_from(start_state):
        why = diagram.unreachable_reason(goal_state) if diagram.is_reachable(start_state) else \
            f"no sequence of snaps leads from {diagram.label(start_state)} to it"
        raise PathError(f"{diagram.label(goal_state)} at {goal_kpa:g} kPa is unreachable from "
                        f"{diagram.label(start_state)} at {start_kpa:g} kPa: {why}")
    if goal not in best:
        reasons = _overlap_reasons(diagram, k_sigma)
        why = "; ".join(reasons) if reasons else "no sequence of sweeps within the pressure limits reaches it"
        raise PathError(f"{diagram.label(goal_state)} at {goal_kpa:g} kPa is unreachable from "
                        f"{diagram.label(start_state)} at {start_kpa:g} kPa: {why}")
    sweeps = []
    node = goal
    while node != start:
        node, sweep = previous[node]
        sweeps.append(sweep)
    sweeps.reverse()
    return PressurePath(start_state, start_kpa, goal_state, goal_kpa, tuple(sweeps),
                        best[goal][0], cost)
