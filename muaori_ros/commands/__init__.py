"""Subcommands of the `muaori` CLI, one module each."""
from . import plan, replay, sim, states

COMMANDS = (states, sim, replay, plan)
