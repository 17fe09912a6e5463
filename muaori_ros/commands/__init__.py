"""Subcommands of the `muaori` CLI, one module each."""
from . import design, run, sim, states

COMMANDS = (states, sim, design, run)
