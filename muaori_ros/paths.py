"""Where the shipped files live: the source tree, a pip install or a colcon install."""
from __future__ import annotations

import sys
from pathlib import Path

_PACKAGE = "muaori_ros"
_SOURCE_ROOT = Path(__file__).resolve().parent.parent


def shipped_dir(folder: str, marker: str, *, ament_package: str = _PACKAGE,
                ament_subdir: str | None = None) -> Path:
    """The shipped folder `folder` that holds `marker`: beside the package in a checkout, else
    share/muaori_ros/<folder> (pip), else <ament_package>'s share/ (colcon), in <ament_subdir>
    (default: <folder>). Raises FileNotFoundError naming every place it looked."""
    candidates = [_SOURCE_ROOT / folder, Path(sys.prefix) / "share" / _PACKAGE / folder]
    try:  # colcon install: share/ of the ament prefix that holds the package
        from ament_index_python.packages import get_package_share_directory  # type: ignore
        share = Path(get_package_share_directory(ament_package))
        candidates.append(share / (folder if ament_subdir is None else ament_subdir))
    except Exception:  # noqa: BLE001 - not a ROS environment, or package not indexed
        pass
    for candidate in candidates:
        if (candidate / marker).exists():
            return candidate
    raise FileNotFoundError(f"cannot find the shipped {folder} folder (looked in: "
                            + ", ".join(str(c) for c in candidates) + ")")


def config_dir() -> Path:
    """The `config/` folder (it holds modules.yaml)."""
    return shipped_dir("config", "modules.yaml")


def default_library_path() -> Path:
    return config_dir() / "modules.yaml"
