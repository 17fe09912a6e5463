"""Where the shipped configuration lives: the source tree, a pip install or a colcon install."""
from __future__ import annotations

import sys
from pathlib import Path

_PACKAGE = "muaori_ros"


def config_dir() -> Path:
    """The `config/` folder: beside the package in a checkout, else share/muaori_ros/config."""
    candidates = [Path(__file__).resolve().parent.parent / "config",
                  Path(sys.prefix) / "share" / _PACKAGE / "config"]
    try:  # colcon install: share/ of the ament prefix that holds this package
        from ament_index_python.packages import get_package_share_directory  # type: ignore
        candidates.append(Path(get_package_share_directory(_PACKAGE)) / "config")
    except Exception:  # noqa: BLE001 - not a ROS environment, or package not indexed
        pass
    for candidate in candidates:
        if (candidate / "modules.yaml").is_file():
            return candidate
    raise FileNotFoundError(
        "cannot find the muaori_ros config folder (looked in: "
        + ", ".join(str(c) for c in candidates) + ")")


def default_library_path() -> Path:
    return config_dir() / "modules.yaml"
