"""The sequencer closed loop against the simulator's Plant: no canned pressures, every sample
comes from the plant's physics. The belief comes from the real Estimator fed the sensor stream
where it is the point of the test, and from the plant's true unit branches (an ideal
estimator) where a test is about the sequencer's own reaction to a plant fault."""
import math

import pytest

from muaori_ros.control.closed_loop import run_on_plant, true_group_state
from muaori_ros.estimation.estimator import Estimator
from muaori_ros.control.planner import Planner, PlannerSettings, PointGoal, StateGoal, Syringe
from muaori_ros.control.sequencer import Sequencer, SequencerSettings
from muaori_ros.errors import SequencerError
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from sim_driver.parameters import Faults, PlantParameters, poiseuille_resistance
from sim_driver.plant import Plant

FLOW = 30.0          # mL/min: faster than the paper's 10 to keep the suite quick
PAPER_FLOW = 10.0    # mL/min, the paper's rate: the estimator-in-the-loop runs use it
PERIOD = 0.1         # s, control period
SETTINGS = SequencerSettings(flow_ml_min=FLOW)


@pytest.fixture(scope="module")
def two_unit(library):
    return Actuator(parse_design("[2//3;4//6]"), library)


@pytest.fixture(scope="module")
def three_unit(library):
    return Actuator(parse_design("[4\\\\2;3//6;4\\\\2]"), library)


def plant_for(actuator, seed=1, **overrides):
    params = dict(syringe_capacity_ml=150.0, syringe_fill_ml=90.0, mode="quasi-static")
    params.update(overrides)
    return Plant(actuator, PlantParameters(**params), seed=seed)


def plan_for(actuator, plant, goals, flow=FLOW, **kwargs):
    planner = Planner(actuator, PlannerSettings(flow_ml_min=flow))
    return planner.plan(goals, 0, 0.0, Syringe(plant.parameters.syringe_capacity_ml,
                                               plant.syringe_remaining_ml), **kwargs)


def run(actuator, plant, plan, settings=SETTINGS, **kwargs):
    """Ideal estimator unless `believed_state` is given."""
    return run_on_plant(plan, actuator, plant, settings, period_s=PERIOD, **kwargs)


@pytest.mark.parametrize("state", ["10", "01", "11"])
def test_each_state_of_the_two_unit_design_is_reached_with_every_snap_confirmed_by_the_estimator(
        two_unit, state):
    goal = two_unit.diagram.parse_state(state)
    plant = plant_for(two_unit)
    plan = plan_for(two_unit, plant, [StateGoal(goal)], flow=PAPER_FLOW)
    result = run(two_unit, plant, plan, SequencerSettings(flow_ml_min=PAPER_FLOW),
                 believed_state=Estimator(two_unit))
    assert result.progress.phase == "done", result.events
    assert result.progress.fault is None
    assert true_group_state(two_unit, plant.unit_states) == goal
    assert result.progress.snaps_confirmed == plan.snaps_expected > 0
    assert len(result.snaps) == sum(len(w.snaps) for w in plan.waypoints)   # one unit per group here
    assert abs(plant.cavity_pressure_kpa) <= SETTINGS.tolerance_kpa + 1e-9
    assert plant.commanded_flow_ml_min == 0.0


def test_target_points_are_reached_with_the_error_the_model_predicts(three_unit):
    d = three_unit.diagram
    t1 = tuple(three_unit.pose(d.parse_state("11"), -19.8).tip_mm + [1.0, 0.0, 0.0])
    t2 = tuple(three_unit.pose(d.parse_state("01"), -26.5).tip_mm)
    plant = plant_for(three_unit, seed=2)
    plan = plan_for(three_unit, plant, [PointGoal(t1), PointGoal(t2)], order="decreasing", cycles=2)
    result = run(three_unit, plant, plan)
    assert result.progress.phase == "done", result.events
    assert [o.state for o in result.legs] == [3, 2, 3, 2]
    for outcome in result.legs:
        # the settled pressure is within the tolerance of the set-point: the tip within a few
        # hundredths of a mm of the model's prediction
        assert outcome.error_mm == pytest.approx(outcome.predicted_error_mm, abs=0.1)
    assert result.progress.snaps_confirmed == plan.snaps_expected


def test_the_dynamic_plant_with_tubing_lag_is_also_driven_to_the_goal(two_unit):
    plant = plant_for(two_unit, mode="dynamic")
    plan = plan_for(two_unit, plant, [StateGoal(1)])
    result = run(two_unit, plant, plan)
    assert plant.describe()["mode"] == "dynamic"
    assert result.progress.phase == "done", result.events
    assert true_group_state(two_unit, plant.unit_states) == 1


