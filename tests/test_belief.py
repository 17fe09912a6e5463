import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.control.belief import Belief, GroupInfo
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design


def belief_for(design, library, **kwargs):
    return Belief.for_actuator(Actuator(parse_design(design), library), **kwargs)


def test_groups_come_from_the_library_with_their_unit_counts(library):
    belief = belief_for("[2//1;3//2;3//4;K//]", library)
    assert [(g.delta_mm, g.n_units) for g in belief.groups] == [(2, 1), (3, 2)]
    assert belief.groups[1].plus_mean_kpa == 26.1 and belief.groups[1].pop_volume_ml == 1.6


def test_snaps_at_each_groups_threshold_walk_the_state_diagram(library):
    belief = belief_for("[2//1;3//2;4//3]", library)
    for pressure, state in ((17.4, 0b001), (26.0, 0b011), (35.2, 0b111)):
        attribution = belief.observe_snap("+", pressure)
        assert attribution.fault is None and attribution.probability > 0.99
        assert belief.most_probable_state() == state
    for pressure, state, delta in ((-14.1, 0b110, 2), (-21.0, 0b100, 3), (-28.4, 0b000, 4)):
        assert belief.observe_snap("-", pressure).delta_mm == delta
        assert belief.most_probable_state() == state


def test_a_group_of_two_units_needs_two_events_to_be_out(library):
    belief = belief_for("[3//1;3//4]", library)
    belief.observe_snap("+", 25.8, popped_volume_ml=1.6)
    states, partial = belief.state_probabilities()
    assert belief.most_probable_counts() == (1,) and partial > 0.95
    belief.observe_snap("+", 26.5, popped_volume_ml=1.6)
    states, partial = belief.state_probabilities()
    assert states[1] > 0.99 and belief.most_probable_counts() == (2,)


def test_a_double_sized_step_counts_as_two_units(library):
    belief = belief_for("[3//1;3//4]", library)
    attribution = belief.observe_snap("+", 26.0, popped_volume_ml=3.2)
    assert attribution.units == 2 and belief.most_probable_counts() == (2,)


def test_ambiguous_evidence_keeps_probability_on_both_groups():
    groups = (GroupInfo(2, 1, 20.0, 1.0, -14.0, 0.6, 1.0), GroupInfo(3, 1, 21.0, 1.0, -21.0, 0.7, 1.0))
    belief = Belief(groups)
    attribution = belief.observe_snap("+", 20.5)
    assert attribution.fault is None
    assert 0.35 < attribution.group_probabilities[2] < 0.65
    states, _ = belief.state_probabilities()
    assert states[0b01] > 0.3 and states[0b10] > 0.3


def test_an_inflation_snap_with_every_group_out_is_a_fault_and_changes_nothing(library):
    belief = belief_for("[2//1;4//2]", library)
    belief.reset(0b11)
    before = belief.probability.copy()
    attribution = belief.observe_snap("+", 30.0)
    assert attribution.group is None and "already out" in attribution.fault
    assert np.array_equal(belief.probability, before) and belief.faults == [attribution.fault]


def test_a_snap_no_group_explains_is_flagged(library):
    belief = belief_for("[2//1;4//2]", library)
    attribution = belief.observe_snap("+", 5.0)
    assert attribution.fault is not None and "inconsistent" in attribution.fault


def test_a_sweep_past_every_threshold_without_snaps_means_they_were_out(library):
    belief = belief_for("[2//1;4//2]", library)
    belief.reset(None)
    belief.observe_sweep_extreme("+", 42.0)
    states, _ = belief.state_probabilities()
    assert states[0b11] > 0.99


def test_repeating_a_sweep_to_the_same_pressure_is_not_counted_twice(library):
    belief = belief_for("[2//1;4//2]", library)
    belief.reset(None)
    belief.observe_sweep_extreme("+", 17.5)   # at p+_2: half the chance a unit still in stays in
    once = belief.probability.copy()
    belief.observe_sweep_extreme("+", 17.5)
    assert np.allclose(belief.probability, once)


events = st.lists(st.tuples(st.sampled_from(["+", "-", "x+", "x-"]), st.floats(-60, 60),
                            st.one_of(st.just(math.nan), st.floats(0.1, 5))), max_size=25)


@settings(max_examples=150, deadline=None)
@given(events)
def test_belief_stays_a_probability_distribution(library, sequence):
    belief = belief_for("[2//1;3//2;2//3;4//4]", library)
    for kind, pressure, volume in sequence:
        if kind.startswith("x"):
            belief.observe_sweep_extreme(kind[1], pressure)
        else:
            belief.observe_snap(kind, pressure, volume)
        assert np.all(belief.probability >= 0) and belief.probability.sum() == pytest.approx(1.0)
        states, partial = belief.state_probabilities()
        assert states.sum() + partial == pytest.approx(1.0)


def test_a_pair_read_as_one_is_two_in_hindsight_when_no_second_snap_follows(library):
    # [4\\2;3//6;4\\2], both Delta 4 units out. One inward event of 1.4 pop volumes: by its
    # size one unit is likelier; the sweep then goes 4 kPa past the group's threshold with no
    # other snap of it, which only two units in that event explain.
    belief = belief_for("[4\\\\2;3//6;4\\\\2]", library)
    belief.observe_snap("+", 26.1, popped_volume_ml=1.6)
    belief.observe_snap("+", 34.0, popped_volume_ml=4.4)
    belief.observe_sweep_extreme("+", 38.0)
    belief.observe_snap("-", -21.2, popped_volume_ml=1.6)
    online = belief.observe_snap("-", -28.9, popped_volume_ml=1.4 * 2.2)
    assert online.delta_mm == 4 and online.units == 1
    belief.observe_sweep_extreme("-", -33.0)
    hindsight = belief.units_in_hindsight()
    assert [(belief.groups[g].delta_mm, u) for g, u, _ in hindsight] == [(3, 1), (4, 2), (3, 1), (4, 2)]
    assert hindsight[3][2] > 0.9


def test_hindsight_keeps_single_events_single(library):
    belief = belief_for("[4\\\\2;3//6;4\\\\2]", library)
    for direction, pressure, volume in (("+", 26.1, 1.6), ("+", 34.0, 2.2), ("+", 35.5, 2.2)):
        belief.observe_snap(direction, pressure, popped_volume_ml=volume)
    belief.observe_sweep_extreme("+", 39.0)
    assert [u for _, u, _ in belief.units_in_hindsight()] == [1, 1, 1]
