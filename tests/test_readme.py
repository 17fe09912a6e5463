"""The README's quick start is what CI runs: exactly two commands, the same two."""
import re

from tests.conftest import ROOT


def quick_start_commands():
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1]
    block = re.search(r"```\n(.*?)```", section, re.S).group(1)
    return [line for line in block.splitlines() if line.strip()]


def test_readme_gives_exactly_two_setup_commands():
    assert len(quick_start_commands()) == 2


def test_ci_runs_the_readme_commands():
    # what is not a command: comments, shell settings, and the timing lines (x=$SECONDS, echo)
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines()
          if line.strip() and not line.startswith(("#", "set ", "cd ", "echo "))
          and not re.fullmatch(r"\w+=\$SECONDS", line)]
    assert ci == quick_start_commands()
