"""`muaori characterise` as a user runs it: on the simulator with a hidden batch of modules,
then its library used by the other verbs and the closed loop; and once on the serial twins."""
import json
from dataclasses import replace

import numpy as np
import pytest
import yaml

from cli import muaori
from muaori_ros.io.pump_log import read_pump_bag
from muaori_ros.model.actuator import load_actuator
from muaori_ros.model.library import load_library
from muaori_ros.runner import run_scene
from muaori_ros.scene import load_scene
from sim_driver.batch import specimen_truth, type_truth, write_batch_library
from sim_driver.parameters import PlantParameters
from sim_driver.plant import Plant
from sim_driver.tracker import true_tips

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


def test_a_folder_holding_a_library_is_refused(characterised):
    _, batch, out, _ = characterised
    result = muaori("characterise", DESIGN, "--out", out, "--specimens", 1)
    assert result.returncode == 2 and "already holds 'library.yaml'" in result.stderr
    assert result.stderr.count("\n") == 1


def test_every_verb_takes_the_measured_library(characterised, tmp_path):
    _, _, out, _ = characterised
    library = out / "library.yaml"
    states = muaori("states", DESIGN, "--library", library, "--json", check_json=True)
    assert states["design"] == DESIGN
    plan = muaori("plan", DESIGN, "--library", library, "--state", "1", "--json", check_json=True)
    assert plan["waypoints"]
    sim = muaori("sim", DESIGN, "--library", library, "--json", check_json=True)
    assert [s["direction"] for s in sim["snaps"]] == ["+", "-"]
    # the simulator's plant builds its units from the measured curves (and their spreads)
    measured = load_library(library)
    plant = Plant(load_actuator(DESIGN, str(library)), PlantParameters(), seed=3)
    assert plant.unit_cavities[0].rest_volume_ml == pytest.approx(measured.module_type(3).cavity.rest_volume_ml,
                                                                  rel=0.05)


def leg_errors(design, batch, library, target_mm, seed, out):
    """One closed-loop leg: the true tip's error (mm), and the planner's predicted time against
    the pumping the leg took: its volume at the sequencer's full rate (the time the plan's
    volume stands for; the sequencer's slow approach to each set-point and its settling add
    the same seconds whatever the library)."""
    scene = load_scene("demo")
    nodes = []
    for node in scene.nodes:
        parameters = dict(node.parameters)
        if "design" in node.kind.scene_parameters:
            parameters["design"] = design
        if "library" in node.kind.scene_parameters:
            parameters["library"] = library
        if node.kind.name == "sim":
            parameters.update(library=str(batch), seed=seed)
        if node.kind.name == "planner":
            parameters.update(targets_mm=", ".join(f"{v:.4f}" for v in target_mm), target_states="")
        if node.kind.name != "markers":
            nodes.append(replace(node, parameters=parameters))
    report = run_scene(replace(scene, design=design, seed=seed, nodes=tuple(nodes)), out)
    leg = report["targets"][0]
    start, end = leg["started_s"], leg["started_s"] + leg["seconds"]
    log = read_pump_bag(report["bag"])
    _, tip, _ = true_tips(load_actuator(design, str(batch)), report["bag"], [end], log=log,
                          tube_resistance_kpa_s_per_ml=PlantParameters().tube_resistance_kpa_s_per_ml)
    during = (log.t_s >= start) & (log.t_s <= end)
    pumped_s = float(np.sum(np.abs(np.diff(log.volume_ml[during])))) / FLOW_ML_MIN * 60.0
    return float(np.linalg.norm(tip[0] - target_mm)), abs(leg["predicted_seconds"] / pumped_s - 1.0)


def test_the_closed_loop_on_the_characterised_library_meets_targets_closer_and_on_time(characterised, tmp_path):
    """The first specimen characterised, driven to a bent configuration under vacuum (where the
    keys' pressures matter most) by the stack on either library."""
    _, batch, out, _ = characterised
    truth = load_actuator(DESIGN, str(batch))
    target = truth.pose(1, 0.6 * truth.diagram.groups[0].p_minus.mean_kpa).tip_mm
    shipped = leg_errors(DESIGN, batch, "", target, SEED, tmp_path / "shipped")
    measured = leg_errors(DESIGN, batch, str(out / "library.yaml"), target, SEED, tmp_path / "measured")
    assert measured[0] < shipped[0]
    assert measured[1] < shipped[1]


@pytest.mark.slow
def test_on_the_serial_twins_the_real_drivers_characterise_a_specimen(tmp_path):
    batch = write_batch_library(tmp_path / "batch.yaml", seed=12)
    scene = yaml.safe_load(open(load_scene("characterise_twins").path))
    scene["twin_time_scale"] = 10.0
    scene_path = tmp_path / "twins.yaml"
    scene_path.write_text(yaml.safe_dump(scene))
    report = muaori("characterise", DESIGN, "--scene", scene_path, "--truth-library", batch, "--specimens", 1,
                    "--cycles", 1, "--rate", 30, "--fill", "prefilled", "--seed", 5, "--out", tmp_path / "out",
                    "--json", check_json=True, timeout=300)
    truth_actuator = load_actuator(DESIGN, str(batch))
    truth = type_truth([specimen_truth(truth_actuator, 5)], truth_actuator, "3")
    fitted = report["types"]["3"]
    assert load_library(tmp_path / "out" / "library.yaml").provenance["rig"]["hardware"] == "twins"
    assert "rest_volume_ml" not in fitted["cavity"] and not fitted["rest_volume_measured"]
    assert abs(fitted["thresholds_kpa"]["plus"]["mean"] - truth["plus"]) < 1.0
    assert fitted["cavity"]["compliance_ml_per_kpa"]["value"] == pytest.approx(truth["compliance_ml_per_kpa"], rel=0.1)
