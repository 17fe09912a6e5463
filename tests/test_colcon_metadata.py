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
