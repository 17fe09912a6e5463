"""Scenes: which nodes run, with which parameters, on which hardware, for how long.

A scene file (`config/scenes/*.yaml`) names the design and library, the hardware (`sim`:
the sim node stands in for pump and sensor; `twins`: the real drivers talk to the serial
twins on the simulator's plant, in real time; `serial`: real ports), the nodes it needs
and the run length. A twins scene may give its plant in `twin:`, with the sim node's
parameters (its `library` is the modules the twins simulate, its `seed` their draw); its
graph then runs on the plant's time (`twin_time_scale` times the wall), so its `duration_s`,
stamps and node periods are plant seconds. With `twin_clock: simulated` the graph owns a
simulated clock instead and the plant and the twins read it: the drivers still speak their
serial protocols to the twins, but a run goes as fast as the machine allows and a loaded
machine makes it slower, never different (only the drivers' reply timeouts stay on the wall). Nodes it does not name are not started. Each node's parameters are, in
order of precedence: the scene's inline `parameters`, its `parameter_files` (ROS YAML form,
relative to config/), the scene-level design/library/seed for the kinds that take them, and
lowest, the scene's shared `parameters` and `parameter_files` (config/params/stack.yaml: what
several nodes must agree on), which every node gets and each takes those it declares.

`scene_nodes()` is the one list both `muaori run` and the launch files start.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import SceneError
from .nodes.registry import NODE_KINDS, NodeKind
from .paths import config_dir
from .runtime.params import WILDCARD, load_parameter_file, node_parameters
from .yaml_file import read_yaml, unknown_key_message

HARDWARE = ("sim", "twins", "serial")
TWIN_CLOCKS = ("wall", "simulated")
SCENE_KEYS = {"name", "description", "design", "library", "seed", "duration_s", "hardware",
              "nodes", "until", "twin_time_scale", "twin_clock", "twin", "parameters", "parameter_files"}
NODE_KEYS = {"kind", "parameters", "parameter_files"}


@dataclass(frozen=True)
class SceneNode:
    name: str
    kind: NodeKind
    parameters: dict[str, Any]


@dataclass(frozen=True)
class Scene:
    name: str
    path: Path
    design: str
    library: str
    seed: int
    duration_s: float
    hardware: str
    nodes: tuple[SceneNode, ...]
    until: str | None = None
    twin_time_scale: float = 1.0
    description: str = ""
    raw: dict = field(default_factory=dict, repr=False)
    # Parameters given to every node (the scene's own `parameters` and the wildcard `/**`
    # entries of its `parameter_files`): each node takes those it declares, as under ROS.
    shared_parameters: frozenset = frozenset()
    # The twins' plant as sim node parameters (None: the scene's design, library and seed).
    twin: dict[str, Any] | None = None
    twin_clock: str = "wall"      # "simulated": the graph's clock drives plant and twins

    def twin_parameter(self, name: str, default: Any, description: str = "") -> Any:
        """One parameter of the twins' plant (`twin:`, then the scene's design and seed)."""
        if self.twin and name in self.twin:
            return self.twin[name]
        scene_level = {"design": self.design, "library": self.library, "seed": self.seed}
        return scene_level[name] if scene_level.get(name) not in (None, "") else default


def scene_path(spec: str | Path) -> Path:
    """A scene file path, or the name of a shipped scene (`demo` -> config/scenes/demo.yaml)."""
    path = Path(spec)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        if not path.is_file():
            raise SceneError(f"scene file {path} does not exist")
        return path
    shipped = config_dir() / "scenes" / f"{spec}.yaml"
    if not shipped.is_file():      # (a folder named like a shipped scene, e.g. a run's, is not one)
        if path.is_dir():
            raise SceneError(f"scene {path} is a folder, not a scene file")
        raise SceneError(f"no scene {spec!r}: give a YAML file or one of {', '.join(shipped_scenes())}")
    return shipped


def shipped_scenes() -> list[str]:
    """The names of the scenes shipped in config/scenes/."""
    return sorted(p.stem for p in (config_dir() / "scenes").glob("*.yaml"))


def _resolve(value: str, base: Path) -> str:
    if not value:
        return value
    path = Path(value).expanduser()
    return str(path if path.is_absolute() else (base / path).resolve())


def load_scene(spec: str | Path) -> Scene:
    path = scene_path(spec)
    raw = read_yaml(path, SceneError, "scene")
    if not isinstance(raw, dict):
        raise SceneError(f"scene {path}: expected a mapping at the top")
    unknown = sorted(str(key) for key in set(raw) - SCENE_KEYS)
    if unknown:
        raise SceneError(f"scene {path}: {unknown_key_message(unknown[0], sorted(SCENE_KEYS))}")
    hardware = raw.get("hardware", "sim")
    if hardware not in HARDWARE:
        raise SceneError(f"scene {path}: hardware must be one of {', '.join(HARDWARE)}, got {hardware!r}")
    duration = raw.get("duration_s")
    if not isinstance(duration, (int, float)) or isinstance(duration, bool) \
            or not math.isfinite(duration) or duration <= 0:
        raise SceneError(f"scene {path}: duration_s must be a positive number of seconds, got {duration!r}")
    seed = raw.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise SceneError(f"scene {path}: seed must be an integer, got {seed!r}")
    scale = raw.get("twin_time_scale", 1.0)
    if not isinstance(scale, (int, float)) or not scale > 0:
        raise SceneError(f"scene {path}: twin_time_scale must be > 0, got {scale!r}")
    twin_clock = raw.get("twin_clock", "wall")
    if twin_clock not in TWIN_CLOCKS or (twin_clock != "wall" and hardware != "twins"):
        raise SceneError(f"scene {path}: twin_clock must be one of {', '.join(TWIN_CLOCKS)} "
                         f"(hardware: twins only), got {twin_clock!r}")
    nodes_raw = raw.get("nodes")
    if not isinstance(nodes_raw, dict) or not nodes_raw:
        raise SceneError(f"scene {path}: 'nodes' must map node names to their settings")
    base = path.parent
    shared_files = [load_parameter_file(_parameter_file(file, base))
                    for file in _listed(raw.get("parameter_files"), f"scene {path}: parameter_files")]
    shared_inline = raw.get("parameters") or {}
    if not isinstance(shared_inline, dict):
        raise SceneError(f"scene {path}: parameters must be a mapping")
    shared_names = set(shared_inline)
    for document in shared_files:
        shared_names |= set(document.get(WILDCARD, {}))
    scene_values = {"design": str(raw.get("design", "")),
                    "library": _resolve(str(raw.get("library") or ""), base), "seed": seed}
    nodes = []
    for name, body in nodes_raw.items():
        body = body or {}
        if not isinstance(body, dict) or set(body) - NODE_KEYS:
            raise SceneError(f"scene {path}: node {name!r} takes only {', '.join(sorted(NODE_KEYS))}")
        kind_name = body.get("kind", name)
        if kind_name not in NODE_KINDS:
            raise SceneError(f"scene {path}: node {name!r}: unknown kind {kind_name!r} "
                             f"(known: {', '.join(NODE_KINDS)})")
        kind = NODE_KINDS[kind_name]
        if kind.port and hardware == "sim":
            raise SceneError(f"scene {path}: node {name!r} drives hardware; with hardware: sim "
                             "the sim node stands in for it (or use hardware: twins / serial)")
        parameters: dict[str, Any] = {}
        for document in shared_files:      # as ROS passes the file to every node
            parameters.update(node_parameters(document, name))
        parameters.update(shared_inline)
        for key in kind.scene_parameters:
            if scene_values[key] not in ("", None):
                parameters[key] = scene_values[key]
        for file in body.get("parameter_files", []) or []:
            parameters.update(node_parameters(load_parameter_file(_parameter_file(file, base)), name))
        inline = body.get("parameters", {}) or {}
        if not isinstance(inline, dict):
            raise SceneError(f"scene {path}: node {name!r}: parameters must be a mapping")
        parameters.update(inline)
        for key in kind.path_parameters:
            if isinstance(parameters.get(key), str):
                parameters[key] = _resolve(parameters[key], base)
        nodes.append(SceneNode(str(name), kind, parameters))
    twin = _twin_settings(raw.get("twin"), path, hardware)
    until = raw.get("until")
    if until is not None and until not in nodes_raw:
        raise SceneError(f"scene {path}: until names {until!r}, which is not one of its nodes")
    if hardware == "sim" and "sim" not in {n.kind.name for n in nodes} and \
            {"pump", "pressure_sensor"} & {n.kind.name for n in nodes}:
        raise SceneError(f"scene {path}: hardware: sim needs the sim node")
    return Scene(str(raw.get("name", path.stem)), path, scene_values["design"],
                 scene_values["library"], seed, float(duration), hardware, tuple(nodes),
                 until, float(scale), str(raw.get("description", "")), raw, frozenset(shared_names),
                 twin, twin_clock)


def _listed(value: Any, what: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise SceneError(f"{what} must be a list of files")
    return value


def _parameter_file(file: str, base: Path) -> Path:
    """A parameter file named in a scene: under config/ (params/...), else beside the scene."""
    file_path = Path(file) if Path(file).is_absolute() else config_dir() / file
    return file_path if file_path.is_file() else base / file


def _twin_settings(node: Any, path: Path, hardware: str) -> dict[str, Any] | None:
    """A twins scene's `twin:` mapping: sim node parameters for its plant, checked against
    the sim node's own list (a typo is refused, not ignored)."""
    if node is None:
        return None
    if hardware != "twins":
        raise SceneError(f"scene {path}: 'twin' sets the serial twins' plant; hardware is {hardware}")
    if not isinstance(node, dict):
        raise SceneError(f"scene {path}: twin must map sim node parameters to values")
    from .nodes.sim import plant_scene
    asked: list[str] = []     # the names the sim node reads (its defaults build a plant)
    plant_scene(lambda name, default, _description: asked.append(name) or default, "names")
    unknown = sorted(set(node) - set(asked))
    if unknown:
        raise SceneError(f"scene {path}: twin: {unknown_key_message(unknown[0], sorted(asked))}")
    settings = dict(node)
    if isinstance(settings.get("library"), str):
        settings["library"] = _resolve(settings["library"], path.parent)
    return settings


