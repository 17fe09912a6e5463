"""Subcommands of the `muaori` CLI, one module each."""
from . import design, states

COMMANDS = (states, design)
