import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from muaori_ros.control.configurations import ConfigurationSet
from muaori_ros.control.planner import (Planner, PlannerSettings, PointGoal, StateGoal, Syringe,
                                        structural_limits_kpa)
from muaori_ros.errors import PlanError
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.library import parse_library

BIG = Syringe(200.0, 100.0)


@pytest.fixture(scope="module")
def two_unit(library):
    return Actuator(parse_design("[2//3;4//6]"), library)


@pytest.fixture(scope="module")
def three_unit(library):
    return Actuator(parse_design("[4\\\\2;3//6;4\\\\2]"), library)


@pytest.fixture(scope="module")
def planner(two_unit):
    return Planner(two_unit)


def tip(actuator, state, pressure):
    return tuple(actuator.pose(state, pressure).tip_mm)


def test_a_discrete_configuration_as_target_is_met_exactly(two_unit, planner):
    # the paper's "just before s^{10} snaps in", at its holdable set-point
    p = -14.0 + 2 * 0.6
    plan = planner.plan([PointGoal(tip(two_unit, 1, p))], 0, 0.0, BIG)
    leg = plan.legs[0]
    assert (leg.goal.state, leg.goal.pressure_kpa) == (1, pytest.approx(p))
    assert leg.error_mm == pytest.approx(0.0, abs=1e-9)
    assert [w.expected_state for w in plan.waypoints] == [1, 1]


def test_a_target_between_thresholds_is_met_on_the_continuum_not_by_the_discrete_set(two_unit, library):
    target = tip(two_unit, 1, -6.3)  # s^{10} half way to its inward snap: no discrete point there
    continuous = Planner(two_unit).plan([PointGoal(target)], 0, 0.0, BIG)
    discrete = Planner(two_unit, PlannerSettings(continuum=False, max_error_mm=50.0)).plan([PointGoal(target)], 0, 0.0, BIG)
    assert continuous.legs[0].goal.kind == "continuum"
    assert continuous.legs[0].goal.pressure_kpa == pytest.approx(-6.3, abs=1e-3)
    assert continuous.predicted_error_mm < 1e-3
    assert discrete.legs[0].goal.kind in ("stable", "before", "after")
    assert discrete.predicted_error_mm > 0.5


@settings(max_examples=25, deadline=None)
@given(st.floats(-15, 15), st.floats(-15, 15), st.floats(30, 52))
def test_the_chosen_configuration_is_no_farther_than_any_holdable_grid_point(planner, x, y, z):
    target = (x, y, z)
    try:
        plan = planner.plan([PointGoal(target)], 0, 0.0, BIG)
    except PlanError as exc:
        assert "out of reach" in str(exc)
        return
    _, _, tips = planner.configurations.grid()
    nearest_grid = float(np.min(np.linalg.norm(tips - np.asarray(target), axis=-1)))
    assert plan.predicted_error_mm <= nearest_grid + planner.settings.tie_mm + 1e-9
    goal = plan.legs[0].goal
    assert planner.configurations.holds(goal.state, goal.pressure_kpa)


def test_named_state_follows_the_papers_path_and_is_costed_by_time_at_the_flow(two_unit, planner):
    plan = planner.plan([StateGoal(two_unit.diagram.parse_state("01"))], 0, 0.0, BIG)
    assert [w.expected_state for w in plan.waypoints] == [3, 2, 2]
    assert [[(s.delta_mm, s.direction) for s in w.snaps] for w in plan.waypoints] == \
        [[(2, "+"), (4, "+")], [(2, "-")], []]
    volume = two_unit.cavity_volume_ml
    pumped = (abs(volume(3, 37.4) - volume(0, 0.0)) + abs(volume(2, -15.2) - volume(3, 37.4))
              + abs(volume(2, 0.0) - volume(2, -15.2)))
    assert plan.predicted_seconds == pytest.approx(pumped / 10.0 * 60.0)
    assert plan.snaps_expected == 3


def test_from_another_state_the_plan_starts_from_that_belief(two_unit, planner):
    plan = planner.plan([StateGoal(3)], 2, -5.0, BIG)
    assert plan.waypoints[0].state_before == 2
    assert [(s.delta_mm, s.direction) for s in plan.waypoints[0].snaps] == [(2, "+")]


def test_a_syringe_too_small_rejects_the_plan_and_says_how_much_is_needed(planner):
    with pytest.raises(PlanError, match=r"needs 36\.41 mL infused .* syringe holds 30\.00 mL"):
        planner.plan([StateGoal(3)], 0, 0.0, Syringe(60.0, 30.0))
    with pytest.raises(PlanError, match="room for 0.00 mL"):
        planner.plan([StateGoal(0, -10.0)], 0, 0.0, Syringe(60.0, 60.0))


