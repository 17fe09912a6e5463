"""What the verbs print says what is true: the objective counted, a design without groups,
the protocols serve-sim takes, and why a --json design exits 1."""
import json

from muaori_ros.cli import main
from tests.cli import muaori


def test_a_design_of_plain_kresling_modules_has_no_group(capsys):
    assert main(["states", "[K;K]"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "no bistable group (every module is K)" in first and "none mm" not in first


def test_the_lean_objective_counts_evaluations_of_the_lean(capsys):
    assert main(["design", "--objective", "theta", "--method", "exhaustive", "--n-max", "1"]) == 0
    assert "38 evaluations of lean theta_act" in capsys.readouterr().out


def test_a_design_that_misses_says_so_on_stderr_with_json_too(capsys):
    status = main(["design", "--target", "30,10,60", "--n-u", "1", "--n-max", "1", "--json"])
    captured = capsys.readouterr()
    assert status == 1 and json.loads(captured.out)["missed"] == [0]
    assert "muaori design: warning: the best design misses T1 by" in captured.err


def test_serve_sim_takes_the_alias_its_help_names(tmp_path, capsys):
    text = muaori("serve-sim", "--help").stdout
    assert "'elite' is accepted as an alias of ultra" in text
    assert main(["serve-sim", "paper_2unit", "--pump-link", str(tmp_path / "p"), "--sensor-link",
                 str(tmp_path / "s"), "--protocol", "elite", "--duration", "0.2", "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[0])["protocol"] == "ultra"
