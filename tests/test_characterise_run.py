"""`muaori characterise` as a user runs it: on the simulator with a hidden batch of modules,
then its library used by the other verbs and the closed loop; and once on the serial twins."""
import json

import pytest
import yaml

from cli import muaori
from muaori_ros.cli import main
from muaori_ros.model.actuator import load_actuator
from muaori_ros.model.library import load_library
from muaori_ros.runner import build_graph, run_scene
from muaori_ros.scene import load_scene, with_library
from sim_driver.batch import (closed_loop_scene, leg_outcome, specimen_truth, type_truth,
                              write_batch_library)

DESIGN = "[3//1]"
SEED = 40
FLOW_ML_MIN = 20.0          # the demo scene's sequencer and planner


@pytest.fixture(scope="module")
def characterised(tmp_path_factory):
    """Two specimens of a hidden batch (as far from the shipped library as the bounds allow:
    thresholds 1.5 kPa off, compliance 20 %), one cycle each, at the pump's top rate."""
    work = tmp_path_factory.mktemp("characterise")
    batch = write_batch_library(work / "batch.yaml", seed=11, at_bounds=True)
    out = work / "out"
    report = muaori("characterise", DESIGN, "--truth-library", batch, "--specimens", 2, "--cycles", 1,
                    "--rate", 30, "--seed", SEED, "--out", out, "--operator", "tester", "--json",
                    check_json=True, timeout=300)
    return work, batch, out, report


def test_it_writes_the_library_figure_and_a_bag_per_specimen(characterised):
    _, _, out, report = characterised
    assert report["library"] == str(out / "library.yaml") and not report["failed"]
    assert (out / "characterisation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in (out / "characterisation.svg").read_text()[:500]
    for specimen in ("S1", "S2"):
        assert (out / specimen / "bag" / "metadata.yaml").is_file()
        assert json.loads((out / specimen / "protocol.json").read_text())["phase"] == "done"
    library = load_library(out / "library.yaml")
    provenance = library.provenance
    assert provenance["source"] == "measured" and provenance["operator"] == "tester"
    assert [s["id"] for s in provenance["specimens"]] == ["S1", "S2"]
    assert provenance["logs"] == ["S1/bag", "S2/bag"] and provenance["rig"]["hardware"] == "sim"
    measured = library.module_type(3)
    assert measured.p_plus.source == "measured" and measured.p_plus.n == 2
    assert library.sources["module_types.3.cavity.compliance_ml_per_kpa"] == "measured"
    assert library.sources["module_types.2.cavity.compliance_ml_per_kpa"] == "estimate"   # not characterised


def test_the_fits_hold_the_batch_specimens_true_mean(characterised):
    _, batch, _, report = characterised
    truth_actuator = load_actuator(DESIGN, str(batch))
    truth = type_truth([specimen_truth(truth_actuator, SEED + k) for k in range(2)], truth_actuator, "3")
    fitted = report["types"]["3"]
    assert abs(fitted["thresholds_kpa"]["plus"]["mean"] - truth["plus"]) < 0.2
    assert abs(fitted["thresholds_kpa"]["minus"]["mean"] - truth["minus"]) < 0.2
    assert fitted["cavity"]["compliance_ml_per_kpa"]["value"] == pytest.approx(truth["compliance_ml_per_kpa"], rel=0.05)
    assert fitted["cavity"]["rest_volume_ml"]["value"] == pytest.approx(truth["rest_volume_ml"], rel=0.02)
    assert fitted["cavity"]["pop_volume_ml"]["value"] == pytest.approx(truth["pop_volume_ml"], rel=0.05)
    shipped = load_library().module_type(3)
    assert abs(shipped.p_plus.mean_kpa - truth["plus"]) > 0.2      # the batch is not our estimate


def test_a_folder_holding_a_library_is_refused(characterised, capsys):
    _, _, out, _ = characterised
    assert main(["characterise", DESIGN, "--out", str(out), "--specimens", "1"]) == 2
    error = capsys.readouterr().err
    assert "already holds 'library.yaml'" in error and error.count("\n") == 1


def test_a_missing_tip_track_is_refused_before_any_run(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["characterise", DESIGN, "--out", str(out), "--specimens", "1",
                 "--tip-track", str(tmp_path / "none.csv")]) == 2
    error = capsys.readouterr().err
    assert "--tip-track" in error and "no such file" in error and error.count("\n") == 1
    assert not out.exists()


def write_scene(tmp_path, design):
    """A five-second scene with just the sim node (quasi-static, 20 Hz)."""
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump({"name": "t", "design": design, "seed": 2, "hardware": "sim", "duration_s": 5,
                                    "nodes": {"sim": {"parameters": {"mode": "quasi-static",
                                                                     "sample_period_s": 0.05}}}}))
    return path