def test_a_better_configuration_needing_too_much_volume_is_skipped_with_its_reason(two_unit, planner):
    target = tip(two_unit, 3, 0.0)   # s^{11} at rest needs the 37 kPa rise
    plan = planner.plan([PointGoal(target)], 0, 0.0, Syringe(60.0, 30.0))
    leg = plan.legs[0]
    assert leg.goal.state != 3
    assert any("s^{11}" in r and "syringe holds 30.00 mL" in r for r in leg.rejected)
    assert leg.error_mm > 0


def test_pressure_limits_reject_a_goal_that_needs_a_higher_set_point(two_unit):
    limited = Planner(two_unit, PlannerSettings(pressure_limits_kpa=(-50.0, 30.0)))
    with pytest.raises(PlanError, match=r"needs a set-point of 37\.40 kPa, beyond the pressure limit 30 kPa"):
        limited.plan([StateGoal(3)], 0, 0.0, BIG)
    assert limited.limits_kpa == (-50.0, 30.0)
    assert structural_limits_kpa(two_unit) == (-60.0, 50.0)


def test_overlapping_threshold_margins_are_named_in_the_rejection(library_data):
    # make p-_2 and p-_4 overlap at 2 sigma: s^{01} can no longer be reached
    library_data["module_types"]["4"]["thresholds_kpa"]["minus"]["mean"] = -15.0
    library = parse_library(library_data)
    actuator = Actuator(parse_design("[2//3;4//6]"), library)
    with pytest.raises(PlanError, match="p-_2 = -14 .* overlap at a margin of 2 sigma"):
        Planner(actuator).plan([StateGoal(2)], 0, 0.0, BIG)


@pytest.mark.parametrize("target, message", [((math.nan, 0, 40), "finite"), ((0, 0), "three numbers"),
                                             ((0, 0, 500.0), "out of reach")])
def test_bad_or_unreachable_targets_are_rejected_with_a_reason(planner, target, message):
    with pytest.raises(PlanError, match=message):
        planner.plan([PointGoal(target)], 0, 0.0, BIG)


def test_bad_settings_and_requests_are_refused(two_unit, planner):
    with pytest.raises(PlanError, match="flow_ml_min"):
        Planner(two_unit, PlannerSettings(flow_ml_min=0.0))
    with pytest.raises(PlanError, match="order"):
        planner.plan([StateGoal(1)], 0, 0.0, BIG, order="random")
    with pytest.raises(PlanError, match="cycles"):
        planner.plan([StateGoal(1)], 0, 0.0, BIG, cycles=0)
    with pytest.raises(PlanError, match="syringe content"):
        planner.plan([StateGoal(1)], 0, 0.0, Syringe(10.0, 20.0))
    with pytest.raises(PlanError, match="at least one goal"):
        planner.plan([], 0, 0.0, BIG)


def test_quickest_tour_visits_every_target_no_slower_than_the_given_order(two_unit, planner):
    goals = [StateGoal(3), StateGoal(1), StateGoal(2), StateGoal(0, -10.0)]
    given_order = planner.plan(goals, 0, 0.0, BIG)
    quickest = planner.plan(goals, 0, 0.0, BIG, order="shortest")
    assert sorted((leg.goal.state, leg.goal.pressure_kpa) for leg in quickest.legs) == \
        sorted((leg.goal.state, leg.goal.pressure_kpa) for leg in given_order.legs)
    assert quickest.predicted_seconds <= given_order.predicted_seconds + 1e-9
    assert quickest.predicted_seconds < given_order.predicted_seconds  # this order is improvable


def test_ordered_targets_are_met_along_one_falling_sweep_and_the_rowing_cycle_repeats(three_unit):
    d = three_unit.diagram
    t1 = tip(three_unit, d.parse_state("11"), -21.2 + 1.4)   # T1: fall to p-_3
    t2 = tip(three_unit, d.parse_state("01"), -28.5 + 2.0)   # T2: fall further to p-_4
    planner = Planner(three_unit)
    plan = planner.plan([PointGoal(t1), PointGoal(t2)], 0, 0.0, BIG, order="decreasing", cycles=3)
    assert len(plan.legs) == 6
    assert plan.predicted_error_mm < 1e-6
    for first, second in zip(plan.legs[0::2], plan.legs[1::2]):
        assert first.goal.state == d.parse_state("11") and second.goal.state == d.parse_state("01")
        assert second.goal.pressure_kpa < first.goal.pressure_kpa
        assert [s.direction for s in second.path.sweeps] == ["-"]
    assert plan.legs[0].path.describe(d)[0].startswith("rise above p+_4")
    assert plan.legs[1].path.describe(d)[0].startswith("fall below p-_3")
    # the return of each cycle re-opens the 3 mm panel (rise above p+_3) before falling to T1
    assert plan.legs[2].path.describe(d)[0].startswith("rise above p+_3")


def test_ordered_targets_in_rising_order_cannot_be_met_along_decreasing_pressure(three_unit):
    d = three_unit.diagram
    t1 = tip(three_unit, d.parse_state("11"), -19.8)
    t2 = tip(three_unit, d.parse_state("01"), -26.5)
    planner = Planner(three_unit, PlannerSettings(max_error_mm=1.0))
    with pytest.raises(PlanError, match="cannot be met in order along decreasing pressure"):
        planner.plan([PointGoal(t2), PointGoal(t1)], 0, 0.0, BIG, order="decreasing")


