"""ROS 2 launch glue: a scene's node list as launch_ros Node actions.

The launch files in launch/ call `scene_launch_description`; the nodes and parameters come
from `muaori_ros.scene.scene_nodes`, the same list `muaori run` starts in-process (the scene's
shared parameters, config/params/stack.yaml, included in each node's). launch and launch_ros
are imported only when a launch description is built (a ROS machine).

Launch arguments:
- `scene` (a shipped scene name or a YAML file);
- `tour` (true/false, default true): false starts the planner without the scene's own
  targets, waiting for targets on /muaori/target and reach goals: a lab bench's graph. A
  second planner (`ros2 run muaori_ros planner`) beside a launched one would plan the same
  target differently and both would publish /muaori/plan: use this instead;
- `time_scale` (default 0: the wall clock): on a sim scene, the sim node owns the time and
  runs that many times faster than the wall (/clock); every other node follows it.

Every node is bound to the launch process (muaori_ros.runtime.lifeline): if `ros2 launch`
dies without stopping them (SIGKILL), they stop.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

from .errors import SceneError
from .runtime.lifeline import PARENT_ENV
from .runtime.params import dump_parameters
from .scene import load_scene, node_parameter_document, scene_nodes

PACKAGE = "muaori_ros"
TOUR_PARAMETERS = ("targets_mm", "target_states")
TRUE, FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def launch_node_specs(scene_spec: str, tour: bool = True,
                      time_scale: float = 0.0) -> list[tuple[str, str, dict[str, Any]]]:
    """(name, executable, parameters) of every node a launch of this scene starts."""
    return _node_specs(load_scene(scene_spec), tour, time_scale)


def launch_parameter_files(scene_spec: str, folder: Path, tour: bool = True,
                           time_scale: float = 0.0) -> list[tuple[str, str, Path]]:
    """(name, executable, parameter file) of every node a launch of this scene starts.

    launch_ros writes a dict of parameters under `/**`, where a node takes what it declares
    and ignores the rest: a misspelt parameter in a scene would pass unseen. A file of our own
    puts the node's own names under its name (refused by the node when it does not declare
    them) and only the scene's shared ones under `/**`, as RosGraph and `muaori run` do."""
    scene = load_scene(scene_spec)
    files = []
    for name, executable, parameters in _node_specs(scene, tour, time_scale):
        path = folder / f"{name}.params.yaml"
        path.write_text(dump_parameters(node_parameter_document(scene, name, parameters)))
        files.append((name, executable, path))
    return files


def _node_specs(scene, tour: bool, time_scale: float) -> list[tuple[str, str, dict[str, Any]]]:
    if scene.hardware == "twins":
        raise SceneError(f"scene {scene.name}: the in-process serial twins exist only under "
                         "`muaori run`; launch a sim or serial scene")
    if time_scale < 0 or time_scale != time_scale:
        raise SceneError(f"time_scale must be >= 0 (0: the wall clock), got {time_scale}")
    if time_scale and scene.hardware != "sim":
        raise SceneError(f"scene {scene.name} drives real hardware: it runs on the wall clock "
                         "(time_scale applies to sim scenes)")
    specs = []
    for name, executable, parameters in scene_nodes(scene):
        parameters = dict(parameters)
        if not tour and executable == "planner":
            parameters.update({key: "" for key in TOUR_PARAMETERS})
        if time_scale:
            if executable == "sim":
                parameters.update(publish_clock=True, time_scale=float(time_scale))
            else:
                parameters["use_sim_time"] = True
        specs.append((name, executable, parameters))
    return specs


def parse_flag(text: str, name: str) -> bool:
    if text.strip().lower() in TRUE:
        return True
    if text.strip().lower() in FALSE:
        return False
    raise SceneError(f"launch argument {name} must be true or false, got {text!r}")


def scene_launch_description(default_scene: str):
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def nodes(context):
        spec = LaunchConfiguration("scene").perform(context)
        tour = parse_flag(LaunchConfiguration("tour").perform(context), "tour")
        try:
            scale = float(LaunchConfiguration("time_scale").perform(context))
        except ValueError:
            raise SceneError("launch argument time_scale must be a number") from None
        folder = Path(tempfile.mkdtemp(prefix="muaori_launch_"))   # as launch_ros's own files
        return [Node(package=PACKAGE, executable=executable, name=name,
                     parameters=[str(path)], output="screen",
                     additional_env={PARENT_ENV: str(os.getpid())})
                for name, executable, path in launch_parameter_files(spec, folder, tour, scale)]

    return LaunchDescription([
        DeclareLaunchArgument("scene", default_value=default_scene,
                              description="scene YAML file or shipped scene name (config/scenes)"),
        DeclareLaunchArgument("tour", default_value="true",
                              description="false: the planner waits for targets instead of "
                                          "running the scene's own (a lab bench)"),
        DeclareLaunchArgument("time_scale", default_value="0",
                              description="sim scenes: simulated seconds per wall second "
                                          "(0: the wall clock)"),
        OpaqueFunction(function=nodes),
    ])
