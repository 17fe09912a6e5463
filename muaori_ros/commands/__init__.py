"""Subcommands of the `muaori` CLI, one module each."""
from . import plan, plot, replay, run, sim, states

COMMANDS = (states, sim, replay, run, plan, plot)
