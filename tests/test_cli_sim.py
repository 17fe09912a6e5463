import csv

import pytest

from tests.cli import muaori

TWELVE = "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//"] * 3) + "]"


def test_sim_json_reports_mode_timing_snaps_and_extremes():
    report = muaori("sim", "[2//3;4//6]", "--cycle", "45,-36", "--seed", "2", "--json",
                    check_json=True)
    assert {"design", "mode", "sim_seconds", "wall_seconds", "snaps", "max_pressure_kpa",
            "min_pressure_kpa"} <= set(report)
    assert report["design"] == "[2//3;4//6]" and report["mode"] in ("quasi-static", "dynamic")
    assert report["max_pressure_kpa"] == pytest.approx(45.0, abs=1e-6)
    assert report["min_pressure_kpa"] == pytest.approx(-36.0, abs=1e-6)
    snaps = report["snaps"]
    assert [s["direction"] for s in snaps] == ["+", "+", "-", "-"]
    assert set(snaps[0]) >= {"t_s", "unit", "delta_mm", "direction", "pressure_kpa"}
    assert [s["delta_mm"] for s in snaps] == [2, 4, 2, 4]
    assert [p["outcome"] for p in report["phases"]] == ["reached"] * 3
    assert not report["ran_dry"]


def test_sim_forced_quasi_static_twelve_modules_and_csv_trace(tmp_path):
    out = tmp_path / "trace.csv"
    # 10 Hz, not the default 100 Hz: 47k rows to write and read back, not 474k (4.8 -> 1.2 s
    # of CPU for the command), the same checks
    report = muaori("sim", TWELVE, "--mode", "quasi-static", "--period", "0.1", "--csv", out,
                    "--json", check_json=True)
    assert report["mode"] == "quasi-static" and report["mode_reason"] == "forced"
    assert len(report["snaps"]) == 18
    rows = list(csv.DictReader(out.open()))
    assert list(rows[0]) == ["t_s", "pumped_volume_ml", "sensor_pressure_kpa",
                             "cavity_pressure_kpa", "unit_states"]
    assert len(rows) == pytest.approx(report["sim_seconds"] / 0.1, abs=2)
    assert rows[0]["unit_states"] == "0" * 12
    assert max(float(r["sensor_pressure_kpa"]) for r in rows) <= report["max_pressure_kpa"] + 1e-9


def test_sim_with_a_small_syringe_reports_running_dry_and_exits_1():
    report = muaori("sim", "[2//3;4//6]", "--syringe-ml", "20", "--json", check_json=True,
                    status=1)
    assert report["ran_dry"] and report["phases"][0]["outcome"].startswith("stalled: syringe")


def test_sim_table_names_mode_and_snaps():
    result = muaori("sim", "paper_2unit", "--seed", "1")
    assert result.returncode == 0, result.stderr
    assert "dynamic (LSODA; tube time constant" in result.stdout and "snaps" in result.stdout
    assert "inflate: reached" in result.stderr          # progress goes to stderr


