"""Sphinx configuration of the muaori_ros documentation (MyST markdown, as rosdoc2 builds a
ROS 2 package's docs). `python -m sphinx -W -b html docs docs/_build` builds it;
tests/test_docs.py does so with warnings as errors."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

project = "muaori_ros"
author = "the muaori_ros authors"
extensions = ["myst_parser", "sphinxarg.ext"]
source_suffix = {".md": "markdown"}
myst_heading_anchors = 3
exclude_patterns = ["_build"]
html_theme = "alabaster"
suppress_warnings = ["myst.xref_missing"] if False else []
