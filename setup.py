"""ament_python glue: colcon on ROS 2 Jazzy builds this tree with `setup.py`.

Metadata, dependencies and the one console script (`muaori`) live in pyproject.toml. This
file adds `python_requires` (pyproject declares `requires-python` dynamic: given there,
setuptools turns it into a SpecifierSet, whose repr colcon's setup.py introspection cannot
`ast.literal_eval`; given here it stays a string, and wheels still carry `Requires-Python`)
and the files colcon installs beside the Python package: the ament resource marker,
package.xml, config, msg_defs and launch under share/muaori_ros/, and the node launchers of
scripts/ under lib/muaori_ros/, where `ros2 run muaori_ros <node>` looks. They are data files,
not console scripts, so `pip install` puts no generic `planner` or `sim` on PATH.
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
    python_requires=">=3.10",  # pyproject.toml: dynamic = ["requires-python"]
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *tree("config"),
        *tree("msg_defs"),
        *(tree("launch") if (HERE / "launch").is_dir() else []),
        (f"lib/{PACKAGE}", sorted(p.relative_to(HERE).as_posix()
                                  for p in (HERE / "scripts").iterdir() if p.is_file())),
    ],
)
