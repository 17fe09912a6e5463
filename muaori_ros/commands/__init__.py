"""Subcommands of the `muaori` CLI, one module each."""
from . import replay, sim, states

COMMANDS = (states, sim, replay)
