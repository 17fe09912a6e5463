import math

import pytest

from muaori_ros.errors import LibraryError
from muaori_ros.model.library import SOURCES, load_library, parse_library


def test_paper_values_are_kept_and_tagged(library):
    three = library.module_type(3)
    assert (three.p_plus.mean_kpa, three.p_plus.spread_kpa, three.p_plus.source) == (26.1, 0.9, "paper")
    assert (three.p_minus.mean_kpa, three.p_minus.spread_kpa, three.p_minus.source) == (-21.2, 0.7, "paper")
    assert library.theta_max_deg == 21.7
    assert (library.edge_mm, library.height_mm, library.alpha_deg) == (30.0, 24.0, 30.0)
    assert library.sources["theta_max_deg"] == "paper"
    assert library.sources["module_types.2.thresholds_kpa.plus"] == "estimate"


def test_every_number_has_a_known_source(library):
    assert library.sources and set(library.sources.values()) <= set(SOURCES)


def test_thresholds_grow_with_delta_and_are_nested(library):
    plus = [library.module_type(d).p_plus.mean_kpa for d in (2, 3, 4)]
    minus = [library.module_type(d).p_minus.mean_kpa for d in (2, 3, 4)]
    assert plus == sorted(plus) and minus == sorted(minus, reverse=True)


def test_vacuum_bend_reaches_theta_max_and_k_modules_never_bend(library):
    for delta in (2, 3, 4):
        assert library.module_type(delta).keys["E"].theta_deg == library.theta_max_deg
    assert all(k.theta_deg == 0 for k in library.module_type(None).keys.values())


def test_a_missing_key_is_named(library_data):
    del library_data["module_types"]["3"]["keys"]["E"]
    with pytest.raises(LibraryError, match=r"module_types\.3\.keys: missing key 'E'"):
        parse_library(library_data)


def test_a_typo_is_named_not_ignored(library_data):
    library_data["module_types"]["2"]["thresholds_kpa"]["plsu"] = library_data["module_types"]["2"]["thresholds_kpa"].pop("plus")
    with pytest.raises(LibraryError, match="plsu"):
        parse_library(library_data)


def test_nan_is_refused_with_its_place(library_data):
    library_data["module_types"]["4"]["keys"]["C"]["u_z_mm"]["value"] = math.nan
    with pytest.raises(LibraryError, match=r"module_types\.4\.keys\.C\.u_z_mm\.value: must be finite"):
        parse_library(library_data)


def test_unknown_source_is_refused(library_data):
    library_data["geometry"]["edge_mm"]["source"] = "guess"
    with pytest.raises(LibraryError, match=r"geometry\.edge_mm\.source"):
        parse_library(library_data)


def test_unknown_module_type_is_refused(library_data):
    library_data["module_types"]["5"] = library_data["module_types"]["4"]
    with pytest.raises(LibraryError, match="unknown key '5'"):
        parse_library(library_data)


def test_bend_beyond_theta_max_is_refused(library_data):
    library_data["module_types"]["3"]["keys"]["E"]["theta_deg"]["value"] = 30.0
    with pytest.raises(LibraryError, match="theta_max"):
        parse_library(library_data)


def test_inverted_thresholds_are_refused(library_data):
    library_data["module_types"]["3"]["thresholds_kpa"]["plus"]["mean"] = -5.0
    with pytest.raises(LibraryError, match="minus.mean < 0 < plus.mean"):
        parse_library(library_data)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(LibraryError, match="cannot read"):
        load_library(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("schema: [1\n")
    with pytest.raises(LibraryError, match="not valid YAML"):
        load_library(bad)
