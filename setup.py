"""ament_python glue: colcon on ROS 2 Jazzy builds this tree with `setup.py`.

Metadata, dependencies and console scripts live in pyproject.toml; this file only adds the
files colcon installs into share/ (the ament resource marker, package.xml, config, launch).
"""
from pathlib import Path

from setuptools import setup

PACKAGE = "muaori_ros"
HERE = Path(__file__).parent


def tree(folder: str) -> list[tuple[str, list[str]]]:
    """(install dir, files) pairs mirroring `folder` under share/muaori_ros/."""
    entries: dict[str, list[str]] = {}
    for path in sorted((HERE / folder).rglob("*")):
        if path.is_file():
            rel = path.relative_to(HERE)
            entries.setdefault(f"share/{PACKAGE}/{rel.parent.as_posix()}", []).append(rel.as_posix())
    return sorted(entries.items())


setup(
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *tree("config"),
        *tree("msg_defs"),
        *(tree("launch") if (HERE / "launch").is_dir() else []),
    ],
)