def test_a_late_snap_is_retried_with_bounded_overshoot_then_met(two_unit):
    # the 2 mm unit snaps 0.6 kPa past the plan's set-point (17.5 + 2 sigma = 19.1 kPa)
    plant = plant_for(two_unit, thresholds_kpa=((19.7, -14.0), (35.0, -28.5)))
    plan = plan_for(two_unit, plant, [StateGoal(1)])
    result = run(two_unit, plant, plan)
    assert result.progress.phase == "done", result.events
    assert any("snap late" in e for e in result.events)
    assert max(result.trace["cavity_kpa"]) < 19.1 + SETTINGS.overshoot_step_kpa + 0.5


def test_the_status_key_follows_the_progress_at_every_tick(two_unit, monkeypatch):
    """The node reports a status when `status_key()` changes instead of building `progress()`
    at every tick: the key must be the progress's (phase, waypoint, snaps confirmed) always."""
    seen = []
    tick = Sequencer.tick

    def checked_tick(self, *args, **kwargs):
        flow = tick(self, *args, **kwargs)
        progress = self.progress()
        seen.append((self.status_key(), (progress.phase, progress.waypoint, progress.snaps_confirmed)))
        return flow

    monkeypatch.setattr(Sequencer, "tick", checked_tick)
    # two waypoints, a late snap on the way (retries, confirmed groups mid-waypoint)
    plant = plant_for(two_unit, thresholds_kpa=((19.7, -14.0), (35.0, -28.5)))
    plan = plan_for(two_unit, plant, [StateGoal(1), StateGoal(2)])
    result = run(two_unit, plant, plan, believed_state=Estimator(two_unit))
    assert result.progress.phase == "done", result.events
    assert all(key == expected for key, expected in seen)
    assert len({key for key, _ in seen}) >= 5         # phases, waypoints and snaps all moved


def test_a_unit_that_never_snaps_ends_in_the_safe_state_after_the_overshoot(two_unit):
    plant = plant_for(two_unit, thresholds_kpa=((17.5, -14.0), (46.0, -28.5)))
    plan = plan_for(two_unit, plant, [StateGoal(3)])
    result = run(two_unit, plant, plan)
    fault = result.progress.fault
    assert result.progress.phase == "safe" and fault.kind == "missing_snap"
    assert "Delta = 4 mm out" in fault.message
    assert result.progress.snaps_confirmed == 1 < plan.snaps_expected == 2   # the 2 mm one came
    assert max(result.trace["cavity_kpa"]) <= 37.4 + SETTINGS.max_overshoot_kpa + 0.5
    assert abs(plant.cavity_pressure_kpa) <= SETTINGS.return_tolerance_kpa + 0.1
    assert plant.commanded_flow_ml_min == 0.0


def test_a_stalled_pump_stops_and_is_named(two_unit):
    plant = plant_for(two_unit, faults=Faults(stall_at_pumped_ml=8.0))
    plan = plan_for(two_unit, plant, [StateGoal(1)])
    result = run(two_unit, plant, plan)
    assert result.progress.phase == "safe" and result.progress.fault.kind == "pump_fault"
    assert plant.commanded_flow_ml_min == 0.0
    assert plant.pumped_volume_ml == pytest.approx(8.0, abs=0.05)


def test_a_leak_exhausts_the_volume_budget_and_the_pressure_is_returned(two_unit):
    plant = plant_for(two_unit, faults=Faults(leak_ml_min=20.0))
    plan = plan_for(two_unit, plant, [StateGoal(1)])
    result = run(two_unit, plant, plan)
    assert result.progress.phase == "safe" and result.progress.fault.kind == "volume_budget"
    assert "leak" in result.progress.fault.message
    assert plant.commanded_flow_ml_min == 0.0


def test_a_sensor_dropout_is_stale_and_the_model_volume_at_zero_is_restored(two_unit):
    plant = plant_for(two_unit)
    plan = plan_for(two_unit, plant, [StateGoal(1)])

    def sensor(p):
        return None if p.t_s > 20.0 else p.sensor_pressure_kpa

    settings = SequencerSettings(flow_ml_min=FLOW,
                                 tube_resistance_kpa_s_per_ml=plant.parameters.tube_resistance_kpa_s_per_ml)
    result = run(two_unit, plant, plan, settings, sensor=sensor)
    assert result.progress.phase == "safe" and result.progress.fault.kind == "stale_sensor"
    assert result.progress.fault.t_s == pytest.approx(20.0 + SETTINGS.stale_after_s, abs=2 * PERIOD)
    assert any("by volume" in e for e in result.events)
    assert abs(plant.cavity_pressure_kpa) < 1.0          # by the cavity model alone