def test_every_verb_takes_the_measured_library(characterised, capsys, tmp_path):
    _, _, out, _ = characterised
    library = str(out / "library.yaml")
    for verb in (["states", DESIGN], ["plan", DESIGN, "--state", "1"], ["sim", DESIGN],
                 ["design", "--objective", "theta", "--method", "exhaustive", "--n-max", "1"]):
        assert main([*verb, "--library", library, "--json"]) == 0, verb
        report = json.loads(capsys.readouterr().out)
        if verb[0] == "sim":
            assert [s["direction"] for s in report["snaps"]] == ["+", "-"]
    # `muaori run --library`: every node on it, and the simulator's plant builds its units from
    # the measured curves (and their spreads)
    measured = load_library(library).module_type(3).cavity
    scene = with_library(load_scene(write_scene(tmp_path, design=DESIGN)), library)
    graph = build_graph(scene)
    try:
        plant = graph.nodes["sim"][0].plant
    finally:
        graph.shutdown()
    assert plant.unit_cavities[0].rest_volume_ml == pytest.approx(measured.rest_volume_ml, rel=0.05)
    assert plant.unit_cavities[0].compliance_ml_per_kpa == pytest.approx(measured.compliance_ml_per_kpa, rel=0.1)
    assert main(["run", str(write_scene(tmp_path, design=DESIGN)), "--library", library,
                 "--out", str(tmp_path / "run"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["topics"]["/muaori/pressure"] == 100


def leg_errors(batch, library, target_mm, seed, out):
    """One closed-loop leg: (true tip error mm, |predicted time over the leg's pumping - 1|)."""
    report = run_scene(closed_loop_scene(DESIGN, batch, library, target_mm, seed), out)
    outcome = leg_outcome(report, load_actuator(DESIGN, str(batch)), target_mm, FLOW_ML_MIN, seed)
    return outcome["tip error mm"], abs(outcome["pumping time error %"])


def test_the_closed_loop_on_the_characterised_library_meets_targets_closer_and_on_time(characterised, tmp_path):
    """The first specimen characterised, driven to a bent configuration under vacuum (where the
    keys' pressures matter most) by the stack on either library.

    The batch is drawn at the bounds (`at_bounds`: both thresholds 1.5 kPa low, compliance 20 %
    and rest volume 10 % low, keys as shipped), where what a characterisation corrects is far larger
    than what two specimens' draw can add, and the leg is driven on a specimen the library was
    fitted on. So it proves that the measured library reaches the planner, estimator and
    sequencer and moves the loop the right way on one leg; it does not prove that characterising
    pays on a typical batch or on specimens it never saw (a batch near the shipped library
    leaves nothing to gain and the specimens' draw something to lose): that is the bench's
    claim, pooled over batches (`bench/characterise.py --batch-seeds`, docs/characterise.md)."""
    _, batch, out, _ = characterised
    truth = load_actuator(DESIGN, str(batch))
    target = truth.pose(1, 0.6 * truth.diagram.groups[0].p_minus.mean_kpa).tip_mm
    shipped = leg_errors(batch, "", target, SEED, tmp_path / "shipped")
    measured = leg_errors(batch, str(out / "library.yaml"), target, SEED, tmp_path / "measured")
    assert measured[0] < shipped[0]
    assert measured[1] < shipped[1]


@pytest.mark.slow
def test_on_the_serial_twins_the_real_drivers_characterise_a_specimen(tmp_path):
    """One lean run through the Harvard and ASDX drivers: a 2 mm module (the smallest sweeps),
    prefilled, one cycle. The drivers speak their serial protocols to the twins, but on the
    graph's simulated clock (`twin_clock: simulated`): the plant advances and the twins answer
    and sample in graph time, so a loaded machine makes the run slower, never different (on
    the wall clock at 5x, a loaded machine's stalls left the estimator without readings for
    seconds of plant and an unconfirmed snap ran the sweep to the structural limit)."""
    batch = write_batch_library(tmp_path / "batch.yaml", seed=12)
    scene = yaml.safe_load(load_scene("characterise_twins").path.read_text())
    scene["twin_clock"] = "simulated"
    scene_path = tmp_path / "twins.yaml"
    scene_path.write_text(yaml.safe_dump(scene))
    report = muaori("characterise", "[2//1]", "--scene", scene_path, "--truth-library", batch,
                    "--specimens", 1, "--cycles", 1, "--rate", 30, "--fill", "prefilled", "--seed", 5,
                    "--out", tmp_path / "out", "--json", check_json=True, timeout=300)
    truth_actuator = load_actuator("[2//1]", str(batch))
    truth = type_truth([specimen_truth(truth_actuator, 5)], truth_actuator, "2")
    fitted = report["types"]["2"]
    assert load_library(tmp_path / "out" / "library.yaml").provenance["rig"]["hardware"] == "twins"
    assert "rest_volume_ml" not in fitted["cavity"] and not fitted["rest_volume_measured"]
    # one snap each way at the pump's top rate, ten readings a second: 0.08 and 0.31 kPa off
    # the unit's mean, the same on every run. p-: 0.18 of it is that one snap's own scatter
    # (the plant drew -16.09 kPa about the unit's -16.28), 0.13 the estimator placing the snap
    # early (on the simulator at this rate every inward snap came 0.16 +- 0.01 kPa early, about
    # a sample's worth; outward 0.04; half that at 20 readings a second): a bias of the
    # detector's, not the sampling's scatter (0.04 kPa sd). The bench, 2 x 2 snaps at 20 mL/min,
    # holds 0.2 kPa.
    assert abs(fitted["thresholds_kpa"]["plus"]["mean"] - truth["plus"]) < 0.5
    assert abs(fitted["thresholds_kpa"]["minus"]["mean"] - truth["minus"]) < 0.5
    assert fitted["cavity"]["compliance_ml_per_kpa"]["value"] == pytest.approx(truth["compliance_ml_per_kpa"], rel=0.05)


def test_a_module_that_does_not_snap_before_the_limit_ends_safely_without_a_library(tmp_path, capsys):
    """Printed 4 mm modules that would snap only at 55 kPa: the protocol stops at the library's
    structural limit less its guard (49 kPa), brings the pressure back and names the group."""
    truth = yaml.safe_load(load_library().path.read_text())
    four = truth["module_types"]["4"]
    four["structural_limits_kpa"]["max"]["value"] = 70.0
    four["thresholds_kpa"]["plus"].update(mean=55.0, spread=0.1)
    (tmp_path / "late.yaml").write_text(yaml.safe_dump(truth))
    out = tmp_path / "out"
    status = main(["characterise", "[4//1]", "--truth-library", str(tmp_path / "late.yaml"),
                   "--specimens", "2", "--cycles", "1", "--rate", "30", "--fill", "prefilled",
                   "--out", str(out), "--json"])
    captured = capsys.readouterr()
    assert status == 1 and captured.out, captured.err
    report = json.loads(captured.out)
    assert report["failed"] and report["library"] is None
    assert report["fault"]["kind"] == "missing_snap" and report["fault"]["specimen"] == "S1"
    assert "no outward snap of Delta 4 mm" in report["fault"]["message"]
    assert "structural limit (49 kPa)" in report["fault"]["message"]
    assert not (out / "library.yaml").exists() and not (out / "S2").exists()   # the session stopped
    record = json.loads((out / "S1" / "protocol.json").read_text())
    assert record["phase"] == "aborted" and record["legs"][-1]["phase"] == "safe_return"
    assert abs(record["legs"][-1]["pressure_end_kpa"]) < 4.0          # back towards 0 kPa
