"""The node kinds a scene (and a launch file) can start: shell class, executable, parameters.

`muaori run` builds its in-process graph from this table and the launch files build their
`launch_ros` Node actions from the same table, so the two start the same nodes with the
same parameters. Each kind also has a launcher, scripts/<executable>, installed to
lib/muaori_ros for `ros2 run muaori_ros <executable>`.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class NodeKind:
    name: str                                   # default node name and executable name
    shell: str                                  # "module:Class"
    scene_parameters: tuple[str, ...] = ()      # scene-level keys it takes (design, ...)
    path_parameters: tuple[str, ...] = ()       # parameters holding file paths (resolved)
    port: str | None = None                     # "pump" or "sensor": needs a device port

    def load(self) -> Callable[..., Any]:
        module, _, attribute = self.shell.partition(":")
        return getattr(importlib.import_module(module), attribute)


NODE_KINDS: dict[str, NodeKind] = {kind.name: kind for kind in (
    NodeKind("sim", "muaori_ros.nodes.sim:SimNode", ("design", "library", "seed"), ("library",)),
    NodeKind("pump", "muaori_ros.nodes.pump:PumpNode", port="pump"),
    NodeKind("pressure_sensor", "muaori_ros.nodes.pressure_sensor:PressureSensorNode",
             path_parameters=("calibration_file",), port="sensor"),
    NodeKind("sweep", "muaori_ros.nodes.sweep:SweepNode", ("design", "library"), ("library",)),
    NodeKind("characterise", "muaori_ros.nodes.characterise:CharacteriseNode", ("design", "library"),
             ("library",)),
    NodeKind("replay", "muaori_ros.nodes.replay:ReplayNode", path_parameters=("log",)),
    NodeKind("estimator", "muaori_ros.nodes.estimator:EstimatorNode", ("design", "library"),
             ("library",)),
    NodeKind("planner", "muaori_ros.nodes.planner:PlannerNode", ("design", "library"), ("library",)),
    NodeKind("sequencer", "muaori_ros.nodes.sequencer:SequencerNode", ("design", "library"), ("library",)),
    NodeKind("markers", "muaori_ros.nodes.markers:MarkersNode", ("design", "library"), ("library",)),
    NodeKind("live", "muaori_ros.nodes.live:LiveNode"),
)}
