"""The copy of a message that a CDR round trip gives, built without the bytes.

The local runtime hands every subscriber its own copy of a published message, as a process
boundary would; `deserialize(serialize(m))` makes one, at two passes over the bytes per
subscriber. `cdr_copy(m)` builds the same object directly from the message: every field as
CDR stores and reads it back -- float64 and integers as Python numbers, float32 rounded to
single precision, booleans as bool, strings as they are, numeric arrays reinterpreted from
their raw bytes in the field's dtype (read-only, as `numpy.frombuffer` over bytes gives them),
nested messages and message arrays copied in turn. It assumes the message serialises (the
runtime serialises each one first, for the bag and to check it); tests/test_cdr_copy.py
holds it to the round trip field by field, types included.

One function per message type, generated from the typestore's field definitions on first
use and kept (nested types first: ROS message types do not recurse).
"""
from __future__ import annotations

import struct
from typing import Any, Callable

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde.utils import SIZEMAP, ndtype

from .typestore import typestore

_F32 = struct.Struct("<f")

_INTEGERS = {"byte", "char", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64",
             "uint64"}

_copiers: dict[str, Callable[[Any], Any]] = {}


def _float32(value: Any) -> float:
    return _F32.unpack(_F32.pack(value))[0]


def _scalar(kind: str, expression: str) -> str:
    """The expression that gives one base-typed value as CDR reads it back."""
    if kind == "float64":
        return f"float({expression})"
    if kind == "float32":
        return f"_float32({expression})"
    if kind == "bool":
        return f"bool({expression})"
    if kind in _INTEGERS:
        return f"int({expression})"
    return expression                      # string: immutable, encoded and decoded unchanged


def _field(desc: Any, expression: str, env: dict[str, Any]) -> str:
    kind, detail = desc
    if kind == Nodetype.BASE:
        return _scalar(detail[0], expression)
    if kind == Nodetype.NAME:
        name = f"_copy_{len(env)}"
        env[name] = copier(detail)
        return f"{name}({expression})"
    sub, _ = detail if kind == Nodetype.ARRAY else (detail[0], None)
    if sub[0] == Nodetype.BASE and sub[1][0] in SIZEMAP:      # numbers (and bool): raw bytes
        return f"_frombuffer({expression}.tobytes(), dtype=_np.{ndtype(sub[1][0])})"
    if sub[0] == Nodetype.BASE:            # strings
        return f"list({expression})"
    name = f"_copy_{len(env)}"
    env[name] = copier(sub[1])
    return f"[{name}(item) for item in {expression}]"


def copier(typename: str) -> Callable[[Any], Any]:
    """The copy function of one message type (generated once)."""
    found = _copiers.get(typename)
    if found is not None:
        return found
    store = typestore()
    _, fields = store.fielddefs[typename]
    env: dict[str, Any] = {"_cls": store.types[typename], "_float32": _float32,
                           "_frombuffer": np.frombuffer, "_np": np}
    arguments = ", ".join(_field(desc, f"m.{name}", env) for name, desc in fields)
    code = f"def copy(m):\n    return _cls({arguments})\n"
    exec(compile(code, f"<cdr_copy {typename}>", "exec"), env)   # noqa: S102 - our own generated code
    _copiers[typename] = found = env["copy"]
    return found


def cdr_copy(message: Any, typename: str | None = None) -> Any:
    """What `deserialize(serialize(message))` returns, without going through bytes."""
    return copier(typename or message.__msgtype__)(message)