@pytest.mark.parametrize("args, message", [
    (("--cycle", "40"), "expected PMAX_KPA,PMIN_KPA"),
    (("--cycle", "10,5"), "cycle needs PMIN < 0 < PMAX"),
    (("--resistance", "-1"), "tube_resistance_kpa_s_per_ml must be"),
    (("--syringe-ml", "0"), "--syringe-ml must be > 0"),
    (("--compliance", "nan"), "node_compliance_ml_per_kpa is NaN"),
    (("--rate", "0"), "rate must be > 0"),
    (("--rate", "nan"), "--rate must be > 0 and at most the pump's"),
])
def test_sim_bad_scene_exits_2_with_a_message(args, message):
    result = muaori("sim", "[3//1]", *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr


@pytest.mark.parametrize("args, message", [
    (("--seed", "-1"), "seed must be an integer >= 0, got -1"),
    (("--cycle", "1000,-36"), "beyond the modules' structural limits -60..60 kPa"),
    (("--mode", "quasi-static", "--method", "LSODA"), "method 'LSODA' is a dynamic engine"),
])
def test_sim_refuses_what_it_cannot_simulate_in_one_line(args, message):
    result = muaori("sim", "[3//1]", *args)
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_sim_refuses_a_cycle_beyond_the_four_mm_modules_limit():
    result = muaori("sim", "paper_2unit", "--cycle", "1000,-36")
    assert result.returncode == 2 and "-60..50 kPa" in result.stderr


def test_sim_with_a_slow_leak_runs_the_syringe_dry_and_stays_within_the_limits():
    report = muaori("sim", "paper_2unit", "--leak", "5", "--json", check_json=True, status=1)
    assert report["ran_dry"] and [p["outcome"] for p in report["phases"]][1] == "reached"
    assert report["min_pressure_kpa"] > -61.0


def test_sim_with_a_fast_leak_ends_in_a_named_structural_fault_and_exits_1():
    report = muaori("sim", "paper_2unit", "--leak", "50", "--json", check_json=True, status=1)
    structural = [f for f in report["faults"] if f["kind"] == "structural"]
    assert len(structural) == 1 and "structural minimum -60 kPa" in structural[0]["detail"]
    assert report["phases"][-1]["outcome"].startswith("fault: cavity at")
    assert report["min_pressure_kpa"] > -61.0


def test_sim_stall_at_zero_shows_at_once():
    report = muaori("sim", "paper_2unit", "--stall-at", "0", "--json", check_json=True, status=1)
    assert report["phases"][0]["outcome"] == "stalled: occlusion at 0 mL pumped"
    assert report["phases"][0]["t_end_s"] == 0.0 and report["faults"][0]["t_s"] == 0.0


def test_sim_refuses_a_trace_with_too_many_rows(tmp_path):
    result = muaori("sim", "paper_2unit", "--period", "1e-9", "--csv", tmp_path / "t.csv")
    assert result.returncode == 2 and "use a longer period" in result.stderr
    assert "Traceback" not in result.stderr


def test_sim_of_a_node_stiffer_than_float_time_ends_with_a_result():
    # R C = 1e-18 s: LSODA's steps were shorter than the float spacing of t at 100 s and
    # scipy refused them (an internal error); in each segment's own time they are not
    report = muaori("sim", "[2//3;4//6]", "--compliance", "1e-12", "--resistance", "1e-6",
                    "--mode", "dynamic", "--method", "LSODA", "--json", check_json=True)
    assert [p["outcome"] for p in report["phases"]] == ["reached"] * 3
    assert len(report["snaps"]) == 4 and report["self_check"]["warnings"] == []
    check = report["self_check"]
    assert abs(check["volume_balance_error_ml"]) <= check["volume_tolerance_ml"]
    assert check["reference"] is None          # tanh curves: no exact engine to compare with


def test_a_solver_that_gives_up_is_one_line_and_exit_1(monkeypatch, capsys):
    # RK45 on R C = 1e-18 s: its step is pinned at R C, its budget runs out. The run was
    # tried and did not end (exit 1), not refused as bad input before it began (2).
    from muaori_ros.cli import main
    from muaori_ros.commands import sim
    monkeypatch.setattr(sim, "EXPLICIT_RHS_BUDGET", 200)
    status = main(["sim", "[2//3;4//6]", "--compliance", "1e-12", "--resistance", "1e-6",
                   "--mode", "dynamic", "--method", "RK45", "--json"])
    out, err = capsys.readouterr()
    assert status == 1 and out == "" and len(err.splitlines()) == 1
    assert "RK45: more than 200 right-hand-side evaluations" in err and "implicit" in err


def test_sim_checks_an_ode_run_against_the_exact_engine(tmp_path, library_data):
    import yaml
    for module_type in library_data["module_types"].values():
        module_type["cavity"]["form"] = {"value": "piecewise_linear", "source": "estimate",
                                         "knots_kpa": list(range(-60, 61, 5))}
    path = tmp_path / "linear.yaml"
    path.write_text(yaml.safe_dump(library_data))
    result = muaori("sim", "[2//3;4//6]", "--library", path, "--compliance", "1e-9",
                    "--mode", "dynamic", "--method", "Radau", "--json")
    assert result.returncode == 0 and "warning" not in result.stderr, result.stderr
    check = __import__("json").loads(result.stdout)["self_check"]
    assert check["reference"] == "exact" and check["snaps_match"]
    assert check["end_time_error_s"] <= check["time_tolerance_s"] == pytest.approx(8e-4, rel=0.01)
    assert abs(check["volume_balance_error_ml"]) <= check["volume_tolerance_ml"]
