"""Subcommands of the `muaori` CLI, one module each, imported only when they run.

`COMMANDS` maps each verb to its module and the one line `muaori --help` shows for it, so
the top-level help and a verb's own start import nothing but what that verb needs (a
`muaori states` does not load scipy or rosbags). tests/test_cli_startup.py checks that the
line here is the one each module registers.
"""
from __future__ import annotations

import importlib
from types import ModuleType

COMMANDS: dict[str, tuple[str, str]] = {
    "states": ("states", "state diagram and configurations of a design"),
    "sim": ("sim", "simulate inflation/deflation cycles with snapping"),
    "design": ("design", "design an actuator for targets (greedy, beam, GA, random, exhaustive)"),
    "serve-sim": ("serve_sim", "simulated pump and sensor on serial ports"),
    "hw": ("hw", "check the lab hardware"),
    "run": ("run", "run a scene (the whole stack in one process)"),
    "replay": ("replay", "run the state estimator over a logged sweep"),
    "characterise": ("characterise", "characterise printed modules into a module library"),
    "plan": ("plan", "plan the pressure path to a target point or state"),
    "plot": ("plot", "plot a recorded run (a bag of 'muaori run')"),
    "ros": ("ros", "ROS 2 environment: build muaori_msgs (setup)"),
    "bag": ("bag", "bags of 'muaori run': repair one a killed run left open"),
}


def load(verb: str) -> ModuleType:
    """The module of one verb (its `register(subparsers)` adds the parser)."""
    return importlib.import_module(f".{COMMANDS[verb][0]}", __name__)
