"""Subcommands of the `muaori` CLI, one module each."""
from . import plan, sim, states

COMMANDS = (states, sim, plan)
