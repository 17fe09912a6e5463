"""Subcommands of the `muaori` CLI, one module each."""
from . import sim, states

COMMANDS = (states, sim)
