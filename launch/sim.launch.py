"""Launch a scene on the simulator (default: the demo scene): `ros2 launch muaori_ros sim.launch.py`."""
from muaori_ros.launching import scene_launch_description


def generate_launch_description():
    return scene_launch_description(default_scene="demo")
