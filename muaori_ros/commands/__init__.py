"""Subcommands of the `muaori` CLI, one module each."""
from . import design, replay, sim, states

COMMANDS = (states, sim, design, replay)
