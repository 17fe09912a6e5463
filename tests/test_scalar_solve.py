"""The Newton on floats (sim_driver/scalar_solve): the cavity equation, and the quasi-static
fixed point on the tube's drop, against the vectorised solve the dense output uses."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.errors import SimulationError
from sim_driver.scalar_solve import solve_increasing, solve_with_drop
from tests.sim_scenes import plant

C1, R = 0.004, 6.4   # node compliance and tube resistance, about the plant's


@settings(max_examples=80, deadline=None)
@given(st.floats(-70.0, 70.0), st.floats(-70.0, 70.0), st.sampled_from([0.0, 1e-6, C1]))
def test_the_cavity_equation_is_solved_from_any_guess(p, guess, node):
    cavity = plant("[2//3;4//6;3//1]").cavity
    target = node * p + cavity.scalar_point(p)[0]
    assert solve_increasing(cavity.scalar_point, node, target, guess) == pytest.approx(p, abs=1e-9)


@settings(max_examples=80, deadline=None)
@given(st.floats(-55.0, 55.0), st.floats(-55.0, 55.0), st.sampled_from([-30.0, -1.0, 0.0, 10.0, 30.0]),
       st.sampled_from([0.0, 4.0]))
def test_the_manifold_solve_meets_its_equation_and_the_vectorised_solve(pa, guess, flow_ml_min, leak_ml_min):
    p = plant("[2//3;4//6;3//1]", mode="quasi-static")
    engine, flow, leak = p.engine, flow_ml_min / 60.0, leak_ml_min / 60.0
    x = float(engine.g(pa, flow, leak))           # the elastic volume where pa is on the manifold
    got = solve_with_drop(p.cavity.scalar_point, engine.c1, engine.c1 * engine.r, flow, leak, x, guess)
    assert got == pytest.approx(pa, abs=1e-9)
    vectorised = engine.solve(np.array([x]), flow, leak, np.array([guess]))[0]
    assert got == pytest.approx(vectorised, abs=1e-11)


def test_a_cavity_that_answers_nan_is_an_error_not_a_hang():
    with pytest.raises(SimulationError, match="did not converge"):
        solve_increasing(lambda p: (math.nan, 1.0), C1, 1.0, 0.0)
    with pytest.raises(SimulationError, match="did not converge"):
        solve_with_drop(lambda p: (math.nan, 1.0), C1, C1 * R, 0.1, 0.0, 1.0, 0.0)


def test_the_kept_solve_answers_only_the_same_question():
    p = plant("[2//3;4//6]", mode="quasi-static")
    engine, x = p.engine, float(p.engine.g(12.0, 0.2, 0.0))
    first = engine._solve_scalar(x, 0.2, 0.0, 11.0)
    assert engine._solve_scalar(x, 0.2, 0.0, 11.0) == first
    for args in ((x, 0.2, 0.0, 10.0), (x, 0.3, 0.0, 11.0), (x, 0.2, 0.01, 11.0), (x + 1e-9, 0.2, 0.0, 11.0)):
        fresh = plant("[2//3;4//6]", mode="quasi-static").engine._solve_scalar(*args)
        assert engine._solve_scalar(*args) == fresh
    # a zero guess is never matched: -0.0 gets its own answer (the sign can matter)
    x0 = float(p.engine.g(0.0, 0.0, 0.0))
    engine._solve_scalar(x0, 0.0, 0.0, 0.0)
    negative = engine._solve_scalar(x0, 0.0, 0.0, -0.0)
    fresh = plant("[2//3;4//6]", mode="quasi-static").engine._solve_scalar(x0, 0.0, 0.0, -0.0)
    assert math.copysign(1.0, negative) == math.copysign(1.0, fresh) and negative == fresh