def test_discrete_configurations_are_holdable_and_sit_a_margin_from_their_snap(two_unit):
    configurations = ConfigurationSet(two_unit, 2.0, (-60.0, 50.0))
    kinds = {c.kind for c in configurations.discrete}
    assert kinds == {"stable", "before", "after"}
    for c in configurations.discrete:
        assert configurations.holds(c.state, c.pressure_kpa)
    befores = sorted(c.pressure_kpa for c in configurations.discrete if c.kind == "before")
    assert befores == pytest.approx(sorted([17.5 - 1.6, 35.0 - 2.4, -14.0 + 1.2, 17.5 - 1.6,
                                            -28.5 + 2.0, -14.0 + 1.2]))


# ------------------------------------------------------------------ passing over closer configurations

def _only_note(plan):
    assert len(plan.notes) == 1, plan.notes
    return plan.notes[0]


def test_a_closer_configuration_passed_over_for_the_syringe_is_named(two_unit, planner):
    # the 60 mL bench syringe half full cannot reach s^{01}: its exact tip gets s^{00}
    plan = planner.plan([PointGoal(tip(two_unit, 0b10, 0.0))], 0, 0.0, Syringe(60.0, 30.0))
    assert plan.goal_state == 0 and plan.predicted_error_mm == pytest.approx(1.03, abs=0.01)
    note = _only_note(plan)
    assert "s^{01}" in note and "syringe holds 30.00 mL" in note
    assert plan.to_dict(two_unit)["notes"] == [note]
    # with water enough s^{01} is planned; only a quicker point within the tie may be preferred
    plenty = planner.plan([PointGoal(tip(two_unit, 0b10, 0.0))], 0, 0.0, BIG)
    assert plenty.goal_state == 0b10 and all("within the tie" in n for n in plenty.notes)


def test_a_closer_configuration_passed_over_for_the_margins_is_named(two_unit, planner):
    # the paper's "just before s^{00} snaps out" sits at p+_2 itself: the planner stops 2 sigma short
    plan = planner.plan([PointGoal(tip(two_unit, 0, 17.5))], 0, 0.0, BIG)
    assert plan.goal_state == 0 and plan.legs[0].goal.pressure_kpa == pytest.approx(17.5 - 1.6)
    note = _only_note(plan)
    assert "s^{00} at 17.50 kPa" in note and "2-sigma margin" in note and "15.90" in note


def test_a_closer_configuration_passed_over_for_the_limits_is_named(two_unit):
    limited = Planner(two_unit, PlannerSettings(pressure_limits_kpa=(-40.0, 30.0)))
    plan = limited.plan([PointGoal(tip(two_unit, 0b11, 0.0))], 0, 0.0, BIG)
    assert plan.goal_state != 0b11
    assert "s^{11}" in plan.notes[0] and "beyond the pressure limit 30 kPa" in plan.notes[0]


def test_an_ordered_tour_says_what_meeting_targets_along_one_fall_cost(two_unit, planner):
    # the second target lies at a higher pressure on the same branch: along one fall both
    # legs settle for a compromise, and say so
    targets = [tuple(np.asarray(tip(two_unit, 0, p)) + 0.3) for p in (-20.0, -10.0)]
    plan = planner.plan([PointGoal(t) for t in targets], 0, 0.0, BIG, order="decreasing")
    assert len(plan.notes) == 2
    for index, (leg, note) in enumerate(zip(plan.legs, plan.notes), 1):
        nearest = planner.configurations.ranked(leg.target_mm)[0][0]
        assert leg.error_mm > nearest + planner.settings.tie_mm
        assert note.startswith(f"leg {index}:") and "one fall of pressure" in note
        assert f"{nearest:.2f} mm" in note


def _unnested_actuator(library_data_module):
    data = library_data_module
    data["module_types"]["4"]["thresholds_kpa"]["minus"]["mean"] = -10.0
    return Actuator(parse_design("[4\\\\2;3//6;4\\\\2]"), parse_library(data))


def test_plans_from_a_state_that_cannot_occur_are_refused_with_the_reason(library_data):
    actuator = _unnested_actuator(library_data)
    planner = Planner(actuator)
    with pytest.raises(PlanError, match=r"start state refused: s\^\{01\}.*cannot occur"):
        planner.plan([StateGoal(0b11)], 0b10, 0.0, BIG)
    with pytest.raises(PlanError, match="cannot occur"):
        planner.plan([StateGoal(0b10)], 0, 0.0, BIG)  # nor planned to
    # and a target at that state's tip is met elsewhere, with the reason in the notes
    plan = planner.plan([PointGoal(tip(actuator, 0b10, 0.0))], 0, 0.0, BIG)
    assert plan.goal_state != 0b10 and any("cannot occur" in n for n in plan.notes)
