"""The documentation builds (Sphinx, MyST, warnings as errors) and every `muaori` command it
and the README show is one the command takes as written: each line parses with the real
parser, and the names it gives (designs, scenes) resolve. No page cites notes outside the
repository."""
import re
import shlex
import subprocess
import sys

import pytest

from muaori_ros.cli import build_parser, requested_verb
from tests.conftest import ROOT

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")
pytest.importorskip("sphinxarg")

PAGES = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
# A fenced block and its info string; ```text blocks show what a command prints, not commands.
BLOCK = re.compile(r"^```([^\n]*)\n(.*?)^```", re.S | re.M)


def test_the_docs_build_with_warnings_as_errors(tmp_path):
    result = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b",
                             "html", str(ROOT / "docs"), str(tmp_path)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    nodes = (tmp_path / "nodes.html").read_text()
    assert "/muaori/pump/command" in nodes and "flow_ml_min" in nodes   # generated from the code
    assert "muaori replay" in (tmp_path / "cli.html").read_text()       # from the argparse parser


def muaori_commands():
    """(page, line) of every muaori command in a code block (commands joined by && split)."""
    found = []
    for page in PAGES:
        for info, block in BLOCK.findall(page.read_text()):
            if info.strip() == "text":
                continue
            block = block.replace("\\\n", " ")
            for line in block.splitlines():
                line = re.split(r"\s#\s", line, maxsplit=1)[0].strip()
                for part in line.split("&&"):
                    part = part.strip()
                    if part.startswith("muaori "):
                        found.append((page.name, part))
    return found


@pytest.mark.parametrize("page, command", muaori_commands())
def test_every_documented_command_parses_as_written(page, command):
    words = shlex.split(command)[1:]
    words = [w.replace("<time>", "20250101T000000Z") for w in words if w != "[--protocol"]
    verb = requested_verb(words)
    assert verb is not None, f"{page}: {command}"
    try:
        build_parser(verb).parse_args(words)
    except SystemExit as exc:
        pytest.fail(f"{page}: {command!r} is refused by the parser ({exc})")


def test_the_docs_cite_nothing_outside_the_repository():
    cited = [p for p in (ROOT / "muaori_ros").rglob("*.py")] + list((ROOT / "config").rglob("*.yaml"))
    cited += PAGES + list((ROOT / "sim_driver").rglob("*.py")) + list((ROOT / "bench").rglob("*.py"))
    offending = [str(p) for p in cited if re.search(r"\.\./shared|(?<!docs/)\b(MODEL|NUMERICS)\.md",
                                                   p.read_text())]
    assert offending == []


def test_the_readme_is_a_first_screen():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 70
    assert "## Quick start" in text and "## Where to go next" in text and "![" in text
    for link in re.findall(r"\]\((docs/[^)]+)\)", text):
        assert (ROOT / link).is_file(), link


QUICK_VERBS = ("states", "plan")   # in-process in milliseconds: run, not only parsed


@pytest.mark.parametrize("page, command", [(p, c) for p, c in muaori_commands()
                                           if shlex.split(c)[1] in QUICK_VERBS])
def test_the_quick_documented_commands_run_as_written(page, command, tmp_path, monkeypatch,
                                                      capsys):
    from muaori_ros.cli import main
    from muaori_ros.paths import default_library_path
    monkeypatch.chdir(tmp_path)
    words = shlex.split(command, comments=True)[1:]
    if "--library" in words:   # a library the page's slower commands write: the shipped one
        (tmp_path / words[words.index("--library") + 1]).write_text(default_library_path().read_text())
    status = main(words)
    err = capsys.readouterr().err
    assert status in (0, 1) and "error" not in err, f"{page}: {command}: {err}"
