"""Read a YAML file for a loader: any failure becomes one line that names the file and line.

Every loader of a configuration file (library, design, scene, parameters, calibration) reads
through `read_yaml`, so a missing file or a YAML syntax error reads the same everywhere:
`<what> <path>: line 3: mapping values are not allowed here` -- never PyYAML's multi-line
report naming "<unicode string>". `unknown_key_message` is the shared did-you-mean for keys.
"""
from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Iterable

import yaml

from .errors import MuaoriError

# PyYAML's safe loader on libyaml when it was built with it (ten times faster on the module
# library, which every node of a run reads), else the pure-Python one: the same documents.
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def yaml_error_text(exc: Exception) -> str:
    """'line N: problem' (or the error's first line when the parser marks no position); for
    PyYAML's errors and ruamel.yaml's alike (both mark the problem and its context)."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None)
    if problem is None:
        lines = str(exc).strip().splitlines()
        problem = lines[0] if lines else type(exc).__name__
    where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
    return where + " ".join(str(problem).split())


def read_yaml(path: str | Path, error: type[MuaoriError], what: str) -> Any:
    """The document in `path`; an unreadable file or bad YAML raises `error` in one line.

    `what` names the kind of file in the message ("library", "scene", "parameter file").
    """
    return parse_yaml_text(read_text(path, error, what), path, error, what)


def read_text(path: str | Path, error: type[MuaoriError], what: str) -> str:
    """The text of `path`; an unreadable file raises `error` in one line (as `read_yaml`)."""
    path = Path(path)
    try:
        return path.read_text()
    except OSError as exc:
        raise error(f"{what} {path}: cannot read it ({exc.strerror or exc})") from exc
    except UnicodeDecodeError as exc:
        raise error(f"{what} {path}: not a text file ({exc.reason} at byte {exc.start})") from exc


def parse_yaml_text(text: str, path: str | Path, error: type[MuaoriError], what: str) -> Any:
    """The document in `text`, read from `path`; bad YAML raises `error` in one line."""
    try:
        return yaml.load(text, Loader=SAFE_LOADER)
    except yaml.YAMLError as exc:
        raise error(f"{what} {path}: not valid YAML: {yaml_error_text(exc)}") from exc


def read_yaml_keeping_comments(path: str | Path, error: type[MuaoriError], what: str) -> Any:
    """The document in `path` as ruamel.yaml's round-trip tree (a dict and list subclass that
    keeps every comment, the key order and the layout), for a writer that changes a few
    values of a user's file and must not drop its comments (a library's provenance notes)."""
    from ruamel.yaml import YAML
    from ruamel.yaml.error import YAMLError

    text = read_text(path, error, what)
    try:
        return YAML(typ="rt").load(text)
    except YAMLError as exc:
        raise error(f"{what} {path}: not valid YAML: {yaml_error_text(exc)}") from exc


def dump_keeping_comments(document: Any) -> str:
    """A round-trip tree (`read_yaml_keeping_comments`) as YAML text, comments and all."""
    import io

    from ruamel.yaml import YAML

    yaml_writer = YAML(typ="rt")
    yaml_writer.width = 100
    stream = io.StringIO()
    yaml_writer.dump(document, stream)
    return stream.getvalue()


def unknown_key_message(key: str, allowed: Iterable[str]) -> str:
    """"unknown key 'desgin' (did you mean 'design'? allowed: a, b)" for a mapping's bad key."""
    allowed = list(allowed)
    close = difflib.get_close_matches(str(key), allowed, n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    return f"unknown key '{key}' ({hint}allowed: {', '.join(allowed)})"
