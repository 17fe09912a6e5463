"""ROS 2 launch glue: a scene's node list as launch_ros Node actions.

The launch files in launch/ call `scene_launch_description`; the nodes and parameters come
from `muaori_ros.scene.scene_nodes`, the same list `muaori run` starts in-process. launch
and launch_ros are imported only when a launch description is built (a ROS machine).
"""
from __future__ import annotations

from .errors import SceneError
from .scene import load_scene, scene_nodes

PACKAGE = "muaori_ros"


def launch_node_specs(scene_spec: str) -> list[tuple[str, str, dict]]:
    """(name, executable, parameters) of every node a launch of this scene starts."""
    scene = load_scene(scene_spec)
    if scene.hardware == "twins":
        raise SceneError(f"scene {scene.name}: the in-process serial twins exist only under "
                         "`muaori run`; launch a sim or serial scene")
    return scene_nodes(scene)


def scene_launch_description(default_scene: str):
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    def nodes(context):
        spec = LaunchConfiguration("scene").perform(context)
        return [Node(package=PACKAGE, executable=executable, name=name,
                     parameters=[parameters], output="screen")
                for name, executable, parameters in launch_node_specs(spec)]

    return LaunchDescription([
        DeclareLaunchArgument("scene", default_value=default_scene,
                              description="scene YAML file or shipped scene name (config/scenes)"),
        OpaqueFunction(function=nodes),
    ])
