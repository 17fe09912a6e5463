import pytest
from hypothesis import given
from hypothesis import strategies as st

from muaori_ros.errors import StateError
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.library import Threshold
from muaori_ros.model.state_diagram import Group, StateDiagram


def test_paper_two_unit_actuator(library):
    diagram = Actuator(parse_design("[2//3;4//6]"), library).diagram
    assert [g.delta_mm for g in diagram.groups] == [2, 4]
    assert [diagram.label(s) for s in diagram.states] == ["s^{00}", "s^{10}", "s^{01}", "s^{11}"]
    assert len(diagram.transitions) == 6
    kinds = [c.kind for c in diagram.configurations()]
    assert kinds.count("stable") == 4 and kinds.count("before") + kinds.count("after") == 12


def test_three_groups_give_8_states_and_14_transitions(library):
    diagram = Actuator(parse_design("[2//1;3//2;4//3]"), library).diagram
    assert diagram.n_states == 8 and len(diagram.transitions) == 14


def test_kresling_only_design_has_one_state_and_no_transitions(library):
    diagram = Actuator(parse_design("[K//;K\\\\]"), library).diagram
    assert diagram.n_states == 1 and diagram.transitions == ()
    assert [c.kind for c in diagram.configurations()] == ["stable"]


def test_transitions_follow_the_thresholds(library):
    diagram = Actuator(parse_design("[2//3;4//6]"), library).diagram
    by_pair = {(diagram.label(t.source), diagram.label(t.target)): t for t in diagram.transitions}
    assert by_pair[("s^{00}", "s^{10}")].threshold_kpa == library.module_type(2).p_plus.mean_kpa
    assert by_pair[("s^{10}", "s^{11}")].threshold_kpa == library.module_type(4).p_plus.mean_kpa
    assert by_pair[("s^{11}", "s^{01}")].threshold_kpa == library.module_type(2).p_minus.mean_kpa
    assert by_pair[("s^{01}", "s^{00}")].direction == "-"


def test_state_labels_and_bits_parse(library):
    diagram = Actuator(parse_design("[2//3;4//6]"), library).diagram
    assert diagram.parse_state("s^{01}") == diagram.parse_state("01") == 0b10
    for bad in ("s^{0}", "012", "s^{2}", "s01"):
        with pytest.raises(StateError, match="expected 2 bits"):
            diagram.parse_state(bad)


def _group(delta, plus, minus):
    return Group(delta, Threshold(plus, 0.5, "estimate"), Threshold(minus, 0.5, "estimate"))


nested_thresholds = st.integers(1, 3).flatmap(lambda g: st.tuples(
    st.lists(st.floats(1.0, 80.0), min_size=g, max_size=g, unique=True),
    st.lists(st.floats(1.0, 80.0), min_size=g, max_size=g, unique=True)))


@given(nested_thresholds)
def test_every_state_is_reachable_when_thresholds_are_nested(thresholds):
    plus, minus = sorted(thresholds[0]), sorted(thresholds[1])
    diagram = StateDiagram(tuple(_group(d, p, -m) for d, p, m in zip((2, 3, 4), plus, minus)))
    g = len(diagram.groups)
    assert len(diagram.transitions) == 2 ** (g + 1) - 2
    for state in diagram.states:
        assert diagram.reachable_from(state) == set(diagram.states)


def test_unnested_thresholds_leave_states_unreachable():
    # the stiffer panel also snaps back first: once both are out, falling always clears 4 mm first
    diagram = StateDiagram((_group(2, 10.0, -30.0), _group(4, 20.0, -10.0)))
    assert diagram.parse_state("01") not in diagram.reachable_from(0)


def test_equal_thresholds_snap_together():
    diagram = StateDiagram((_group(2, 10.0, -10.0), _group(3, 10.0, -12.0)))
    rise = diagram.rise(0)
    assert rise.groups == (0, 1) and rise.target == 0b11
