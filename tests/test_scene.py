"""The simulator's plant setup from a mapping, and the run scenes that feed it."""
import pytest

from muaori_ros.commands.serve_sim import scene_plant
from muaori_ros.errors import ParameterError, SceneError, SimulationError
from muaori_ros.runtime.local import LocalGraph
from muaori_ros.nodes.sim import SimNode
from muaori_ros.scene import load_scene
from sim_driver.scene import scene_from_mapping

SCENE = {"design": "[2//3;4//6]", "seed": 3,
         "plant": {"syringe_capacity_ml": 100.0, "mode": "quasi-static",
                   "thresholds_kpa": [[18.0, -14.0], [35.0, -28.0]]},
         "faults": {"leak_ml_min": 0.1, "break_unit": 1, "break_pressure_kpa": 45.0},
         "sensor": {"noise_kpa": 0.1, "faults": {"dropouts_s": [[1.0, 2.0]]}}}


def test_a_mapping_sets_plant_faults_and_sensor():
    scene = scene_from_mapping(SCENE)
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
    ({"seed": -1}, "seed must be an integer >= 0"),
    ({"sensor": {"seed": -2}}, "sensor seed must be an integer >= 0"),
    ({"colour": "red"}, "unknown key 'colour'"),
])
def test_a_bad_scene_is_refused_with_a_message(change, message):
    with pytest.raises(SimulationError, match=message):
        scene_from_mapping({**SCENE, **change})


def test_a_run_scenes_sim_node_and_serve_sim_build_the_same_plant():
    scene = load_scene("fault_leak")
    sim = next(n for n in scene.nodes if n.kind.name == "sim")
    node = LocalGraph(parameters={"sim": sim.parameters}).add_node(SimNode, "sim")
    served = scene_plant("fault_leak")
    assert served.plant_parameters == node.plant.parameters
    assert served.plant_parameters.faults.leak_ml_min == 4.0
    assert served.plant().thresholds_kpa == node.plant.thresholds_kpa
    assert served.sensor == node.sensor and served.seed == 1


def test_serve_sim_refuses_a_run_scene_without_a_sim_node():
    with pytest.raises(SceneError, match="has no sim node"):
        scene_plant("serve_sim")


def test_a_badly_typed_sim_parameter_in_a_run_scene_is_refused(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("design: paper_2unit\nduration_s: 10\nnodes:\n  sim:\n"
                    "    parameters: {fault_leak_ml_min: 4}\n")
    with pytest.raises(ParameterError, match="fault_leak_ml_min' must be a double"):
        scene_plant(str(path))
