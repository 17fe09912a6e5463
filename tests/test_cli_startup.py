"""The CLI imports only the verb it runs (start-up time is measured in bench/closed_loop.py)."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from muaori_ros.cli import ALL, build_parser, requested_verb
from muaori_ros.commands import COMMANDS

ROOT = Path(__file__).resolve().parent.parent

PROBE = """
import json, sys
from muaori_ros import cli
try:
    cli.main({argv!r})
except SystemExit:
    pass
heavy = sorted({{name.split('.')[0] for name in sys.modules}} & {{'scipy', 'rosbags', 'matplotlib', 'serial'}})
verbs = sorted(name for name in sys.modules if name.startswith('muaori_ros.commands.')
               and name.rsplit('.', 1)[1] not in ('help', 'output'))   # the shared help and exit rule
print(json.dumps({{'heavy': heavy, 'verbs': verbs}}), file=sys.stderr)
"""


def imported_by(argv):
    done = subprocess.run([sys.executable, "-c", PROBE.format(argv=argv)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    return json.loads(done.stderr.strip().splitlines()[-1])


def test_the_top_level_help_imports_no_subcommand():
    seen = imported_by(["--help"])
    assert seen == {"heavy": [], "verbs": []}


def test_states_imports_its_own_module_and_neither_scipy_nor_rosbags():
    seen = imported_by(["states", "paper_2unit", "--json"])
    assert seen["heavy"] == [] and seen["verbs"] == ["muaori_ros.commands.common",
                                                     "muaori_ros.commands.states"]


def test_every_verb_registers_the_help_line_the_top_level_help_shows():
    parser = build_parser(ALL)
    actions = next(a for a in parser._actions if a.dest == "command")
    registered = {choice.dest: choice.help for choice in actions._choices_actions}
    assert registered == {name: help_text for name, (_, help_text) in COMMANDS.items()}


@pytest.mark.parametrize("argv, verb", [(["run", "demo"], "run"), (["-v", "states", "x"], "states"),
                                        (["--help"], None), (["bogus"], None), ([], None)])
def test_the_verb_is_the_first_word_that_is_not_an_option(argv, verb):
    assert requested_verb(argv) == verb


def test_an_unknown_verb_is_a_usage_error_that_lists_the_verbs(capsys):
    from muaori_ros.cli import main
    with pytest.raises(SystemExit) as exit_:
        main(["bogus"])
    assert exit_.value.code == 2
    assert "invalid choice: 'bogus'" in capsys.readouterr().err
