import math

import pytest

from muaori_ros.errors import PathError
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.library import Threshold
from muaori_ros.model.pressure_path import plan_pressure_path
from muaori_ros.model.state_diagram import Group, StateDiagram


@pytest.fixture
def two_unit(library):
    return Actuator(parse_design("[2//3;4//6]"), library)


def test_paper_path_to_s01_rises_above_p4_then_falls_below_p2(two_unit, library):
    diagram = two_unit.diagram
    path = plan_pressure_path(diagram, 0, 0.0, diagram.parse_state("01"), 0.0, k_sigma=2.0)
    first, second, last = path.sweeps
    p4, p2 = library.module_type(4), library.module_type(2)
    assert first.setpoint_kpa == pytest.approx(p4.p_plus.mean_kpa + 2 * p4.p_plus.spread_kpa)
    assert [diagram.label(first.state_after), diagram.label(second.state_after)] == ["s^{11}", "s^{01}"]
    assert second.setpoint_kpa == pytest.approx(p2.p_minus.mean_kpa - 2 * p2.p_minus.spread_kpa)
    assert second.setpoint_kpa > p4.p_minus.mean_kpa + 2 * p4.p_minus.spread_kpa
    assert last.setpoint_kpa == 0.0 and not last.crossed
    assert path.describe(diagram)[:2] == ["rise above p+_4 to 37.40 kPa -> s^{11}",
                                          "fall below p-_2 to -15.20 kPa -> s^{01}"]


def test_paper_three_unit_t1_then_t2(library):
    """[4\\2;3//6;4\\2]: T1 is 'rise above p+_4, fall to p-_3'; T2 'fall further to p-_4'."""
    actuator = Actuator(parse_design("[4\\\\2;3//6;4\\\\2]"), library)
    d = actuator.diagram
    p3, p4 = library.module_type(3).p_minus, library.module_type(4).p_minus
    t1 = plan_pressure_path(d, 0, 0.0, d.parse_state("11"), p3.mean_kpa + 2 * p3.spread_kpa)
    assert [s.direction for s in t1.sweeps] == ["+", "-"]
    assert t1.sweeps[0].state_after == d.parse_state("11")
    t2 = plan_pressure_path(d, d.parse_state("11"), t1.goal_kpa, d.parse_state("01"),
                            p4.mean_kpa + 2 * p4.spread_kpa)
    assert len(t2.sweeps) == 1 and t2.sweeps[0].crossed == ((0, p3.mean_kpa),)


def test_cost_kinds_agree_on_route_and_scale(two_unit):
    d = two_unit.diagram
    goal = d.parse_state("01")
    by_pressure = plan_pressure_path(d, 0, 0.0, goal)
    by_volume = plan_pressure_path(d, 0, 0.0, goal, cost="volume", volume_ml=two_unit.cavity_volume_ml)
    by_time = plan_pressure_path(d, 0, 0.0, goal, cost="time", volume_ml=two_unit.cavity_volume_ml,
                                 flow_ml_min=10.0)
    assert [s.setpoint_kpa for s in by_volume.sweeps] == [s.setpoint_kpa for s in by_pressure.sweeps]
    assert by_time.cost == pytest.approx(by_volume.cost / 10.0 * 60.0)
    # pumped volume of the first sweep is the cavity volume change, pop included
    first = by_volume.sweeps[0]
    assert first.cost == pytest.approx(two_unit.cavity_volume_ml(first.state_after, first.setpoint_kpa)
                                       - two_unit.cavity_volume_ml(0, 0.0))


def test_overlapping_margins_make_a_goal_unreachable_with_a_reason():
    groups = (Group(2, Threshold(10.0, 0.5, "estimate"), Threshold(-10.0, 1.0, "estimate")),
              Group(4, Threshold(20.0, 0.5, "estimate"), Threshold(-11.0, 1.0, "estimate")))
    diagram = StateDiagram(groups)
    with pytest.raises(PathError, match="overlap at a margin of 2 sigma"):
        plan_pressure_path(diagram, 0, 0.0, diagram.parse_state("01"))
    # with a smaller margin it is reachable again
    path = plan_pressure_path(diagram, 0, 0.0, diagram.parse_state("01"), k_sigma=0.4)
    assert path.sweeps[-1].state_after == diagram.parse_state("01")


def test_goal_inside_a_margin_or_bad_inputs_are_refused(two_unit, library):
    d = two_unit.diagram
    with pytest.raises(PathError, match="cannot hold"):
        plan_pressure_path(d, 0, 0.0, 0, library.module_type(2).p_plus.mean_kpa - 0.1)
    with pytest.raises(PathError, match="outside the range"):
        plan_pressure_path(d, 0, 30.0, 0)
    with pytest.raises(PathError, match="finite"):
        plan_pressure_path(d, 0, math.nan, 0)
    with pytest.raises(PathError, match="positive flow"):
        plan_pressure_path(d, 0, 0.0, 1, cost="time", volume_ml=two_unit.cavity_volume_ml)


def test_pressure_limits_bound_the_setpoints(two_unit):
    d = two_unit.diagram
    with pytest.raises(PathError, match="unreachable"):
        plan_pressure_path(d, 0, 0.0, d.parse_state("11"), limits_kpa=(-50.0, 30.0))


def test_already_there_is_an_empty_path(two_unit):
    path = plan_pressure_path(two_unit.diagram, 0, 0.0, 0, 0.0)
    assert path.sweeps == () and path.cost == 0.0
