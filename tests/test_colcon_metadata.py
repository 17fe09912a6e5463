"""colcon's ament_python build reads setup.py's configuration as Python literals.

colcon (colcon-python-setup-py) runs `setup.py` up to the end of configuration in a child
interpreter, prints the distribution's attributes and metadata with `repr` and reads them back
with `ast.literal_eval`. Any value without a literal repr (a SpecifierSet, which setuptools makes
from pyproject's `requires-python`) fails the whole `colcon build` for the package. This runs
the same introspection on our tree, with the setuptools installed here.
"""
import ast
import subprocess
import sys
import tomllib
from pathlib import Path

from tests.conftest import ROOT

INTROSPECT = """
import sys
from distutils.core import run_setup
dist = run_setup("setup.py", script_args=("--dry-run",), stop_after="config")
attributes = {key: value for key, value in vars(dist).items()
              if not key.startswith("_") and not callable(value)
              and key not in ("cmdclass", "distclass", "ext_modules", "metadata")
              and key not in dist.display_option_names}
metadata = {key: value for key, value in vars(dist.metadata).items()
            if key not in ("license_files", "provides_extras")}
sys.stdout.write(repr({"attributes": attributes, "metadata": metadata}))
"""


def introspect():
    done = subprocess.run([sys.executable, "-c", INTROSPECT], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=True)
    return ast.literal_eval(done.stdout)   # what colcon does; a SyntaxError here fails colcon


def test_setup_configuration_reads_back_as_literals_with_python_requires_kept():
    config = introspect()
    assert config["metadata"]["name"] == "muaori_ros"
    assert config["attributes"]["python_requires"] == ">=3.10"
    assert config["metadata"]["python_requires"] == ">=3.10"
    assert config["attributes"]["entry_points"] == {"console_scripts": ["muaori = muaori_ros.cli:main"]}
    data_files = dict(config["attributes"]["data_files"])
    assert "scripts/planner" in data_files["lib/muaori_ros"]


def test_requires_python_comes_from_setup_py_only():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert "requires-python" not in project and "requires-python" in project["dynamic"]


WHEEL_TARGET_CHECK = """
cmake_minimum_required(VERSION 3.20)
project(muaori_wheel_check C)
include("{fix}")
find_package(builtin_interfaces REQUIRED)
file(WRITE "${{CMAKE_CURRENT_BINARY_DIR}}/check.c" "int muaori_check(void) {{ return 0; }}\\n")
add_library(muaori_check SHARED "${{CMAKE_CURRENT_BINARY_DIR}}/check.c")
target_link_libraries(muaori_check builtin_interfaces::builtin_interfaces__rosidl_generator_py)
"""


def test_a_target_of_the_pypi_wheels_configures_as_under_colcon(tmp_path):
    """What stopped `colcon build` of muaori_msgs with the wheels: a target linking the wheels'
    builtin_interfaces Python target, which names the include folders of the machine the wheels
    were built on (/opt/python/cp311-cp311/...). A plain cmake configure and generate, as colcon
    runs it, of a project using the same fix as msg_defs/CMakeLists.txt; without the fix the
    generate step fails with "includes non-existent path"."""
    import os
    import pytest
    from muaori_ros.ros_setup import _find_cmake, environment_mode
    try:
        if environment_mode() != "wheels":
            pytest.skip("rclpy comes from a system ROS 2: colcon's own case, nothing to fix")
    except Exception as exc:  # noqa: BLE001 - no rclpy at all
        pytest.skip(f"no ROS 2 here: {exc}")
    env = dict(os.environ, AMENT_PREFIX_PATH=sys.prefix, VIRTUAL_ENV=sys.prefix,
               PATH=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))

    def configure(with_fix):
        source = tmp_path / ("fixed" if with_fix else "plain")
        source.mkdir()
        fix = ROOT / "msg_defs" / "cmake" / "wheel_include_dirs.cmake"
        text = WHEEL_TARGET_CHECK.format(fix=fix.as_posix())
        (source / "CMakeLists.txt").write_text(text if with_fix else text.replace(f'include("{fix.as_posix()}")', ""))
        return subprocess.run([_find_cmake(), "-S", str(source), "-B", str(source / "build"),
                               f"-DPython3_EXECUTABLE={sys.executable}"],
                              env=env, capture_output=True, text=True, timeout=300)
    fixed = configure(True)
    assert fixed.returncode == 0, fixed.stdout[-3000:] + fixed.stderr[-3000:]
    plain = configure(False)
    assert plain.returncode != 0 and "non-existent path" in plain.stderr, plain.stderr[-2000:]
    assert "include(cmake/wheel_include_dirs.cmake)" in (ROOT / "msg_defs" / "CMakeLists.txt").read_text()
