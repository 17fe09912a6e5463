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
