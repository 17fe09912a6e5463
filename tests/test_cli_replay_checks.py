"""What `muaori replay` refuses before it answers: a bag of another design than the one
given, a log whose rows are mostly rejected or too few to see a sweep, readings no sensor
can give; and how it reports a log with many bad rows (a summary, the full list in JSON)."""
import json

import numpy as np
import pytest

from muaori_ros.cli import main
from muaori_ros.commands.replay import problem_summary
from muaori_ros.io.pump_log import parse_pump_log

TWELVE = "[2//1;2//1;2//1;3//3;3//3;3//3;4//5;4//5;4//5;3\\\\2;3\\\\2;3\\\\2]"


@pytest.fixture(scope="module")
def sweep_bag(tmp_path_factory):
    from muaori_ros.runner import run_scene
    from muaori_ros.scene import load_scene
    return run_scene(load_scene("sweep"), tmp_path_factory.mktemp("sweep") / "run")["bag"]


def _rows(n, pressure=lambda i: 0.05 * (i % 400)):
    return [f"{0.01 * i:.2f},{0.002 * i:.4f},{pressure(i):.3f}" for i in range(n)]


def _write(path, rows):
    path.write_text("t_s,volume_ml,pressure_kpa\n" + "\n".join(rows) + "\n")
    return path


def test_a_bag_of_another_design_is_refused_naming_both(sweep_bag, capsys):
    assert main(["replay", str(sweep_bag), "--design", "[2//3;4//6;3//1]"]) == 2
    err = capsys.readouterr().err
    assert "recorded with design [2//3;4//6] (paper_2unit), not [2//3;4//6;3//1]" in err
    assert len(err.strip().splitlines()) == 1


def test_a_bags_design_may_be_left_out_and_the_same_design_by_name_is_taken(sweep_bag, capsys):
    assert main(["replay", str(sweep_bag), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["design"] == "[2//3;4//6]"
    assert main(["replay", str(sweep_bag), "--design", "[2//3;4//6]", "--json"]) == 0


def test_a_csv_log_needs_its_design(tmp_path, capsys):
    assert main(["replay", str(_write(tmp_path / "a.csv", _rows(500)))]) == 2
    assert "records no design: give --design" in capsys.readouterr().err


@pytest.mark.parametrize("make, fragment", [
    (lambda rows: rows[::-1], "499 of 500 rows skipped (499 out of order)"),                 # reversed
    (lambda rows: ["5.00," + r.split(",", 1)[1] for r in rows], "499 duplicate"),  # one stamp
    (lambda rows: rows[:40], "only 40 usable samples"),                           # too short
])
def test_a_log_mostly_rejected_or_too_short_is_unusable(tmp_path, capsys, make, fragment):
    log = _write(tmp_path / "bad.csv", make(_rows(500)))
    assert main(["replay", str(log), "--design", "paper_2unit"]) == 2
    err = capsys.readouterr().err
    assert "is not a log to replay" in err and fragment in err, err


def test_readings_outside_the_sensors_range_are_bad_rows_not_numbers():
    rows = _rows(500, pressure=lambda i: 1e308 if i % 10 == 3 else 0.01 * i)
    rows[7] = "0.07,1e300,1.0"
    log = parse_pump_log("t_s,volume_ml,pressure_kpa\n" + "\n".join(rows) + "\n")
    assert log.problem_counts() == {"out_of_range": 51}
    assert np.all(np.abs(log.pressure_kpa) < 104) and log.unusable_reason() is None
    assert "outside the sensor's -103.4..103.4 kPa" in log.problems[0].message


def test_many_bad_rows_are_summarised_by_kind_and_listed_in_full_in_json(tmp_path, capsys):
    twice = [row for row in _rows(2000) for _ in (0, 1)]
    log = parse_pump_log("t_s,volume_ml,pressure_kpa\n" + "\n".join(twice) + "\n")
    lines = problem_summary([{"line": p.line, "kind": p.kind, "message": p.message}
                             for p in log.problems])
    assert lines == ["skipped 2000 rows duplicated time: lines 3, 5, 7, 9, 11 and 1,995 more "
                     "(--json lists them all)"]


def test_the_thresholds_table_has_the_standard_error_and_written_columns(sweep_bag, capsys):
    assert main(["replay", str(sweep_bag)]) == 0
    out = capsys.readouterr().out
    header = next(line for line in out.splitlines() if line.startswith("Delta mm"))
    assert header.split()[-4:] == ["n", "std", "error", "written"]


def test_write_library_keeps_the_comments_of_the_library_it_started_from(sweep_bag, tmp_path,
                                                                          capsys):
    from tests.conftest import LIBRARY_PATH
    written = tmp_path / "calibrated.yaml"
    assert main(["replay", str(sweep_bag), "--write-library", str(written)]) == 0
    comments = [line.strip() for line in LIBRARY_PATH.read_text().splitlines() if "#" in line]
    kept = written.read_text()
    assert comments and all(comment in kept for comment in comments)
