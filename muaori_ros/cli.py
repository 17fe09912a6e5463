"""The `muaori` command: the stack's jobs without ROS, one subcommand each.

Every subcommand module in `muaori_ros.commands` exposes `register(subparsers)`, which adds
its parser and sets `func(args) -> int`. User errors (MuaoriError) become one line on stderr
and exit status 2, like argparse's own usage errors.
"""
from __future__ import annotations

import argparse
import logging
import sys

from . import __version__
from .commands import COMMANDS
from .errors import MuaoriError

log = logging.getLogger("muaori")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="muaori", description="MuA-Ori multimodal origami actuators: model, design, "
                                   "simulation and control without ROS.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in COMMANDS:
        command.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except MuaoriError as exc:
        print(f"muaori {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `muaori ... | head`
        return 0


if __name__ == "__main__":
    sys.exit(main())
