"""The `muaori` command: the stack's jobs without ROS, one subcommand each.

Every subcommand module in `muaori_ros.commands` exposes `register(subparsers)`, which adds
its parser and sets `func(args) -> int`. Only the verb being run is imported and
registered; the others appear in `muaori --help` by name and one line
(`muaori_ros.commands.COMMANDS`), so starting the command costs what that verb needs.
User errors (MuaoriError) become one line on stderr and exit status 2, like argparse's
own usage errors; Ctrl-C exits 130; the statuses are the same in every verb
(commands.output).
"""
from __future__ import annotations

import argparse
import logging
import sys
import warnings

from . import __version__
from .commands import COMMANDS, load
from .commands.help import ArgumentParser
from .commands.output import BAD_INPUT, DONE, EXIT_STATUS_HELP, FAILED, INTERRUPTED
from .errors import MuaoriError

log = logging.getLogger("muaori")

ALL = "*"   # build_parser(ALL): every verb registered in full (tests, documentation)


def requested_verb(argv: list[str]) -> str | None:
    """The subcommand argv names: its first word that is not an option (None if none)."""
    for word in argv:
        if word == "--":
            return None
        if not word.startswith("-"):
            return word if word in COMMANDS else None
    return None


def build_parser(verb: str | None = None) -> argparse.ArgumentParser:
    """The parser with `verb` registered in full (every verb for ALL), the others as
    one-line entries that `muaori --help` lists."""
    parser = ArgumentParser(
        prog="muaori", description="MuA-Ori multimodal origami actuators: model, design, "
                                   "simulation and control without ROS.",
        epilog=EXIT_STATUS_HELP + ". 'muaori COMMAND --help' shows each command's options, "
                                  "defaults and an example.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (_, help_text) in COMMANDS.items():
        if verb == ALL or name == verb:
            load(name).register(subparsers)
        else:
            subparsers.add_parser(name, help=help_text, add_help=False)
    return parser


def full_parser() -> argparse.ArgumentParser:
    """Every verb registered in full: the parser the documentation's CLI reference shows."""
    return build_parser(ALL)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(requested_verb(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(levelname)s %(name)s: %(message)s")
    # A numeric warning (overflow on an absurd input) is no message for a user: the verb
    # reports what is wrong with the input; -vv shows the warnings in the log.
    logging.captureWarnings(True)
    warnings.simplefilter("default" if args.verbose >= 2 else "ignore", RuntimeWarning)
    try:
        return int(args.func(args) or DONE)
    except MuaoriError as exc:
        print(f"muaori {args.command}: error: {exc}", file=sys.stderr)
        return BAD_INPUT
    except KeyboardInterrupt:
        print(f"muaori {args.command}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except BrokenPipeError:  # `muaori ... | head`
        return DONE
    except Exception as exc:  # a bug, not an input error: one line, the traceback with -v
        if args.verbose:
            log.error("internal error", exc_info=True)
        print(f"muaori {args.command}: internal error: {type(exc).__name__}: {exc} (please "
              f"report it; -v shows the traceback)", file=sys.stderr)
        return FAILED


if __name__ == "__main__":
    sys.exit(main())
