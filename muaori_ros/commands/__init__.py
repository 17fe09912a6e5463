"""Subcommands of the `muaori` CLI, one module each."""
from . import design, hw, plan, plot, replay, ros, run, serve_sim, sim, states

COMMANDS = (states, sim, design, serve_sim, hw, run, replay, plan, plot, ros)
