"""Subcommands of the `muaori` CLI, one module each."""
from . import plan, replay, run, sim, states

COMMANDS = (states, sim, replay, run, plan)
