"""Node parameters in ROS 2's YAML form (`node_name: ros__parameters: {...}`), for both runtimes.

A key may be the node's name, its fully qualified name (`/ns/name`) or the wildcard `/**`;
wildcard values come first and a node's own entry overrides them. Nested mappings flatten to
dotted names as ROS does. Types are checked the way rclpy checks them: a parameter declared
as a float does not take an integer (write `60.0`), a bool is not an integer.
"""
from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from ..errors import ParameterError
from ..yaml_file import read_yaml

ROS_PARAMETERS = "ros__parameters"
WILDCARD = "/**"
RCLPY_OWN = frozenset({"use_sim_time", "start_type_description_service"})  # every rclpy node's


def _flatten(prefix: str, values: Mapping[str, Any], out: dict[str, Any]) -> None:
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            _flatten(f"{name}.", value, out)
        else:
            out[name] = value


def parse_parameters(document: Any, source: str = "parameters") -> dict[str, dict[str, Any]]:
    """{node key: {parameter: value}} from a loaded YAML document in ROS form."""
    if document is None:
        return {}
    if not isinstance(document, Mapping):
        raise ParameterError(f"{source}: expected a mapping of node names, got {type(document).__name__}")
    nodes: dict[str, dict[str, Any]] = {}
    for node, body in document.items():
        if not isinstance(body, Mapping) or ROS_PARAMETERS not in body:
            raise ParameterError(f"{source}: node {node!r} needs a '{ROS_PARAMETERS}:' mapping")
        extra = set(body) - {ROS_PARAMETERS}
        if extra:
            raise ParameterError(f"{source}: node {node!r} has keys beside '{ROS_PARAMETERS}': "
                                 + ", ".join(sorted(map(str, extra))))
        values = body[ROS_PARAMETERS] or {}
        if not isinstance(values, Mapping):
            raise ParameterError(f"{source}: {node}.{ROS_PARAMETERS} must be a mapping")
        flat: dict[str, Any] = {}
        _flatten("", values, flat)
        nodes.setdefault(str(node), {}).update(flat)
    return nodes


def load_parameter_file(path: str | Path) -> dict[str, dict[str, Any]]:
    path = Path(path)
    return parse_parameters(read_yaml(path, ParameterError, "parameter file"), str(path))


def dump_parameters(nodes: Mapping[str, Mapping[str, Any]]) -> str:
    """YAML text in ROS form for {node: {parameter: value}}."""
    return yaml.safe_dump({node: {ROS_PARAMETERS: dict(values)} for node, values in nodes.items()},
                          sort_keys=False)


def _own_keys(node_name: str, namespace: str) -> set[str]:
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return {node_name, f"/{node_name}", f"{namespace}/{node_name}", f"/**/{node_name}"}


def node_parameters(nodes: Mapping[str, Mapping[str, Any]], node_name: str,
                    namespace: str = "") -> dict[str, Any]:
    """The overrides that apply to one node: wildcard first, then its own entries."""
    own = _own_keys(node_name, namespace)
    merged: dict[str, Any] = dict(nodes.get(WILDCARD, {}))
    for key, values in nodes.items():
        if key in own:
            merged.update(values)
    return merged


def undeclared_overrides(given: Iterable[str], declared: Iterable[str],
                         shared: Iterable[str] = ()) -> list[str]:
    """The overrides given to a node that it never declared (a misspelt name, usually).

    Shared names (a `/**` parameter file such as config/params/stack.yaml, a scene's shared
    `parameters`) go to every node, and each takes only those it declares: they are left out
    here (whether some node takes them is the whole graph's question). So are rclpy's own."""
    return sorted(set(given) - set(declared) - set(shared) - RCLPY_OWN)


def unknown_parameter_message(node_name: str, unknown: Sequence[str], declared: Iterable[str]) -> str:
    """One line: "node sim: unknown parameter 'desgin' (did you mean 'design'?)"."""
    declared = sorted(set(declared) - RCLPY_OWN)
    parts = []
    for name in unknown:
        close = difflib.get_close_matches(name, declared, n=1)
        parts.append(f"'{name}'" + (f" (did you mean '{close[0]}'?)" if close else ""))
    listing = "" if all("did you mean" in p for p in parts) else f"; it declares: {', '.join(declared)}"
    plural = "s" if len(unknown) > 1 else ""
    return f"node {node_name}: unknown parameter{plural} " + ", ".join(parts) + listing


def _ros_argument_sections(argv: Sequence[str]) -> list[str]:
    """The tokens between each `--ros-args` and the `--` (or the end) that closes it."""
    tokens, inside = [], False
    for token in argv:
        if token == "--ros-args":
            inside = True
        elif token == "--" and inside:
            inside = False
        elif inside:
            tokens.append(token)
    return tokens


def command_line_overrides(argv: Sequence[str], node_name: str,
                           namespace: str = "") -> tuple[set[str], set[str]]:
    """(names addressed to this node, shared names) in a process's ROS arguments.

    Addressed: each `-p/--param name:=value` (this process runs this one node) and the
    entries of a `--params-file` under the node's own name; shared: a file's wildcard entries
    (`/**` and other patterns), which every node gets and takes only where it declares them.
    Entries for other nodes are theirs."""
    tokens = _ros_argument_sections(argv)
    addressed: set[str] = set()
    shared: set[str] = set()
    own = _own_keys(node_name, namespace)
    for flag, value in zip(tokens, tokens[1:]):
        if flag in ("-p", "--param") and ":=" in value:
            addressed.add(value.split(":=", 1)[0])
        elif flag == "--params-file":
            for key, values in load_parameter_file(value).items():
                if key in own:
                    addressed |= set(values)
                elif "*" in key:
                    shared |= set(values)
    return addressed, shared


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    if isinstance(value, str):
        return "string"
    if isinstance(value, (list, tuple)):
        kinds = {_kind(v) for v in value}
        if len(kinds) > 1:
            return "mixed array"
        return f"{kinds.pop() if kinds else 'empty'} array"
    return type(value).__name__


def checked_value(node_name: str, name: str, default: Any, override: Any) -> Any:
    """The override if its type matches the default's (rclpy's rule), else ParameterError."""
    expected, got = _kind(default), _kind(override)
    if expected.endswith("array") and got == "empty array":
        return list(override)
    if got != expected:
        hint = " (write it with a decimal point)" if (expected, got) == ("double", "integer") else ""
        raise ParameterError(f"node {node_name}: parameter {name!r} must be a {expected}{hint}, "
                             f"got {got} {override!r}")
    if isinstance(override, float) and not math.isfinite(override) and math.isfinite(default):
        raise ParameterError(f"node {node_name}: parameter {name!r} must be finite, got {override!r}")
    return list(override) if isinstance(override, tuple) else override