def with_library(scene: Scene, library: str | Path) -> Scene:
    """The scene with `library` for every node that takes one (the sim node's plant, and the
    twins' plant, included): `muaori run --library`, a lab's own modules everywhere."""
    from dataclasses import replace
    path = str(Path(library).expanduser().resolve())
    nodes = tuple(replace(node, parameters={**node.parameters, "library": path})
                  if "library" in node.kind.scene_parameters else node for node in scene.nodes)
    twin = {**scene.twin, "library": path} if scene.twin is not None else None
    return replace(scene, library=path, nodes=nodes, twin=twin)


def scene_nodes(scene: Scene) -> list[tuple[str, str, dict[str, Any]]]:
    """(node name, executable, parameters) for every node the scene starts: what the launch
    files hand to launch_ros and what `muaori run` builds in-process."""
    return [(node.name, node.kind.name, dict(node.parameters)) for node in scene.nodes]


def node_parameter_document(scene: Scene, name: str, parameters: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """One node's parameters as a ROS parameter file gives them: the scene's shared names under
    `/**` (each node takes those it declares, as from config/params/stack.yaml), the rest
    under the node's own name, so a misspelt name of its own is refused by the node."""
    from .runtime.params import WILDCARD
    shared = {k: v for k, v in parameters.items() if k in scene.shared_parameters}
    own = {k: v for k, v in parameters.items() if k not in shared}
    return {WILDCARD: shared, name: own} if shared else {name: own}
