"""Objectives, configuration sets and the cached-table evaluation of the inverse design."""
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.design.configurations import ContinuousConfigurations, descent_reach
from muaori_ros.design.evaluation import Evaluator
from muaori_ros.design.objectives import make_objective, parse_target, validate_targets
from muaori_ros.design.search import make_evaluator
from muaori_ros.errors import SearchError
from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.design_space import DesignSpace, all_designs, indices_of, signature_of

TARGETS = [[30.0, 10.0, 60.0], [-20.0, 25.0, 55.0], [10.0, -40.0, 80.0]]
OBJECTIVE_CASES = [("psi", TARGETS), ("ordered", TARGETS), ("theta", None), ("deployment", None)]


def evaluator_for(library, name, targets, configurations="discrete"):
    return make_evaluator(library, name, targets, configurations, samples_per_state=4)


@pytest.mark.parametrize("name, targets", OBJECTIVE_CASES)
@settings(max_examples=12, deadline=None)
@given(prefix=st.lists(st.integers(0, 37), min_size=0, max_size=6), length=st.integers(1, 2))
def test_cached_extensions_equal_designs_composed_from_scratch(library, name, targets, prefix, length):
    evaluator = evaluator_for(library, name, targets)
    fast = evaluator.extensions(prefix, length)
    designs = np.hstack([np.tile(prefix, (38 ** length, 1)).astype(int), all_designs(length)])
    np.testing.assert_allclose(fast, evaluator.evaluate(designs), rtol=0, atol=1e-10)


@pytest.mark.parametrize("name, targets", OBJECTIVE_CASES)
def test_three_module_extensions_of_a_long_prefix_equal_the_scalar_path(library, name, targets):
    evaluator = evaluator_for(library, name, targets)
    prefix = indices_of(parse_design("[2//3;4\\\\6;K//;3//1;3\\\\5;4//2]"))
    scores = evaluator.extensions(prefix, 3)
    rng = np.random.default_rng(7)
    for cell in rng.choice(38 ** 3, size=6, replace=False):
        design = np.concatenate([prefix, all_designs(3)[cell]])
        assert scores[cell] == pytest.approx(evaluator.fresh_score(design), abs=1e-9)


def test_psi_is_the_mean_distance_to_the_nearest_configuration_over_h(library):
    design = parse_design("[2//3;4//6]")
    actuator = Actuator(design, library)
    points = actuator.diagram.configurations()
    tips = np.array([actuator.pose(p.state, p.pressure_kpa).tip_mm for p in points])
    expected = np.mean([np.linalg.norm(tips - t, axis=1).min() for t in TARGETS]) / 24.0
    evaluator = evaluator_for(library, "psi", TARGETS)
    assert evaluator.fresh_score(indices_of(design)) == pytest.approx(expected, rel=1e-12)
    assert evaluator.evaluate(indices_of(design)[None])[0] == pytest.approx(expected, rel=1e-12)


def test_a_target_on_a_configuration_tip_scores_zero(library):
    design = parse_design("[4\\\\2;3//6;4\\\\2]")
    actuator = Actuator(design, library)
    point = actuator.diagram.configurations()[5]
    tip = actuator.pose(point.state, point.pressure_kpa).tip_mm
    evaluator = evaluator_for(library, "psi", [tip])
    assert evaluator.fresh_score(indices_of(design)) == pytest.approx(0.0, abs=1e-12)


def test_lean_and_deployment_objectives_negate_the_best_configuration(library):
    design = indices_of(parse_design("[3//1]"))
    lean = evaluator_for(library, "theta", None).fresh_score(design)
    deployment = evaluator_for(library, "deployment", None).fresh_score(design)
    assert lean == pytest.approx(-29.0, abs=0.5)          # key E of one module (hinge model)
    assert -1.2 < deployment < -1.0                        # most extended: h + u_z of key C


def test_paper_descent_order_for_the_two_unit_design(library):
    diagram = Actuator(parse_design("[2//3;4//6]"), library).diagram
    points = diagram.configurations()
    index = {(p.state, p.kind, p.pressure_kpa): i for i, p in enumerate(points)}
    reach = descent_reach(diagram, points)
    rest_11 = index[(3, "stable", 0.0)]
    assert reach[rest_11, index[(3, "before", -14.0)]]          # s^{11} falls to p-_2 ...
    assert reach[rest_11, index[(2, "after", -14.0)]]           # ... snaps to s^{01} ...
    assert reach[rest_11, index[(0, "after", -28.5)]]           # ... then to s^{00} at p-_4
    assert not reach[rest_11, index[(2, "stable", 0.0)]]        # s^{01} at rest is higher
    assert not reach[index[(2, "after", -14.0)], rest_11]       # a fall never goes back
    assert reach.diagonal().all()


