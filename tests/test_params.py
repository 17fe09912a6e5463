"""Parameter files in ROS 2's YAML form."""
import pytest

from muaori_ros.errors import ParameterError
from muaori_ros.runtime.params import (checked_value, dump_parameters, load_parameter_file,
                                       node_parameters, parse_parameters)


def test_nested_parameters_flatten_to_dotted_names_and_node_entries_beat_the_wildcard(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    rate: 1.0\n    use_sim_time: true\n"
                    "pump:\n  ros__parameters:\n    rate: 2.0\n    limits:\n      max_kpa: 60.0\n")
    nodes = load_parameter_file(path)
    assert node_parameters(nodes, "pump") == {"rate": 2.0, "use_sim_time": True, "limits.max_kpa": 60.0}
    assert node_parameters(nodes, "sensor") == {"rate": 1.0, "use_sim_time": True}


def test_a_fully_qualified_node_name_matches_in_its_namespace():
    nodes = parse_parameters({"/lab/pump": {"ros__parameters": {"x": 1.0}}})
    assert node_parameters(nodes, "pump", "lab") == {"x": 1.0}
    assert node_parameters(nodes, "pump", "other") == {}


def test_dumped_parameters_load_back():
    nodes = {"pump": {"max_pressure_kpa": 60.0, "port": "/dev/ttyUSB0"}}
    assert parse_parameters(__import__("yaml").safe_load(dump_parameters(nodes))) == nodes


@pytest.mark.parametrize("document, match", [
    ([1, 2], "mapping of node names"),
    ({"pump": {"max": 1}}, "ros__parameters"),
    ({"pump": {"ros__parameters": {}, "extra": 1}}, "beside"),
    ({"pump": {"ros__parameters": [1]}}, "must be a mapping"),
])
def test_a_malformed_parameter_document_is_refused(document, match):
    with pytest.raises(ParameterError, match=match):
        parse_parameters(document)


def test_an_unreadable_or_invalid_file_is_refused(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_parameter_file(tmp_path / "missing.yaml")
    (tmp_path / "bad.yaml").write_text("pump: [unclosed\n")
    with pytest.raises(ParameterError, match="not valid YAML"):
        load_parameter_file(tmp_path / "bad.yaml")


@pytest.mark.parametrize("default, override, ok", [
    (1.0, 2.0, True), (1.0, 2, False), (1, 2, True), (1, 2.0, False), (True, 1, False),
    (1, True, False), ("a", "b", True), ("a", 1, False), ([1.0], [2.0, 3.0], True),
    ([1.0], [1], False), ([1.0], [], True), (1.0, float("nan"), False),
])
def test_overrides_follow_rclpys_parameter_types(default, override, ok):
    if ok:
        assert checked_value("n", "p", default, override) == override
    else:
        with pytest.raises(ParameterError):
            checked_value("n", "p", default, override)


from hypothesis import given, strategies as st  # noqa: E402

yaml_values = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=5),
                           lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
                           max_leaves=12)


@given(yaml_values)
def test_any_document_gives_parameters_or_a_parameter_error(document):
    try:
        nodes = parse_parameters(document)
    except ParameterError:
        return
    assert all(isinstance(v, dict) for v in nodes.values())
    for values in nodes.values():
        assert not any(isinstance(v, dict) for v in values.values())   # flattened


def test_a_nodes_command_line_addresses_its_own_names_and_shares_the_wildcards(tmp_path):
    from muaori_ros.runtime.params import (command_line_overrides, undeclared_overrides,
                                           unknown_parameter_message)
    shared = tmp_path / "stack.yaml"
    shared.write_text("/**:\n  ros__parameters:\n    flow_ml_min: 10.0\n"
                      "sim:\n  ros__parameters:\n    seeed: 3\n"
                      "planner:\n  ros__parameters:\n    desgin: x\n")
    argv = ["prog", "--ros-args", "-r", "__node:=sim", "--params-file", str(shared),
            "-p", "desgin:=paper_2unit", "--", "-p", "not_ros:=1"]
    addressed, wildcard = command_line_overrides(argv, "sim")
    assert addressed == {"desgin", "seeed"} and wildcard == {"flow_ml_min"}   # planner's: its own
    unknown = undeclared_overrides(addressed | {"use_sim_time"}, ["design", "seed"], wildcard)
    assert unknown == ["desgin", "seeed"]
    assert unknown_parameter_message("sim", unknown, ["design", "seed", "use_sim_time"]) == \
        "node sim: unknown parameters 'desgin' (did you mean 'design'?), 'seeed' (did you mean 'seed'?)"
    assert unknown_parameter_message("sim", ["zzz"], ["design", "seed"]) == \
        "node sim: unknown parameter 'zzz'; it declares: design, seed"
