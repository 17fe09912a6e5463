"""No output of any verb is a file it reads, named or implied -- the design file a name
resolves to, the default library, the scene and the files it names, the bag, the port --
with --force or without; and every output path is tried before any work (exit 2, one line).

In-process (`muaori_ros.cli.main`): every refusal comes before the work, so each call costs
only the argument checks."""
import hashlib
import shutil

import pytest

from muaori_ros.cli import main
from tests.conftest import ROOT

CONFIG = ROOT / "config"


def _digests(folder):
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def user_files(tmp_path_factory):
    """A user's folder: a design file and a library under names a figure could have, a CSV
    log, a scene naming its own library, and a bag folder."""
    folder = tmp_path_factory.mktemp("user")
    (folder / "design.png").write_text((CONFIG / "designs" / "paper_2unit.yaml").read_text())
    shutil.copy(CONFIG / "modules.yaml", folder / "library.png")
    (folder / "log.csv").write_text("t_s,volume_ml,pressure_kpa\n0,0,0\n0.1,0.01,0.1\n")
    scene = (CONFIG / "scenes" / "demo.yaml").read_text()
    (folder / "scene.yaml").write_text(scene)
    (folder / "bag").mkdir()
    (folder / "bag" / "bag.mcap").write_bytes(b"\x89MCAP0\r\n")
    (folder / "port").write_text("")
    return folder


def _shipped(name):
    return str(CONFIG / name)


# (argv with {u} for the user's folder and {c} for config/, what the refusal names)
CASES = [
    # the design file a shipped name resolves to, and the default library (no --library)
    ("sim paper_3unit --csv {c}/designs/paper_3unit.yaml --force", "reads"),
    ("sim paper_3unit --csv {c}/modules.yaml --force", "reads"),
    ("sim {u}/design.png --library {u}/library.png --csv {u}/library.png --force", "reads"),
    ("states {u}/design.png --plot {u}/design.png --force", "reads"),
    ("states paper_2unit --library {u}/library.png --plot {u}/library.png --force", "reads"),
    ("design --target 1,2,40 --n-u 1 --n-max 1 --library {u}/library.png --plot {u}/library.png "
     "--force", "reads"),
    ("replay {u}/log.csv --design paper_2unit --write-library {c}/modules.yaml --force", "reads"),
    ("replay {u}/log.csv --design paper_2unit --write-library {c}/designs/paper_2unit.yaml "
     "--force", "reads"),
    ("replay {u}/log.csv --design paper_2unit --write-library {u}/log.csv --force", "reads"),
    ("replay {u}/log.csv --design {u}/design.png --plot {u}/design.png --force", "reads"),
    ("plot {u} --out {u}/bag/run.png --force", "reads"),
    ("plot {u}/bag --out {u}/bag/x.png --force", "reads"),
    ("hw zero --sensor {u}/port --out {u}/port --force", "reads"),
    ("serve-sim paper_2unit --pump-link {c}/modules.yaml --sensor-link {u}/s", "not a symlink"),
    ("serve-sim --scene {u}/scene.yaml --pump-link {u}/scene.yaml --sensor-link {u}/s",
     "not a symlink"),
    ("run {u}/scene.yaml --out {u}/scene.yaml", "is a file"),
]


@pytest.mark.parametrize("argv, fragment", CASES, ids=[c[0].split()[0] + str(i) for i, c in
                                                         enumerate(CASES)])
def test_no_verb_writes_over_a_file_it_reads(argv, fragment, user_files, capsys):
    before = _digests(user_files), _digests(CONFIG)
    status = main(argv.format(u=user_files, c=CONFIG).split())
    err = capsys.readouterr().err
    assert status == 2, err
    assert fragment in err and len(err.strip().splitlines()) == 1, err
    assert (_digests(user_files), _digests(CONFIG)) == before


def test_every_verb_that_writes_is_covered():
    from muaori_ros.commands import COMMANDS
    writers = {"sim", "states", "design", "replay", "plot", "hw", "serve-sim", "run"}
    quiet = {"plan", "ros"}   # they write no file a user names
    assert {c[0].split()[0] for c in CASES} == writers
    assert set(COMMANDS) - writers - quiet <= {"characterise", "bag"}


@pytest.mark.parametrize("argv", [
    "design --target 1,2,40 --plot /sys/psi.png",
    "states paper_2unit --plot /proc/x.png",
    "sim paper_3unit --csv /sys/a.csv",
    "replay {u}/log.csv --design paper_2unit --write-library /sys/lib.yaml",
    "plot {u} --out /sys/x.png",
    "run demo --out /proc/run",
])
def test_an_unwritable_output_is_refused_before_any_work(argv, user_files, capsys):
    status = main(argv.format(u=user_files).split())
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert "cannot" in err and "inflate" not in err and "evaluations" not in err, err
