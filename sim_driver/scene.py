"""The simulator's plant setup: design, plant parameters, faults, sensor model and seed, from one mapping.

A scene file is a run scene (muaori_ros.scene, config/scenes/); its sim node's parameters
are turned into this mapping by `muaori_ros.nodes.sim.plant_scene`, for the node and for
`muaori serve-sim --scene` alike. The mapping's keys (all but `design` optional):

    design: "[2//3;4//6]"
    library: path/to/modules.yaml
    seed: 3
    plant: {tube_resistance_kpa_s_per_ml: 6.4, syringe_capacity_ml: 60, mode: auto, ...}
    faults: {leak_ml_min: 0.2, stall_at_pumped_ml: 25, break_unit: 1, break_pressure_kpa: 40}
    sensor: {output: digital, noise_kpa: 0.05, zero_offset_kpa: 0.3,
             faults: {dropouts_s: [[10, 12]], stuck_high_s: [[30, 31]]}}

Keys are the dataclasses' field names; an unknown key is refused with the allowed ones, so a
typo never falls back to a default silently.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from muaori_ros.errors import SimulationError
from muaori_ros.model.actuator import Actuator, load_actuator

from .parameters import Faults, PlantParameters, check_seed
from .plant import Plant
from .sensor import SensorFaults, SensorModel

_TUPLE_FIELDS = {"thresholds_kpa", "initial_unit_states", "dropouts_s", "stuck_high_s"}


@dataclass(frozen=True)
class Scene:
    actuator: Actuator
    plant_parameters: PlantParameters = field(default_factory=PlantParameters)
    sensor: SensorModel = field(default_factory=SensorModel)
    seed: int = 0

    def plant(self) -> Plant:
        return Plant(self.actuator, self.plant_parameters, seed=self.seed)


def _build(cls, node: Any, where: str, **nested):
    if node is None:
        node = {}
    if not isinstance(node, dict):
        raise SimulationError(f"scene {where}: expected a mapping, got {type(node).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(node) - set(names))
    if unknown:
        raise SimulationError(f"scene {where}: unknown key '{unknown[0]}' (allowed: "
                              + ", ".join(names) + ")")
    values = {}
    for key, value in node.items():
        if key in _TUPLE_FIELDS and isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        values[key] = value
    values.update(nested)
    try:
        return cls(**values)
    except TypeError as exc:
        raise SimulationError(f"scene {where}: {exc}") from exc


def scene_from_mapping(data: Any, origin: str = "<memory>") -> Scene:
    """Validate a scene read from YAML (every number is checked again by the plant)."""
    if not isinstance(data, dict):
        raise SimulationError(f"scene {origin}: expected a mapping at the top level")
    allowed = ("design", "library", "seed", "plant", "faults", "sensor")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise SimulationError(f"scene {origin}: unknown key '{unknown[0]}' (allowed: "
                              + ", ".join(allowed) + ")")
    if "design" not in data:
        raise SimulationError(f"scene {origin}: missing key 'design'")
    seed = check_seed(data.get("seed", 0), f"scene {origin}: seed")
    actuator = load_actuator(str(data["design"]), data.get("library"))
    faults = _build(Faults, data.get("faults"), "faults")
    parameters = _build(PlantParameters, data.get("plant"), "plant", faults=faults)
    sensor_node = dict(data.get("sensor") or {})
    sensor_faults = _build(SensorFaults, sensor_node.pop("faults", None), "sensor.faults")
    sensor = _build(SensorModel, sensor_node, "sensor", faults=sensor_faults)
    parameters.check(len(actuator.design))
    return Scene(actuator, parameters, sensor, seed)