@settings(max_examples=15, deadline=None)
@given(design=st.lists(st.integers(0, 37), min_size=1, max_size=5),
       raw=st.lists(st.tuples(*[st.floats(-80, 80)] * 3), min_size=1, max_size=3))
def test_ordered_psi_is_the_best_chain_along_falling_pressure(library, design, raw):
    targets = np.array(raw)
    ordered = evaluator_for(library, "ordered", targets)
    unordered = evaluator_for(library, "psi", targets)
    actuator = ordered.actuator(design)
    points = actuator.diagram.configurations()
    reach = descent_reach(actuator.diagram, points)
    tips = np.array([actuator.pose(p.state, p.pressure_kpa).tip_mm for p in points])
    distances = np.linalg.norm(tips[:, None] - targets[None], axis=-1)   # (m, M)
    brute = min(sum(distances[c, k] for k, c in enumerate(chain))
                for chain in itertools.product(range(len(points)), repeat=len(targets))
                if all(reach[a, b] for a, b in zip(chain, chain[1:])))
    score = ordered.fresh_score(design)
    assert score == pytest.approx(brute / (len(targets) * 24.0), abs=1e-12)
    assert score >= unordered.fresh_score(design) - 1e-12
    signature = int(signature_of(np.array([design]))[0])
    chain = ordered.objective.best_configurations(tips.T, ordered.context(signature))
    assert sum(distances[c, k] for k, c in enumerate(chain)) == pytest.approx(brute, abs=1e-9)


def test_continuous_configurations_contain_the_discrete_ones_and_never_score_worse(library):
    continuous = ContinuousConfigurations(library, samples_per_state=5)
    diagram = Actuator(parse_design("[2//3;4//6]"), library).diagram
    discrete = diagram.configurations()
    points = continuous(diagram)
    assert points[:len(discrete)] == discrete and len(points) > len(discrete)
    for state in diagram.states:
        low, high = diagram.stable_interval(state)
        assert all(max(low, -28.5) - 1e-9 <= p.pressure_kpa <= min(high, 35.0) + 1e-9
                   for p in points if p.state == state)
    coarse = evaluator_for(library, "psi", TARGETS)
    fine = evaluator_for(library, "psi", TARGETS, "continuous")
    for design in np.random.default_rng(3).integers(0, 38, size=(20, 4)):
        assert fine.fresh_score(design) <= coarse.fresh_score(design) + 1e-12
    scores = fine.evaluate(np.random.default_rng(3).integers(0, 38, size=(20, 4)))
    assert np.all(np.isfinite(scores))


@pytest.mark.parametrize("targets, message", [
    ([], "at least one target"),
    ([[float("nan"), 0, 0]], "must be finite"),
    ([[0, float("inf"), 0]], "must be finite"),
    ([[1, 2]], "X, Y, Z"),
    ([[1e12, 0, 0]], "targets are in mm"),
    (np.ones((101, 3)), "at most 100 targets"),
])
def test_bad_targets_are_rejected_with_a_message(targets, message):
    with pytest.raises(SearchError, match=message):
        validate_targets(targets)


@pytest.mark.parametrize("text, message", [("1,2", "three numbers"), ("a,b,c", "numbers"),
                                           ("1,2,3,4", "three numbers")])
def test_target_text_is_parsed_or_rejected(text, message):
    with pytest.raises(SearchError, match=message):
        parse_target(text)
    assert parse_target("-1.5,2,3e1").tolist() == [-1.5, 2.0, 30.0]


def test_objectives_check_whether_they_take_targets(library):
    with pytest.raises(SearchError, match="needs at least one target"):
        make_objective("psi", 24.0, None)
    with pytest.raises(SearchError, match="takes no targets"):
        make_objective("theta", 24.0, TARGETS)
    with pytest.raises(SearchError, match="objective must be one of"):
        make_objective("speed", 24.0, None)


def test_evaluations_are_counted_per_design_scored(library):
    evaluator = Evaluator(DesignSpace(library), make_objective("psi", 24.0, TARGETS))
    evaluator.extensions([], 2)
    evaluator.evaluate(np.zeros((7, 5), dtype=int))
    evaluator.fresh_score([0, 1])
    assert evaluator.evaluations == 38 ** 2 + 7
