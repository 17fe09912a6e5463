import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.model.actuator import Actuator
from muaori_ros.model.design import parse_design
from muaori_ros.model.design_space import DesignSpace, all_designs, indices_of
from muaori_ros.model.kinematics import Geometry, module_transform, module_transforms, tip_metrics
from tests.strategies import designs

pressures = st.floats(min_value=-80.0, max_value=80.0, allow_nan=False)


def test_kresling_module_at_rest_has_its_tip_at_h(library):
    pose = Actuator(parse_design("[K//]"), library).pose(0, 0.0)
    np.testing.assert_allclose(pose.tip_mm, [0.0, 0.0, 24.0], atol=1e-12)
    assert pose.deployment == pytest.approx(1.0)


@pytest.mark.parametrize("face", range(1, 7))
def test_bent_module_tips_away_from_its_modified_panel(library, face):
    actuator = Actuator(parse_design(f"[3//{face}]"), library)
    pose = actuator.pose(1, library.module_type(3).p_minus.mean_kpa)   # key E: s1 at p-
    normal = np.array([math.cos(math.radians(60 * (face - 1))), math.sin(math.radians(60 * (face - 1))), 0])
    lateral = pose.tip_mm[:2]
    assert lateral @ normal[:2] < 0
    # the whole lean points away from the panel: no sideways component
    assert abs(lateral @ np.array([-normal[1], normal[0]])) < 1e-9
    # hinge model: 21.7 deg about the panel's edge leans a single module by about 29 deg
    assert pose.theta_act_deg == pytest.approx(29.0, abs=0.5)


@settings(max_examples=60, deadline=None)
@given(design=designs(15, 15), state=st.integers(0, 7), pressure=pressures)
def test_rotations_stay_orthonormal_over_15_modules(library, design, state, pressure):
    actuator = Actuator(design, library)
    state %= actuator.diagram.n_states
    rotation = actuator.pose(state, pressure).rotation
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(design=designs(1, 15), data=st.data())
def test_batched_and_scalar_paths_agree(library, design, data):
    actuator = Actuator(design, library)
    states = data.draw(st.lists(st.integers(0, actuator.diagram.n_states - 1), min_size=1, max_size=6))
    ps = data.draw(st.lists(pressures, min_size=len(states), max_size=len(states)))
    rotations, tips = actuator.poses(states, ps)
    for s, p, r, tip in zip(states, ps, rotations, tips):
        pose = actuator.pose(s, p)
        np.testing.assert_allclose(tip, pose.tip_mm, atol=1e-9, rtol=0)
        np.testing.assert_allclose(r, pose.rotation, atol=1e-12, rtol=0)


@settings(max_examples=40, deadline=None)
@given(design=designs(1, 12), data=st.data())
def test_the_tip_alone_is_the_poses_tip_bit_for_bit(library, design, data):
    # the estimator's state message draws the tip with tip_floats; the markers every cap
    actuator = Actuator(design, library)
    state = data.draw(st.integers(0, actuator.diagram.n_states - 1))
    p = data.draw(pressures)
    tip = actuator.tip_floats(state, p)
    assert np.array_equal(np.array(tip), actuator.pose(state, p).tip_mm)
    assert tip == actuator.cap_frames_floats(state, p)[-1][1]


@settings(max_examples=30, deadline=None)
@given(design=designs(1, 6))
def test_design_space_tables_match_the_scalar_path(library, design):
    space = DesignSpace(library)
    (rows, table, tips), = space.tips(indices_of(design)[None, :])
    actuator = Actuator(design, library)
    for point, tip in zip(table.configurations, tips[0]):
        np.testing.assert_allclose(tip, actuator.pose(point.state, point.pressure_kpa).tip_mm, atol=1e-9)


