"""Node parameters in ROS 2's YAML form (`node_name: ros__parameters: {...}`), for both runtimes.

A key may be the node's name, its fully qualified name (`/ns/name`) or the wildcard `/**`;
wildcard values come first and a node's own entry overrides them. Nested mappings flatten to
dotted names as ROS does. Types are checked the way rclpy checks them: a parameter declared
as a float does not take an integer (write `60.0`), a bool is not an integer.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import yaml

from ..errors import ParameterError
from ..yaml_file import read_yaml

ROS_PARAMETERS = "ros__parameters"
WILDCARD = "/**"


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


def node_parameters(nodes: Mapping[str, Mapping[str, Any]], node_name: str,
                    namespace: str = "") -> dict[str, Any]:
    """The overrides that apply to one node: wildcard first, then its own entries."""
    namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
    own = {node_name, f"/{node_name}", f"{namespace}/{node_name}", f"/**/{node_name}"}
    merged: dict[str, Any] = dict(nodes.get(WILDCARD, {}))
    for key, values in nodes.items():
        if key in own:
            merged.update(values)
    return merged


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
