"""Subcommands of the `muaori` CLI, one module each."""
from . import run, sim, states

COMMANDS = (states, sim, run)
