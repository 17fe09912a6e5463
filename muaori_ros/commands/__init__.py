"""Subcommands of the `muaori` CLI, one module each."""
from . import design, sim, states

COMMANDS = (states, sim, design)
