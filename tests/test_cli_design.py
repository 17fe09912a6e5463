"""`muaori design` as a user runs it."""
import pytest

from tests.cli import muaori


def test_design_json_has_the_documented_fields():
    report = muaori("design", "--target", "30,10,60", "--target", "-20,25,55", "--n-u", "1",
                    "--n-max", "3", "--json", check_json=True, status=1)   # both missed
    assert {"design", "n", "psi", "evaluations", "seconds", "per_n", "method"} <= set(report)
    assert report["method"] == "greedy" and report["evaluations"] == 3 * 38
    assert [b["n"] for b in report["per_n"]] == [1, 2, 3]
    assert all({"n", "psi", "design"} <= set(b) for b in report["per_n"])
    assert report["psi"] == min(b["psi"] for b in report["per_n"])
    assert report["design"] == next(b["design"] for b in report["per_n"] if b["n"] == report["n"])
    assert report["psi_scalar_check"] == pytest.approx(report["psi"], abs=1e-9)
    assert len(report["matches"]) == 2 and report["out_of_reach"] == []
    assert report["tolerance_mm"] == 5.0 and report["missed"] == [0, 1]


def test_negative_coordinates_need_no_equals_sign():
    report = muaori("design", "--target", "-20,-5,50", "--method", "exhaustive", "--n-max", "1",
                    "--json", check_json=True, status=1)
    assert report["targets_mm"] == [[-20.0, -5.0, 50.0]] and report["evaluations"] == 38


def test_design_table_and_progress_for_people(tmp_path):
    plot = tmp_path / "psi.png"
    result = muaori("design", "--target=-9.67,-4.42,47.49", "--target=-11.69,-20.73,41.61",
                    "--n-u", "3", "--n-max", "6", "--method", "beam", "--beam-width", "2",
                    "--plot", plot)
    assert result.returncode == 0, result.stderr
    assert "warning" not in result.stdout
    assert "beam search, objective psi" in result.stdout and "design" in result.stdout
    assert "n = 6 (2/2)" in result.stderr                  # progress goes to stderr
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 10_000


def test_far_target_is_answered_with_a_warning_and_exits_1():
    result = muaori("design", "--target", "0,0,5000", "--n-u", "1", "--n-max", "3")
    assert result.returncode == 1, result.stderr
    assert "warning: target T1 is out of reach" in result.stdout


def test_a_best_design_that_misses_a_target_warns_and_exits_1():
    # the README's first example: the best design of <= 15 modules misses both targets
    result = muaori("design", "--target", "30,10,60", "--target", "-20,25,55")
    assert result.returncode == 1, result.stderr
    assert "warning: the best design misses T1 by 18.9 mm (more than --tolerance-mm 5)" \
        in result.stdout
    report = muaori("design", "--target", "30,10,60", "--target", "-20,25,55",
                    "--tolerance-mm", "20", "--json", check_json=True)
    assert report["missed"] == []


def test_lean_objective_prints_the_lean_in_degrees():
    result = muaori("design", "--objective", "theta", "--method", "exhaustive", "--n-max", "2")
    assert result.returncode == 0, result.stderr
    assert "lean theta_act = 38.74 deg" in result.stdout and "Psi = -" not in result.stdout


def test_lean_objective_without_targets():
    report = muaori("design", "--objective", "theta", "--method", "exhaustive", "--n-max", "2",
                    "--json", check_json=True)
    assert report["objective"] == "theta" and report["psi"] < -35


@pytest.mark.parametrize("args, message", [
    (("--target", "nan,0,0"), "must be finite"),
    (("--target", "1,2"), "three numbers"),
    (("--target", "inf,0,0"), "must be finite"),
    ((), "needs at least one target"),
    (("--target", "1,2,3", "--n-u", "4"), "n_u must be an integer in 1..3"),
    (("--target", "1,2,3", "--method", "exhaustive", "--n-max", "5"), "79 million"),
    (("--objective", "theta", "--target", "1,2,3"), "takes no targets"),
    (("--target", "1,2,3", "--method", "ga", "--seed", "-1"), "seed must be an integer in 0.."),
    (("--target", "1,2,3", "--method", "random", "--seed", "-1"), "seed must be an integer in 0.."),
    (("--target", "1,2,3", "--configurations", "continuous", "--samples-per-state", "1"),
     "samples per state"),
    (("--target", "1e300,0,50"), "target 1 is 1e+300 mm from the base"),
    (("--target", "1,2,3", "--tolerance-mm", "0"), "--tolerance-mm must be"),
    (("--target", "1,2,3", "--plot", "psi.txt"), "'.txt' is not a format"),
])
def test_bad_design_input_exits_2_with_one_line(args, message):
    result = muaori("design", *args, timeout=60)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