@given(theta=st.floats(min_value=-1e-3, max_value=1e-3, allow_nan=False), face=st.integers(1, 6))
def test_kinematics_is_continuous_through_zero_bend(theta, face):
    geometry = Geometry(24.0, 30.0, 15 * math.sqrt(3))
    r0, t0 = module_transform(geometry, 1.0, 0.0, 2.0, +1, face)
    r1, t1 = module_transform(geometry, 1.0, theta, 2.0, +1, face)
    # a rotation by theta about an axis at distance ~ a + h: displacement ~ (a + h) * theta
    bound = (geometry.apothem_mm + geometry.height_mm + 1.0) * math.radians(abs(theta)) * 1.01 + 1e-14
    assert np.linalg.norm(t1 - t0) <= bound
    assert np.abs(r1 - r0).max() <= math.radians(abs(theta)) * 1.01 + 1e-15
    rb, tb = module_transforms(geometry, 1.0, theta, 2.0, 1.0, math.radians(60 * (face - 1)), 1.0)
    np.testing.assert_allclose(tb, t1, atol=1e-12)
    np.testing.assert_allclose(rb, r1, atol=1e-15)


def _design_space_extremes(library, n):
    """(max vacuum theta_act, (min, max) theta_act and deployment of positive-pressure configs)."""
    lean, positive_theta, positive_deployment = 0.0, [], []
    for rows, table, tips in DesignSpace(library).tips(all_designs(n)):
        deployment, theta = tip_metrics(tips, library.height_mm)
        p = np.array([c.pressure_kpa for c in table.configurations])
        if (p < 0).any():
            lean = max(lean, theta[:, p < 0].max())
        if (p > 0).any():
            positive_theta.append(theta[:, p > 0].max())
            positive_deployment += [deployment[:, p > 0].min(), deployment[:, p > 0].max()]
    return lean, max(positive_theta), (min(positive_deployment), max(positive_deployment))


def test_design_space_reproduces_the_papers_leans(library):
    """Paper (main text, Fig. 2d and S10): under vacuum the best 2-module designs lean about
    40 deg and 3-module designs about 50 deg; positive pressure keeps 2-module configurations
    near theta_act ~ 5 deg and ||d||/h ~ 2."""
    lean2, positive_theta2, deployment2 = _design_space_extremes(library, 2)
    assert abs(lean2 - 40.0) <= 5.0
    assert positive_theta2 <= 7.0
    assert 1.9 <= deployment2[0] and deployment2[1] <= 2.3
    lean3, _, _ = _design_space_extremes(library, 3)
    assert abs(lean3 - 50.0) <= 5.0


def test_the_scalar_interpolation_is_numpys_to_the_bit():
    from muaori_ros.model.actuator import interp_scalar
    rng = np.random.default_rng(4)
    xp = np.sort(rng.uniform(-50, 50, 7))
    fp = rng.normal(size=7)
    xs = list(rng.uniform(-70, 70, 2000)) + list(xp) + [float("nan"), -np.inf, np.inf]
    for x in xs:
        expected = np.interp(x, xp, fp)
        got = interp_scalar(float(x), xp.tolist(), fp.tolist())
        assert got == expected or (np.isnan(got) and np.isnan(expected))


def test_the_cavity_volume_kept_for_a_pressure_is_the_one_worked_out(library):
    # planning asks the same (state, pressure) many times: the kept answer must be the sum
    actuator = Actuator(parse_design("[2//1;3//3;4//5;3\\\\2]"), library)
    pressures = np.linspace(-25.0, 40.0, 27)
    for state in actuator.diagram.states:
        batch = actuator.cavity_volume_ml(state, pressures)
        for p, expected in zip(pressures, batch):
            first = actuator.cavity_volume_ml(state, float(p))
            again = actuator.cavity_volume_ml(state, np.float64(p))   # a numpy scalar: the same key
            assert first == again == actuator._sum_cavity_volumes(state, float(p))
            assert first == pytest.approx(expected, rel=1e-12)
    assert len(actuator._cavity_volumes) == actuator.diagram.n_states * len(pressures)
