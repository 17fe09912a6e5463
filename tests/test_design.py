import pytest
from hypothesis import given

from muaori_ros.errors import DesignError
from muaori_ros.model.design import ModuleSpec, load_design, parse_design
from muaori_ros.model.design_space import MODULE_CHOICES
from tests.conftest import ROOT
from tests.strategies import designs


def test_paper_two_unit_design_parses_bottom_first():
    design = parse_design("[2//3;4//6]")
    assert design.modules == (ModuleSpec(2, +1, 3), ModuleSpec(4, +1, 6))
    assert design.deltas_mm == (2, 4)


def test_backslash_chirality_and_kresling_module():
    design = parse_design("[K//;3\\\\1]")
    assert design.modules == (ModuleSpec(None, +1, None), ModuleSpec(3, -1, 1))
    assert str(design) == "[K//;3\\\\1]"


def test_a_kresling_module_may_leave_out_its_chirality_as_K_slash_slash():
    design = parse_design("[K;2//3;K]")
    assert design.modules[0] == design.modules[2] == ModuleSpec(None, +1, None)
    assert str(design) == "[K//;2//3;K//]"


def test_there_are_38_module_choices():
    assert len(MODULE_CHOICES) == 38 == len(set(MODULE_CHOICES))


@given(designs())
def test_print_then_parse_round_trips(design):
    assert parse_design(str(design)) == design


@pytest.mark.parametrize("text, fragment", [
    ("[2//3;5//2]", "module 2 '5//2': Delta must be K, 2, 3 or 4"),
    ("[2//0]", "module 1 '2//0': side must be 1..6"),
    ("[2//7]", "side must be 1..6"),
    ("[2//3;4/6]", "module 2 '4/6': chirality must be // or"),
    ("[4\\2]", "single backslash"),
    ("[K//3]", "a K module has no modified panel"),
    ("[3//]", "side must be 1..6"),
    ("2//3;4//6", "expected modules in brackets"),
    ("[]", "no modules"),
    ("[2//3;]", "module 2 ''"),
    ("[2//3 ;4//6]", "module 1 '2//3 '"),
    ("[x//3]", "Delta must be K, 2, 3 or 4"),
])
def test_malformed_designs_name_the_bad_module(text, fragment):
    with pytest.raises(DesignError) as info:
        parse_design(text)
    assert fragment in str(info.value)


def test_non_string_design_is_refused():
    with pytest.raises(DesignError):
        parse_design(None)


@pytest.mark.parametrize("name, text", [("paper_2unit", "[2//3;4//6]"),
                                        ("paper_2unit_s9", "[2//3;4\\\\3]"),
                                        ("paper_3unit", "[4\\\\2;3//6;4\\\\2]")])
def test_shipped_paper_designs_load_by_name(name, text):
    assert str(load_design(name, ROOT / "config" / "designs")) == text


def test_unknown_design_name_is_a_clear_error():
    with pytest.raises(DesignError, match="neither a design text"):
        load_design("no_such_design", ROOT / "config" / "designs")
