"""The estimator in the closed loop where the sequencer keeps changing the rate: a long stack
whose unit snaps are small against the sensor's noise, and a short one at 30 mL/min.

The sequencer slows down inside its slow band by the square root of the noisy pressure
error, so near a set-point the flow jitters by several mL/min from sample to sample; the
tube's drop R q jitters with it. Every sample comes from the simulator's Plant and (for the
long stack) the scene's ASDX sensor model: 14-bit counts, 0.05 kPa noise, 20 Hz."""
import pytest

from muaori_ros.control.closed_loop import run_on_plant, true_group_state
from muaori_ros.estimation.estimator import Estimator
from muaori_ros.control.planner import Planner, PlannerSettings, StateGoal, Syringe
from muaori_ros.control.sequencer import SequencerSettings
from muaori_ros.estimation.detector import DetectorConfig
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from sim_driver.parameters import PlantParameters
from sim_driver.plant import Plant
from sim_driver.sensor import SensorModel

FLOW = 30.0   # mL/min, the scenes' rate
TWELVE = "[2//1;2//1;2//1;3//3;3//3;3//3;4//5;4//5;4//5;3\\\\2;3\\\\2;3\\\\2]"   # paper_12unit


def closed_loop(actuator, plant, goal, period_s, sensor=None):
    resistance = plant.parameters.tube_resistance_kpa_s_per_ml
    plan = Planner(actuator, PlannerSettings(flow_ml_min=FLOW)).plan(
        [StateGoal(goal)], 0, 0.0, Syringe(plant.parameters.syringe_capacity_ml, plant.syringe_remaining_ml))
    estimator = Estimator(actuator, DetectorConfig(tube_resistance_kpa_per_ml_min=resistance / 60.0))
    result = run_on_plant(plan, actuator, plant,
                          SequencerSettings(flow_ml_min=FLOW, tube_resistance_kpa_s_per_ml=resistance),
                          period_s=period_s, believed_state=estimator, sensor=sensor)
    return plan, estimator, result


def scene_sensor(seed):
    """The paper_12unit scene's sensor: digital ASDX, 0.05 kPa noise, one reading per call."""
    model, index = SensorModel(noise_kpa=0.05, seed=seed), [0]

    def read(plant):
        reading = model.read(index[0], plant.t_s, plant.sensor_pressure_kpa)
        index[0] += 1
        return float(reading.pressure_kpa[0]) if reading.valid[0] else None
    return read


def test_every_unit_snap_of_a_twelve_module_stack_is_seen_under_the_scenes_sensor(library):
    actuator = Actuator(parse_design(TWELVE), library)
    plant = Plant(actuator, PlantParameters(syringe_capacity_ml=500.0, syringe_fill_ml=300.0,
                                            mode="quasi-static"), seed=1)
    goal = 1 << 0   # the Delta = 2 mm group out: three unit snaps of about 0.15-0.3 kPa each
    plan, estimator, result = closed_loop(actuator, plant, goal, 0.05, scene_sensor(1))
    assert result.progress.fault is None, result.events
    assert result.progress.phase == "done"
    assert true_group_state(actuator, plant.unit_states) == goal
    assert result.progress.snaps_confirmed == plan.snaps_expected == 1
    assert len(result.snaps) == 3
    # one detected event per unit snap, each where the plant snapped and given to that group
    assert len(estimator.events) == len(result.snaps)
    for event, truth in zip(estimator.events, result.snaps):
        assert event.snap.direction == truth.direction
        assert abs(event.snap.t_s - truth.t_s) <= 3 * 0.05
        assert event.attribution.delta_mm == truth.delta_mm
        assert abs(event.snap.step_kpa) < 0.5   # a small snap indeed


@pytest.mark.parametrize("seed,state", [(1, "01"), (2, "01"), (2, "11")])
def test_rate_changes_at_30_ml_min_give_no_false_events(library, seed, state):
    actuator = Actuator(parse_design("[4\\\\2;3//6;4\\\\2]"), library)
    plant = Plant(actuator, PlantParameters(syringe_capacity_ml=150.0, syringe_fill_ml=90.0,
                                            mode="quasi-static"), seed=seed)
    goal = actuator.diagram.parse_state(state)
    plan, estimator, result = closed_loop(actuator, plant, goal, 0.1)
    assert result.progress.phase == "done", result.events
    assert result.progress.snaps_confirmed == plan.snaps_expected > 0
    assert [e.snap.direction for e in estimator.events] == [s.direction for s in result.snaps]
