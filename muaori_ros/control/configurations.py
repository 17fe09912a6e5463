"""Configurations an actuator can hold, and which of them best meet a target point.

Two sets (docs/model.md, section 4): the paper's discrete configurations (each stable state at
0 kPa, each transition just before and just after its snap) and the continuum of every
holdable pressure along each state's branch. Every configuration here is one the pump can
hold: "just before" a snap means the safety margin short of its threshold, "just after" the
margin past it. So the predicted tip is the tip at the set-point the sequencer drives to,
and the predicted error is the error the run should show.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.actuator import Actuator
from ..model.pressure_path import holdable_interval

KINDS = ("stable", "before", "after", "continuum")
# Continuum refinement stops when the pressure is known to this (kPa): far below what a
# pump with a pressure sensor can hold, so the optimum is not limited by the search.
REFINE_TOLERANCE_KPA = 1e-4


@dataclass(frozen=True)
class Configuration:
    """A holdable (state, pressure) and the model's tip there (mm, base frame)."""

    state: int
    pressure_kpa: float
    kind: str
    tip_mm: tuple[float, float, float]

    def error_mm(self, target_mm) -> float:
        return float(np.linalg.norm(np.asarray(self.tip_mm) - np.asarray(target_mm, dtype=float)))


class ConfigurationSet:
    """The holdable configurations of one actuator for one margin and pressure window.

    Built once (the continuum grid's poses are computed in one batch) and queried for many
    targets."""

    def __init__(self, actuator: Actuator, k_sigma: float, limits_kpa: tuple[float, float],
                 grid_kpa: float = 0.5):
        if not (math.isfinite(grid_kpa) and grid_kpa > 0):
            raise ValueError(f"grid_kpa must be a positive number, got {grid_kpa!r}")
        self.actuator = actuator
        self.k_sigma = k_sigma
        self.limits_kpa = limits_kpa
        self.grid_kpa = grid_kpa
        diagram = actuator.diagram
        self.intervals: dict[int, tuple[float, float]] = {}
        for state in diagram.states:
            low, high = holdable_interval(diagram, state, k_sigma)
            low, high = max(low, limits_kpa[0]), min(high, limits_kpa[1])
            if low <= high:
                self.intervals[state] = (low, high)
        self.discrete = self._discrete()
        self._grid_states, self._grid_pressures, self._grid_tips = self._grid()

    # -- the paper's configurations, at holdable set-points ------------------------------------
    def holds(self, state: int, pressure_kpa: float) -> bool:
        interval = self.intervals.get(state)
        return interval is not None and interval[0] <= pressure_kpa <= interval[1]

    def _discrete(self) -> tuple[Configuration, ...]:
        diagram = self.actuator.diagram
        wanted: list[tuple[int, float, str]] = []
        for point in diagram.configurations():
            if point.kind == "stable":
                wanted.append((point.state, 0.0, "stable"))
                continue
            transition = point.transition
            margin = max(self.k_sigma * (diagram.groups[g].p_plus if transition.direction == "+"
                                         else diagram.groups[g].p_minus).spread_kpa
                         for g in transition.groups)
            if point.kind == "before":
                # the end of the source state's holdable interval on the snap's side
                interval = self.intervals.get(transition.source)
                if interval is None:
                    continue
                pressure = interval[1] if transition.direction == "+" else interval[0]
                if abs(pressure - transition.threshold_kpa) > margin + 1e-9:
                    continue  # another band ends the interval first: not "just before" this snap
            else:
                pressure = transition.threshold_kpa + (margin if transition.direction == "+" else -margin)
            wanted.append((point.state, pressure, point.kind))
        wanted = [w for w in wanted if self.holds(w[0], w[1])]
        if not wanted:
            return ()
        _, tips = self.actuator.poses([w[0] for w in wanted], [w[1] for w in wanted])
        return tuple(Configuration(s, float(p), kind, tuple(map(float, tip)))
                     for (s, p, kind), tip in zip(wanted, tips))

    # -- the continuum --------------------------------------------------------------------------
    def _grid(self):
        """Grid over each holdable interval, plus the key pressures (kinks of the model)."""
        keys = sorted({p for t in self.actuator.module_types
                       for p in t.key_pressures_kpa.values()})
        states, pressures = [], []
        for state, (low, high) in self.intervals.items():
            count = max(2, int(math.ceil((high - low) / self.grid_kpa)) + 1)
            points = np.linspace(low, high, count) if high > low else np.array([low])
            points = np.unique(np.concatenate([points, [k for k in keys if low <= k <= high]]))
            states.append(np.full(len(points), state))
            pressures.append(points)
        if not states:
            return np.empty(0, int), np.empty(0), np.empty((0, 3))
        states, pressures = np.concatenate(states), np.concatenate(pressures)
        _, tips = self.actuator.poses(states, pressures)
        return states, pressures, tips

    def grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(states, pressures kPa, tips mm) of the continuum grid."""
        return self._grid_states, self._grid_pressures, self._grid_tips

    def _refine(self, state: int, target: np.ndarray, low: float, high: float, start: float) -> Configuration:
        def distance(p):
            return float(np.linalg.norm(self.actuator.pose(state, p).tip_mm - target))
        best_p = start
        if high > low:
            from scipy.optimize import minimize_scalar   # when needed: node start-up pays no scipy
            result = minimize_scalar(distance, bounds=(low, high), method="bounded",
                                     options={"xatol": REFINE_TOLERANCE_KPA})
            if result.success and distance(result.x) <= distance(start):
                best_p = float(result.x)
        tip = self.actuator.pose(state, best_p).tip_mm
        return Configuration(state, best_p, "continuum", tuple(map(float, tip)))

    def _state_optimum(self, state: int, target: np.ndarray, distances: np.ndarray) -> Configuration:
        states, pressures, _ = self.grid()
        index = np.flatnonzero(states == state)
        best = index[np.argmin(distances[index])]
        position = int(np.searchsorted(index, best))
        # refine between the grid neighbours: the distance is smooth between them
        below = pressures[index[max(position - 1, 0)]]
        above = pressures[index[min(position + 1, len(index) - 1)]]
        return self._refine(state, target, float(below), float(above), float(pressures[best]))

    def continuum_optima(self, target_mm) -> list[Configuration]:
        """Per state, the holdable pressure whose tip is nearest the target (refined)."""
        target = np.asarray(target_mm, dtype=float)
        distances = np.linalg.norm(self.grid()[2] - target, axis=-1)
        return [self._state_optimum(state, target, distances) for state in self.intervals]

    def nearest(self, target_mm, continuum: bool = True) -> tuple[float, Configuration] | None:
        """(error, configuration) nearest the target: what `ranked` puts first, refined only in
        the state whose grid comes nearest (cheaper when only the best one matters)."""
        target = np.asarray(target_mm, dtype=float)
        candidates = list(self.discrete)
        states = self.grid()[0]
        if continuum and len(states):
            distances = np.linalg.norm(self.grid()[2] - target, axis=-1)
            candidates.append(self._state_optimum(int(states[np.argmin(distances)]), target, distances))
        if not candidates:
            return None
        return min(((c.error_mm(target), c) for c in candidates), key=lambda item: item[0])

    def ranked(self, target_mm, continuum: bool = True) -> list[tuple[float, Configuration]]:
        """Candidates nearest first: the discrete set, and with `continuum` the refined optima
        of every state and then every grid point (fallbacks when a better one is infeasible)."""
        target = np.asarray(target_mm, dtype=float)
        candidates = list(self.discrete)
        if continuum:
            candidates += self.continuum_optima(target)
            states, pressures, tips = self.grid()
            candidates += [Configuration(int(s), float(p), "continuum", tuple(map(float, tip)))
                           for s, p, tip in zip(states, pressures, tips)]
        ranked = [(c.error_mm(target), c) for c in candidates]
        ranked.sort(key=lambda item: item[0])
        return ranked
