"""Which (state, pressure) points count as a design's configurations, and their order on a fall.

The paper scores a design at its discrete configurations (each stable state at rest, and
either side of every snap). Every pressure along every branch is reachable too, so the
continuous set adds points sampled along each state's stable interval. The ordered
objective (paper Fig. S17) needs to know which configurations follow which on one monotone
decrease of pressure: `descent_reach`.
"""
from __future__ import annotations

import numpy as np

from ..errors import MuaoriError
from ..model.library import ModuleLibrary
from ..model.state_diagram import ConfigurationPoint, StateDiagram

# Two pressures closer than this are the same point (thresholds are given to 0.1 kPa).
PRESSURE_TOLERANCE_KPA = 1e-9
CONFIGURATION_SETS = ("discrete", "continuous")


def discrete_configurations(diagram: StateDiagram) -> tuple[ConfigurationPoint, ...]:
    """The paper's set: stable states at 0 kPa, then both sides of every snap."""
    return diagram.configurations()


class ContinuousConfigurations:
    """The discrete set plus `samples_per_state` pressures spread over each state's interval.

    A state with no threshold on one side is sampled up to the most extreme key pressure of
    the library's module types: past the last key every module holds its end pose, so
    pressures further out add no new tip.
    """

    def __init__(self, library: ModuleLibrary, samples_per_state: int = 9):
        if not 2 <= samples_per_state <= 200:
            raise MuaoriError(f"samples per state must be 2..200, got {samples_per_state}")
        self.samples_per_state = samples_per_state
        pressures = [p for t in library.types.values() for p in t.key_pressures_kpa.values()]
        self.lowest_kpa, self.highest_kpa = min(pressures), max(pressures)

    def __call__(self, diagram: StateDiagram) -> tuple[ConfigurationPoint, ...]:
        points = list(diagram.configurations())
        for state in diagram.reachable_states:
            low, high = diagram.stable_interval(state)
            low, high = max(low, self.lowest_kpa), min(high, self.highest_kpa)
            taken = [p.pressure_kpa for p in points if p.state == state]
            for pressure in np.linspace(low, high, self.samples_per_state):
                if all(abs(pressure - q) > PRESSURE_TOLERANCE_KPA for q in taken):
                    points.append(ConfigurationPoint(state, "sweep", float(pressure)))
        return tuple(points)


def configuration_set(name: str, library: ModuleLibrary, samples_per_state: int = 9):
    if name == "discrete":
        return discrete_configurations
    if name == "continuous":
        return ContinuousConfigurations(library, samples_per_state)
    raise MuaoriError(f"configurations must be one of {', '.join(CONFIGURATION_SETS)}, got {name!r}")


def descent_segments(diagram: StateDiagram, state: int, pressure_kpa: float):
    """(state, lowest kPa, highest kPa) held on a monotone fall from (state, pressure)."""
    segments, upper = [], pressure_kpa
    while True:
        fall = diagram.fall(state)
        lower = fall.threshold_kpa if fall is not None else -np.inf
        segments.append((state, lower, upper))
        if fall is None:
            return segments
        state, upper = fall.target, fall.threshold_kpa


def descent_reach(diagram: StateDiagram, points) -> np.ndarray:
    """reach[a, c]: configuration c is passed on a monotone fall of pressure from a (c = a too).

    A fall is deterministic, so what follows c on it also follows a: targets met in order
    along decreasing pressure are a chain of consecutive `reach` pairs.
    """
    reach = np.zeros((len(points), len(points)), dtype=bool)
    for a, start in enumerate(points):
        for state, lower, upper in descent_segments(diagram, start.state, start.pressure_kpa):
            for c, point in enumerate(points):
                if (point.state == state and lower - PRESSURE_TOLERANCE_KPA <= point.pressure_kpa
                        <= upper + PRESSURE_TOLERANCE_KPA):
                    reach[a, c] = True
    return reach
