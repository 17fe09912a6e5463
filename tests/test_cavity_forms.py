import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.errors import LibraryError
from muaori_ros.model.hydraulics import CavityCurve
from muaori_ros.model.library import parse_library
from sim_driver.cavity import CavityStack, piecewise_linear_library

TANH = CavityCurve(40.0, 0.5, 60.0, 40.0, 1.6)
KNOTS = (-40.0, -20.0, -5.0, 0.0, 5.0, 20.0, 40.0)
LINEAR = CavityCurve(40.0, 0.5, 60.0, 40.0, 1.6, "piecewise_linear", KNOTS)


def test_piecewise_linear_form_interpolates_the_tanh_estimate_at_its_knots():
    for popped in (False, True):
        assert LINEAR.volume_ml(np.array(KNOTS), popped) == pytest.approx(
            TANH.volume_ml(np.array(KNOTS), popped), abs=1e-12)
    p = np.linspace(-80, 80, 2001)
    v = LINEAR.volume_ml(p, False)
    assert np.all(np.diff(v) > 0)                        # strictly increasing, also outside
    assert np.max(np.abs(v - TANH.volume_ml(p, False))[np.abs(p) <= 40]) < 0.5
    assert LINEAR.compliance(10.0) == pytest.approx(
        (TANH.volume_ml(20.0, False) - TANH.volume_ml(5.0, False)) / 15.0)


def test_library_selects_the_form_per_module_type(library_data):
    cavity = library_data["module_types"]["3"]["cavity"]
    cavity["form"] = {"value": "piecewise_linear", "knots_kpa": list(KNOTS), "source": "estimate"}
    library = parse_library(library_data)
    assert library.module_type(3).cavity.form == "piecewise_linear"
    assert library.module_type(3).cavity.knots_kpa == KNOTS
    assert library.module_type(2).cavity.form == "tanh"
    assert library.sources["module_types.3.cavity.form"] == "estimate"


@pytest.mark.parametrize("form, message", [
    ({"value": "cubic", "source": "estimate"}, "must be one of tanh, piecewise_linear"),
    ({"value": "piecewise_linear", "source": "estimate"}, "expected >= 2 finite"),
    ({"value": "piecewise_linear", "knots_kpa": [0, 0], "source": "estimate"}, "strictly increasing"),
    ({"value": "piecewise_linear", "knots_kpa": [0, "x"], "source": "estimate"}, "expected >= 2"),
    ({"value": "tanh", "knots_kpa": [0, 1], "source": "estimate"}, "only a piecewise_linear"),
    ({"value": "tanh", "source": "guess"}, "source"),
])
def test_bad_cavity_forms_are_refused_naming_the_key(library_data, form, message):
    library_data["module_types"]["3"]["cavity"]["form"] = form
    with pytest.raises(LibraryError, match="module_types.3.cavity.form") as error:
        parse_library(library_data)
    assert message in str(error.value)


def test_stack_volume_is_the_sum_of_its_modules(library):
    curves = [library.module_type(d).cavity for d in (2, 3, 3, 4, None)]
    stack = CavityStack(curves)
    branches = np.array([1, 0, 1, 1, 0])
    for p in (-30.0, 0.0, 12.5, 45.0):
        assert stack.volume_ml(p, branches) == pytest.approx(
            sum(c.volume_ml(p, bool(b)) for c, b in zip(curves, branches)), abs=1e-12)
        assert stack.compliance(p) == pytest.approx(sum(c.compliance(p) for c in curves))


@settings(max_examples=60, deadline=None)
@given(st.floats(-60.0, 60.0), st.sampled_from([0.0, 1e-6, 0.004]), st.booleans())
def test_pressure_for_inverts_the_volume(p, node, linear):
    stack = CavityStack([LINEAR if linear else TANH] * 3)
    target = node * p + float(stack.elastic_ml(p))
    assert float(stack.pressure_for(target, node, 0.0)) == pytest.approx(p, abs=1e-8)


def test_piecewise_linear_library_keeps_everything_but_the_form(library):
    linear = piecewise_linear_library(library)
    for key, module_type in library.types.items():
        assert linear.types[key].p_plus == module_type.p_plus
        assert linear.types[key].cavity.form == "piecewise_linear"
        assert linear.types[key].cavity.rest_volume_ml == module_type.cavity.rest_volume_ml


MIXED = [TANH, CavityCurve(30.0, 0.3, 50.0, 30.0, 1.0), TANH, LINEAR]   # two tanh kinds and a line


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(-400.0, 400.0), st.sampled_from([0.0, -0.0, 1e-300, -1e-300])),
       st.sampled_from([[TANH], [TANH] * 3, MIXED]))
def test_the_scalar_point_is_the_vectorised_curve_to_a_few_ulp(p, curves):
    """One float takes the scalar path (the plant's); arrays the library's numpy expressions."""
    stack = CavityStack(curves)
    elastic, compliance = stack.scalar_point(p)
    assert isinstance(elastic, float) and isinstance(compliance, float)
    assert elastic == pytest.approx(float(stack.elastic_ml(np.array([p]))[0]), rel=1e-13, abs=1e-300)
    assert compliance == pytest.approx(float(stack.compliance(np.array([p]))[0]), rel=1e-13)
    assert (stack.elastic_ml(p), stack.compliance(p)) == (elastic, compliance)


def test_the_scalar_point_keeps_answers_without_mixing_them_up():
    stack, fresh = CavityStack(MIXED), lambda p: CavityStack(MIXED).scalar_point(p)
    for p in (3.0, 7.5, 3.0, -2.0, 7.5, 7.5, -2.0, 3.0, 0.0, -0.0, 0.0, 55.0):
        assert stack.scalar_point(p) == fresh(p)


def test_the_scalar_point_of_nan_is_nan_as_numpys():
    elastic, compliance = CavityStack([TANH]).scalar_point(float("nan"))
    assert np.isnan(elastic) and np.isnan(compliance)
    assert np.isnan(CavityStack([TANH]).elastic_ml(np.array([np.nan]))[0])
