"""Launch the lab bench (pump and pressure sensor on serial ports): `ros2 launch muaori_ros hardware.launch.py`."""
from muaori_ros.launching import scene_launch_description


def generate_launch_description():
    return scene_launch_description(default_scene="hardware")
