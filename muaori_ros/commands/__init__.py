"""Subcommands of the `muaori` CLI, one module each."""
from . import hw, serve_sim, sim, states

COMMANDS = (states, sim, serve_sim, hw)
