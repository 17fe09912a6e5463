"""How every verb's `--help` reads: plain text, each option's default, an example, exit status.

The verbs' descriptions are their module docstrings, written for the code (with backticks);
the help shows them as plain text. Every option that has a default names it, unless its
help says already what the default is.
"""
from __future__ import annotations

import argparse
import re
import sys
import textwrap

from .output import EXIT_STATUS_HELP

_BACKTICKS = re.compile(r"`([^`]*)`")
_USAGE_PREFIX = re.compile(r"^\s*`[^`]*`:\s*")


def plain(text: str) -> str:
    """Docstring text without Markdown backticks (`x` becomes 'x')."""
    return _BACKTICKS.sub(lambda m: f"'{m.group(1)}'", text)


class HelpFormatter(argparse.HelpFormatter):
    """Paragraphs wrapped one by one, indented lines (examples) kept as written, and
    '(default: X)' added to every option help that does not mention its default."""

    def _fill_text(self, text, width, indent):
        blocks = []
        for block in textwrap.dedent(text).strip("\n").split("\n\n"):
            lines = block.splitlines()
            if any(line.startswith("  ") for line in lines[1:]) or \
                    lines and all(line.startswith("  ") for line in lines):
                blocks.append("\n".join(indent + line for line in lines))
            else:
                blocks.append(textwrap.fill(" ".join(line.strip() for line in lines), width,
                                            initial_indent=indent, subsequent_indent=indent))
        return "\n\n".join(blocks)

    def _get_help_string(self, action):
        text = plain(action.help or "")
        default = action.default
        if "default" in text or default is None or default is False \
                or default == argparse.SUPPRESS or not action.option_strings \
                or isinstance(default, list) and not default:
            return text
        if isinstance(default, (tuple, list)):
            default = ",".join(str(v) for v in default)
        elif isinstance(default, float):
            default = f"{default:g}"
        return f"{text} (default {default})"


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser, whose usage errors are one line (exit 2) like every other refusal;
    the subparsers a verb adds are of the same class."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message} (see '{self.prog} --help')\n")
        sys.exit(2)


def add_verb(subparsers, name: str, *, help: str, doc: str, examples: list[str],
             notes: str = "") -> argparse.ArgumentParser:
    """A verb's parser: its docstring as description, then notes, examples and exit status."""
    description = _USAGE_PREFIX.sub("", doc or "", count=1)
    description = plain(description[:1].upper() + description[1:])
    epilog = "\n\n".join(filter(None, [plain(notes),
                                       "example" + ("s" if len(examples) > 1 else "") + ":\n"
                                       + "\n".join(f"  {e}" for e in examples),
                                       EXIT_STATUS_HELP]))
    return subparsers.add_parser(name, help=plain(help), description=description, epilog=epilog,
                                 formatter_class=HelpFormatter)
