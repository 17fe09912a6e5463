import pytest
from hypothesis import given, settings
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


# ------------------------------------------------------------------ an independent hysteron model

def hysteron_exploration(plus, minus):
    """Every state and snap a set of independent hysterons (group i out once the pressure
    reaches plus[i], in once it reaches minus[i]) shows from rest, over all sequences of
    monotone sweeps to pressures between and beyond the thresholds. Written without the state
    diagram's rules: each sweep moves every hysteron its thresholds say, one level at a time."""
    levels = sorted(set(plus) | set(minus) | {0.0})
    probes = [levels[0] - 1.0] + [(a + b) / 2 for a, b in zip(levels, levels[1:])] + [levels[-1] + 1.0]
    start = (frozenset(), 0.0)
    seen, frontier = {start}, [start]
    states, snaps = {frozenset()}, set()
    while frontier:
        up, pressure = frontier.pop()
        for goal in probes:
            current = set(up)
            if goal > pressure:
                crossed = sorted({plus[i] for i in range(len(plus))
                                  if i not in current and pressure < plus[i] <= goal})
                for level in crossed:
                    before = frozenset(current)
                    current |= {i for i in range(len(plus)) if plus[i] == level}
                    snaps.add((before, frozenset(current), level, "+"))
            elif goal < pressure:
                crossed = sorted({minus[i] for i in current if goal <= minus[i] < pressure}, reverse=True)
                for level in crossed:
                    before = frozenset(current)
                    current -= {i for i in range(len(minus)) if minus[i] == level}
                    snaps.add((before, frozenset(current), level, "-"))
            node = (frozenset(current), goal)
            states.add(node[0])
            if node not in seen:
                seen.add(node)
                frontier.append(node)
    return states, snaps


def _bits(groups) -> int:
    return sum(1 << i for i in groups)


any_thresholds = st.integers(1, 4).flatmap(lambda g: st.tuples(
    st.lists(st.sampled_from([x / 2 for x in range(10, 100)]), min_size=g, max_size=g),
    st.lists(st.sampled_from([-x / 2 for x in range(10, 100)]), min_size=g, max_size=g)))


@settings(max_examples=300, deadline=None)
@given(any_thresholds)
def test_diagram_lists_exactly_what_independent_hysterons_show_for_any_thresholds(thresholds):
    plus, minus = thresholds
    diagram = StateDiagram(tuple(_group(d, p, m) for d, p, m in zip((1, 2, 3, 4), plus, minus)))
    states, snaps = hysteron_exploration(plus, minus)
    assert set(diagram.reachable_states) == {_bits(s) for s in states}
    assert {(t.source, t.target, t.threshold_kpa, t.direction) for t in diagram.transitions} == \
        {(_bits(a), _bits(b), level, d) for a, b, level, d in snaps}
    reasons = []
    for state in diagram.states:
        reason = diagram.unreachable_reason(state)
        assert (reason is None) == (state in diagram.reachable_states)
        if reason is not None:
            assert reason.startswith(diagram.label(state)) and "cannot occur" in reason
            # it names every group's panel in the state: no two states read alike
            panels = ", ".join(f"Delta {g.delta_mm} mm {'out' if state >> i & 1 else 'in'}"
                               for i, g in enumerate(diagram.groups))
            assert f"({panels}) cannot occur: " in reason
            reasons.append(reason.split(" cannot occur: ")[0])
    assert len(set(reasons)) == len(reasons)
    labels = [p.state for p in diagram.configurations()]
    assert set(labels) <= set(diagram.reachable_states)


def test_paper_nested_cases_keep_all_states_and_transitions(library):
    two = Actuator(parse_design("[2//3;4//6]"), library).diagram
    assert len(two.reachable_states) == 4 and len(two.transitions) == 6
    twelve = Actuator(parse_design("[3//6;4\\\\2;K//;2//1;3\\\\4;4//3;2\\\\5;K\\\\;3//2;4\\\\6;2//4;3\\\\1]"),
                      library).diagram
    assert len(twelve.reachable_states) == 8 and len(twelve.transitions) == 14
    assert all(twelve.unreachable_reason(s) is None for s in twelve.states)


def test_unnested_library_leaves_a_state_with_its_reason():
    # paper_3unit's groups with Delta 4's p- at -10 kPa (a lab's own modules)
    diagram = StateDiagram((_group(3, 26.1, -21.2), _group(4, 35.0, -10.0)))
    assert [diagram.label(s) for s in diagram.reachable_states] == ["s^{00}", "s^{10}", "s^{11}"]
    assert len(diagram.transitions) == 4
    reason = diagram.unreachable_reason(diagram.parse_state("01"))
    assert "(Delta 3 mm in, Delta 4 mm out)" in reason and "-10 kPa" in reason and "35 kPa" in reason
    assert "Delta 4 mm cannot be out while Delta 3 mm is in" in reason


def test_each_unreachable_state_is_told_apart_by_its_explanation():
    # [2//1;3//2;4//3] with Delta 4's p- at -10 kPa: s^{001} and s^{011} were both explained
    # as "(Delta 4 mm out, Delta 2 mm in)"
    diagram = StateDiagram((_group(2, 17.5, -14.0), _group(3, 26.1, -21.2), _group(4, 35.0, -10.0)))
    reasons = {diagram.label(s): diagram.unreachable_reason(s) for s in diagram.states
               if not diagram.is_reachable(s)}
    assert list(reasons) == ["s^{001}", "s^{101}", "s^{011}"]
    assert reasons["s^{001}"].startswith(
        "s^{001} (Delta 2 mm in, Delta 3 mm in, Delta 4 mm out) cannot occur: Delta 4 mm cannot "
        "be out while Delta 2 mm and Delta 3 mm are in: it snaps out at 35 kPa, not below their "
        "p+ of 17.5 and 26.1 kPa, and back in at -10 kPa, not below their p- of -14 and -21.2 kPa")
    assert reasons["s^{011}"].startswith(
        "s^{011} (Delta 2 mm in, Delta 3 mm out, Delta 4 mm out) cannot occur: Delta 4 mm cannot "
        "be out while Delta 2 mm is in")
    assert "Delta 4 mm cannot be out while Delta 3 mm is in" in reasons["s^{101}"]
    assert len(set(reasons.values())) == 3
    # Delta 3's p+ above Delta 4's: now Delta 3 cannot be out alone
    flipped = StateDiagram((_group(3, 40.0, -21.2), _group(4, 35.0, -28.5)))
    assert [flipped.label(s) for s in flipped.reachable_states] == ["s^{00}", "s^{01}", "s^{11}"]
