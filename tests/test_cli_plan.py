import pytest

from tests.cli import muaori


def test_plan_json_has_the_documented_fields_and_meets_a_configuration_target():
    # the tip of s^{10} just before its inward snap (-12.8 kPa), to the hundredth of a mm
    report = muaori("plan", "paper_2unit", "--target", "6.86,-12.06,33.98", "--json", check_json=True)
    assert report["goal_state"] == "s^{10}"
    assert report["waypoints"] == [
        {"pressure_kpa": pytest.approx(19.1), "expected_state": "s^{10}", "leg": 0,
         "snaps": [{"delta_mm": 2, "direction": "+", "threshold_kpa": 17.5}],
         "volume_ml": pytest.approx(19.48, abs=0.01)},
        {"pressure_kpa": pytest.approx(-12.8, abs=0.01), "expected_state": "s^{10}", "leg": 0,
         "snaps": [], "volume_ml": pytest.approx(-11.38, abs=0.02)}]
    assert report["predicted_error_mm"] < 0.01
    assert report["predicted_seconds"] == pytest.approx((19.48 + 19.48 + 11.38) / 10.0 * 60.0, rel=1e-3)


def test_plan_from_a_state_given_by_its_bits_or_label_is_the_same():
    by_bits = muaori("plan", "paper_2unit", "--state", "11", "--from", "01", "--json", check_json=True)
    by_label = muaori("plan", "paper_2unit", "--state", "s^{11}", "--from", "s^{01}", "--json",
                      check_json=True)
    assert by_bits == by_label
    assert by_bits["start_state"] == "s^{01}" and by_bits["goal_state"] == "s^{11}"
    assert by_bits["waypoints"][0]["snaps"] == [{"delta_mm": 2, "direction": "+", "threshold_kpa": 17.5}]


def test_plan_table_lists_the_steps_in_the_papers_words():
    result = muaori("plan", "paper_2unit", "--state", "01", "--syringe-fill-ml", "45")
    assert result.returncode == 0, result.stderr
    assert "rise above p+_4 to 37.40 kPa -> s^{11}" in result.stdout
    assert "fall below p-_2 to -15.20 kPa -> s^{01}" in result.stdout


@pytest.mark.parametrize("args, message", [
    (["--target", "nan,1,40"], "three finite numbers"),
    (["--target", "1,2"], "three finite numbers"),
    (["--target", "0,0,400"], "out of reach"),
    (["--state", "11"], "syringe holds 30.00 mL"),         # the default 60 mL syringe, half full
    (["--state", "11", "--max-pressure-kpa", "30"], "beyond the pressure limit 30 kPa"),
    (["--state", "2"], "expected 2 bits"),
    ([], "at least one"),
])
def test_bad_or_infeasible_requests_exit_2_with_one_line(args, message):
    result = muaori("plan", "paper_2unit", *args)
    assert result.returncode == 2
    assert message in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_plan_from_a_state_that_cannot_occur_is_refused_with_the_reason(tmp_path, library_data):
    import yaml
    library_data["module_types"]["4"]["thresholds_kpa"]["minus"]["mean"] = -10.0
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(library_data))
    result = muaori("plan", "paper_3unit", "--library", path, "--state", "11", "--from", "01")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "start state refused" in result.stderr and "cannot occur" in result.stderr
    assert "-10 kPa" in result.stderr


def test_a_plan_that_passes_over_a_closer_configuration_says_why():
    # the default syringe (60 mL, half full) cannot reach s^{01}: its exact tip gets s^{00}
    report = muaori("plan", "paper_2unit", "--target=-0.83,0.48,48.38", "--json", check_json=True)
    assert report["goal_state"] == "s^{00}" and report["predicted_error_mm"] > 1.0
    assert len(report["notes"]) == 1 and "s^{01}" in report["notes"][0]
    assert "syringe holds 30.00 mL" in report["notes"][0]
    table = muaori("plan", "paper_2unit", "--target=-0.83,0.48,48.38")
    assert report["notes"][0] in table.stdout