def test_over_pressure_at_the_sensor_stops_and_returns(two_unit):
    # a thin tube: the drop R q at full rate puts the sensor past the alarm window
    thin = poiseuille_resistance(1.0, 0.7)
    plant = plant_for(two_unit, tube_resistance_kpa_s_per_ml=thin)
    plan = plan_for(two_unit, plant, [StateGoal(3)])
    result = run(two_unit, plant, plan)
    assert result.progress.phase == "safe" and result.progress.fault.kind == "over_pressure"
    assert abs(plant.sensor_pressure_kpa) <= SETTINGS.return_tolerance_kpa + 0.1


def test_cancel_stops_the_pump_and_brings_pressure_back(two_unit):
    plant = plant_for(two_unit)
    plan = plan_for(two_unit, plant, [StateGoal(3)])
    result = run(two_unit, plant, plan, cancel_at_s=25.0)
    assert result.progress.phase == "safe" and result.progress.fault.kind == "cancelled"
    assert abs(plant.cavity_pressure_kpa) <= SETTINGS.return_tolerance_kpa + 0.1


def test_a_belief_the_plan_does_not_expect_is_a_fault(two_unit):
    plant = plant_for(two_unit)
    plan = plan_for(two_unit, plant, [StateGoal(1)])
    result = run(two_unit, plant, plan, believed_state=lambda p: 2 if p.t_s > 10.0 else 0)
    assert result.progress.fault.kind == "unexpected_state"
    assert "s^{01}" in result.progress.fault.message


def test_saturated_or_missing_samples_and_bad_settings_are_handled(two_unit):
    plant = plant_for(two_unit)
    plan = plan_for(two_unit, plant, [StateGoal(1)])
    sequencer = Sequencer(plan, two_unit, SETTINGS)
    with pytest.raises(SequencerError, match="start"):
        sequencer.tick(0.0)
    sequencer.on_pressure(0.0, 0.0)
    sequencer.on_state(0.0, 0)
    sequencer.start(0.0)
    assert sequencer.tick(0.0) > 0
    sequencer.on_pressure(0.1, math.nan)        # a dropped sample: ignored, not a number
    assert sequencer.tick(0.1) > 0
    sequencer.on_pressure(0.2, None, saturated="high")
    assert sequencer.tick(0.2) == 0.0
    assert sequencer.fault.kind == "over_pressure"
    with pytest.raises(SequencerError, match="min_flow"):
        Sequencer(plan, two_unit, SequencerSettings(flow_ml_min=1.0, min_flow_ml_min=2.0))
    with pytest.raises(SequencerError, match="finite"):
        Sequencer(plan, two_unit, SequencerSettings(tolerance_kpa=math.nan))



def run_one_tick_late(actuator, plant, plan, settings, max_seconds=600.0):
    """The sequencer as its node runs it: at each tick the newest sample is the one taken at
    the previous tick, before that tick's command reached the pump (the sensor's samples and
    the control ticks share a period; a sample stamped with a tick's time arrives after it).
    Returns how many times the pump was started."""
    sequencer = Sequencer(plan, actuator, settings)
    t = plant.t_s
    sequencer.on_pressure(t, plant.sensor_pressure_kpa)
    sequencer.on_state(t, true_group_state(actuator, plant.unit_states))
    sequencer.start(t)
    starts, flow = 0, 0.0
    while not sequencer.finished and t < max_seconds:
        command = sequencer.tick(t)
        sample = plant.sensor_pressure_kpa          # taken at t, under the previous command
        starts += flow == 0.0 and command != 0.0
        flow = command
        plant.set_flow(flow)
        plant.advance(t + PERIOD)
        sequencer.on_pressure(t, sample)
        sequencer.on_pump(t + PERIOD, plant.pumped_volume_ml)
        sequencer.on_state(t + PERIOD, true_group_state(actuator, plant.unit_states))
        t += PERIOD
    return sequencer, starts


@pytest.mark.parametrize("state", ["10", "11"])
def test_each_set_point_is_met_in_one_approach_behind_a_resistive_tube(two_unit, state):
    """The cavity pressure the sequencer drives is the reading minus R times the flow that
    reading was taken under: paired with the flow just commanded instead, every slow-down
    near a set-point read the cavity R dq too high, the pump stopped short and went again --
    dozens of bursts at one set-point (issue 24: 57 at 19.1 kPa in paper_12unit)."""
    plant = plant_for(two_unit)
    plan = plan_for(two_unit, plant, [StateGoal(two_unit.diagram.parse_state(state))])
    settings = SequencerSettings(flow_ml_min=FLOW,
                                 tube_resistance_kpa_s_per_ml=plant.parameters.tube_resistance_kpa_s_per_ml)
    sequencer, starts = run_one_tick_late(two_unit, plant, plan, settings)
    assert sequencer.phase == "done", sequencer.events
    # a burst per set-point, and a second one for at most one of them (a settled pressure just
    # outside the tolerance)
    assert starts <= len(plan.waypoints) + 1, (starts, len(plan.waypoints))
