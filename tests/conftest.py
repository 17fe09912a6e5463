import collections
import copy
from pathlib import Path

import pytest
import yaml

from muaori_ros.model.library import load_library

ROOT = Path(__file__).resolve().parent.parent
LIBRARY_PATH = ROOT / "config" / "modules.yaml"


@pytest.fixture(scope="session")
def library():
    return load_library(LIBRARY_PATH)


@pytest.fixture
def library_data():
    """A fresh, mutable copy of the shipped library's YAML tree."""
    return copy.deepcopy(yaml.safe_load(LIBRARY_PATH.read_text()))


def pytest_configure(config):
    # Whole scenes and wall-clock runs of minutes on a loaded machine. `pytest -q` (and CI)
    # runs them too; `pytest -q -m "not slow"` is the quick loop while working.
    config.addinivalue_line("markers", "slow: a long scene or wall-clock run (CI runs it; "
                                       "deselect with -m 'not slow' for a quick loop)")


def pytest_collection_modifyitems(config, items):
    """Modules with the most slow tests first, each module's tests in their own order.

    pytest-xdist (`-n auto --dist loadfile`, see pyproject) hands each worker whole modules in
    this order; starting the minutes-long ROS graph first lets the short modules fill the other
    worker around it, so that both end together.
    """
    def module_of(item):
        return item.nodeid.split("::")[0]
    slow_count = collections.Counter(module_of(item) for item in items if item.get_closest_marker("slow"))
    items.sort(key=lambda item: -slow_count[module_of(item)])
