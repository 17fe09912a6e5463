"""Subcommands of the `muaori` CLI, one module each."""
from . import states

COMMANDS = (states,)
