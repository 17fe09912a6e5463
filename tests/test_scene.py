import pytest
import yaml

from muaori_ros.errors import SimulationError
from sim_driver.scene import load_scene, scene_from_mapping

SCENE = {"design": "[2//3;4//6]", "seed": 3,
         "plant": {"syringe_capacity_ml": 100.0, "mode": "quasi-static",
                   "thresholds_kpa": [[18.0, -14.0], [35.0, -28.0]]},
         "faults": {"leak_ml_min": 0.1, "break_unit": 1, "break_pressure_kpa": 45.0},
         "sensor": {"noise_kpa": 0.1, "faults": {"dropouts_s": [[1.0, 2.0]]}}}


def test_a_scene_file_sets_plant_faults_and_sensor(tmp_path):
    path = tmp_path / "scene.yaml"
    path.write_text(yaml.safe_dump(SCENE))
    scene = load_scene(path)
    plant = scene.plant()
    assert plant.thresholds_kpa == ((18.0, -14.0), (35.0, -28.0))
    assert plant.mode == "quasi-static" and plant.parameters.faults.break_unit == 1
    assert scene.sensor.noise_kpa == 0.1 and scene.sensor.faults.dropouts_s == ((1.0, 2.0),)
    assert scene.seed == 3


@pytest.mark.parametrize("change, message", [
    ({"plant": {"tube_resistance": 1.0}}, "unknown key 'tube_resistance'"),
    ({"faults": {"leak_ml_min": -1.0}}, "leak_ml_min must be a finite number >= 0"),
    ({"plant": {"syringe_capacity_ml": 0.0}}, "syringe_capacity_ml must be"),
    ({"sensor": {"output": "i2c"}}, "sensor output 'i2c'"),
    ({"seed": "x"}, "seed must be an integer"),
    ({"colour": "red"}, "unknown key 'colour'"),
])
def test_a_bad_scene_is_refused_with_a_message(change, message):
    with pytest.raises(SimulationError, match=message):
        scene_from_mapping({**SCENE, **change})


def test_a_missing_scene_file_is_reported(tmp_path):
    with pytest.raises(SimulationError, match="cannot read"):
        load_scene(tmp_path / "nope.yaml")
