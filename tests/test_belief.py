import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.estimation.belief import Belief, GroupInfo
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
                            st.one_of(st.just(math.nan), st.floats(0.1, 5)),
                            st.one_of(st.none(), st.lists(st.floats(0.0, 1.0), min_size=3,
                                                          max_size=3))), max_size=25)


@settings(max_examples=150, deadline=None)
@given(events)
def test_belief_stays_a_probability_distribution(library, sequence):
    belief = belief_for("[2//1;3//2;2//3;4//4]", library)
    snaps = 0
    for kind, pressure, volume, miss in sequence:
        if kind.startswith("x"):
            belief.observe_sweep_extreme(kind[1], pressure, miss)
        else:
            belief.observe_snap(kind, pressure, volume)
            snaps += 1
        assert np.all(belief.probability >= 0) and belief.probability.sum() == pytest.approx(1.0)
        states, partial = belief.state_probabilities()
        assert states.sum() + partial == pytest.approx(1.0)
    assert len(belief.units_in_hindsight()) == snaps


TWELVE = "[2//1;3//2;4//3;2//4;3//5;4//6;2//1;3//2;4//3;2//4;3//5;4//6]"


def test_units_far_past_their_threshold_snapped_unseen_where_a_snap_can_be_missed(library):
    # A 12-module stack, every unit out; a deflation far past every inward threshold shows
    # no snap. Where the detector can miss a unit's step (a fifth of the time), the units
    # went in unseen; where it cannot, they are still out and a sweep is no evidence.
    belief = belief_for(TWELVE, library)
    belief.reset(0b111)
    belief.observe_sweep_extreme("-", -45.0, [0.2, 0.2, 0.2])
    assert belief.most_probable_counts() == (0, 0, 0)
    assert belief.projected_state_probabilities()[0] > 0.99
    sure = belief_for(TWELVE, library)
    sure.reset(0b111)
    sure.observe_sweep_extreme("-", -45.0, [0.0, 0.0, 0.0])
    assert sure.most_probable_counts() == (4, 4, 4)


def test_a_sweep_short_of_a_threshold_moves_no_unit_unseen(library):
    belief = belief_for(TWELVE, library)
    belief.reset(0b111)
    belief.observe_sweep_extreme("-", -10.0, [0.5, 0.5, 0.5])   # the Delta 2 units go at -14
    assert belief.most_probable_counts() == (4, 4, 4)


def test_detected_snaps_and_an_unseen_one_share_the_group(library):
    # Three of the Delta 2 units seen going in, the sweep then far past their threshold: the
    # fourth went in unseen, and the three events stay one unit each in hindsight.
    belief = belief_for(TWELVE, library)
    belief.reset(0b001)
    for pressure in (-13.2, -13.9, -14.6):
        belief.observe_snap("-", pressure, popped_volume_ml=1.0)
    belief.observe_sweep_extreme("-", -19.0, [0.3, 0.0, 0.0])
    assert belief.most_probable_counts() == (0, 0, 0)
    assert [u for _, u, _ in belief.units_in_hindsight()] == [1, 1, 1]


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


@pytest.mark.parametrize("miss, out_at_least, out_at_most", [(0.3, 0.99, 0.9999), (2e-3, 0.5, 0.9)])
def test_a_sweep_past_a_threshold_without_its_snap_is_never_certain_either_way(library, miss,
                                                                               out_at_least, out_at_most):
    # paper_2unit: Delta 2 out, Delta 4 in; the sweep goes 13 kPa past Delta 2's p- and no
    # inward snap is seen. A likely miss (a 0.5 kPa step in heavy noise) leaves the unit out,
    # unseen, but not at 1.000; a miss at the detector's floor leaves the belief split between
    # the miss and a defect (prior 1e-3): neither state is reported as sure.
    belief = Belief.for_actuator(Actuator(parse_design("[2//3;4//6]"), library))
    belief.reset(0b01)
    belief.observe_sweep_extreme("-", -27.0, [miss, miss])
    states, _ = belief.state_probabilities()
    assert out_at_least <= states[0b00] <= out_at_most
    assert states[0b01] >= 1e-4
