import shutil

import pytest

from tests.cli import muaori


def test_states_json_for_the_paper_two_unit_design():
    report = muaori("states", "[2//3;4//6]", "--json", check_json=True)
    assert report["design"] == "[2//3;4//6]"
    assert report["groups"] == [2, 4]
    assert report["states"] == ["s^{00}", "s^{10}", "s^{01}", "s^{11}"]
    assert len(report["transitions"]) == 6
    assert {t["direction"] for t in report["transitions"]} == {"+", "-"}
    assert {"from", "to", "threshold_kpa", "direction"} <= set(report["transitions"][0])
    kinds = [c["kind"] for c in report["configurations"]]
    assert kinds.count("stable") == 4 and len(kinds) == 16
    config = report["configurations"][0]
    assert {"state", "kind", "pressure_kpa", "tip_mm", "deployment", "theta_act_deg"} <= set(config)
    assert config["tip_mm"] == pytest.approx([0.0, 0.0, 48.0])
    assert report["paths_from_rest"]["s^{01}"]["steps"][:2] == [
        "rise above p+_4 to 37.40 kPa -> s^{11}", "fall below p-_2 to -15.20 kPa -> s^{01}"]


def test_states_table_names_states_and_transitions():
    result = muaori("states", "paper_3unit")
    assert result.returncode == 0, result.stderr
    assert "[4\\\\2;3//6;4\\\\2]" in result.stdout and "s^{11}" in result.stdout
    assert "threshold kPa" in result.stdout


def test_states_plot_is_written(tmp_path):
    out = tmp_path / "states.png"
    result = muaori("states", "[2//3;4\\\\3]", "--plot", out)
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 10_000 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_fifteen_module_design_is_answered():
    design = "[" + ";".join(["2//1", "3\\\\4", "4//2", "K//", "3//6"] * 3) + "]"
    report = muaori("states", design, "--json", check_json=True)
    assert len(report["states"]) == 8 and len(report["transitions"]) == 14


@pytest.mark.parametrize("args, message", [
    (("states", "[2//3;5//2]"), "module 2 '5//2': Delta must be K, 2, 3 or 4"),
    (("states", "[2//0]"), "side must be 1..6"),
    (("states", "[2//3]", "--library", "/nonexistent.yaml"), "cannot read"),
])
def test_bad_input_exits_2_with_a_message(args, message):
    result = muaori(*args)
    assert result.returncode == 2
    assert message in result.stderr and "Traceback" not in result.stderr


def test_library_with_nan_exits_2(tmp_path, library_data):
    import yaml
    library_data["module_types"]["2"]["keys"]["B"]["phi_deg"]["value"] = float("nan")
    path = tmp_path / "lib.yaml"
    path.write_text(yaml.safe_dump(library_data))
    result = muaori("states", "[2//3]", "--library", path)
    assert result.returncode == 2 and "module_types.2.keys.B.phi_deg.value: must be finite" in result.stderr


def test_console_script_is_installed():
    assert shutil.which("muaori"), "pip install -e . should put `muaori` on PATH"


@pytest.mark.parametrize("group, side, value, occur, cannot", [
    ("4", "minus", -10.0, ["s^{00}", "s^{10}", "s^{11}"], "s^{01}"),   # Delta 4 snaps in first
    ("3", "plus", 40.0, ["s^{00}", "s^{01}", "s^{11}"], "s^{10}"),     # Delta 3 snaps out last
])
def test_states_of_a_library_with_unnested_thresholds_lists_what_can_occur(
        tmp_path, library_data, group, side, value, occur, cannot):
    import yaml
    library_data["module_types"][group]["thresholds_kpa"][side]["mean"] = value
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(library_data))
    report = muaori("states", "paper_3unit", "--library", path, "--json", check_json=True)
    assert report["states"] == occur and list(report["paths_from_rest"]) == occur
    assert len(report["transitions"]) == 4
    assert {t["from"] for t in report["transitions"]} | {t["to"] for t in report["transitions"]} \
        == set(occur)
    assert {c["state"] for c in report["configurations"]} == set(occur)
    [entry] = report["unreachable"]
    assert entry["state"] == cannot and "cannot occur" in entry["reason"]
    assert f"{value:g} kPa" in entry["reason"]
    table = muaori("states", "paper_3unit", "--library", path)
    assert table.returncode == 0, table.stderr
    assert "3 states from rest, 4 transitions (1 cannot occur)" in table.stdout
    assert entry["reason"] in table.stdout


def test_states_of_the_paper_library_are_all_reachable():
    report = muaori("states", "paper_3unit", "--json", check_json=True)
    assert len(report["states"]) == 4 and len(report["transitions"]) == 6
    assert report["unreachable"] == []


def test_each_unreachable_state_has_its_own_explanation(tmp_path, library_data):
    import yaml
    library_data["module_types"]["4"]["thresholds_kpa"]["minus"]["mean"] = -10.0
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(library_data))
    report = muaori("states", "[2//1;3//2;4//3]", "--library", path, "--json", check_json=True)
    reasons = {entry["state"]: entry["reason"] for entry in report["unreachable"]}
    assert set(reasons) == {"s^{001}", "s^{101}", "s^{011}"}
    assert len(set(reasons.values())) == 3
    assert "(Delta 2 mm in, Delta 3 mm in, Delta 4 mm out)" in reasons["s^{001}"]
    assert "(Delta 2 mm in, Delta 3 mm out, Delta 4 mm out)" in reasons["s^{011}"]
