"""CDR serialisation (little endian, with the encapsulation header) by generated code that
packs runs of fields in one `struct` call.

rosbags' serialiser, which this replaces on the publishing path, writes field by field: a
`pack_into` per number and a function lookup and call per nested message, so a pressure
reading (a header and three numbers) costs about fifteen calls, and a marker's point list one
nested call per point, twice (size, then bytes). Here each message type gets one function,
generated from the typestore's field definitions on first use: nested messages are inlined
(their fields become the parent's), consecutive numbers form one run packed by a single
`struct.Struct`, and a sequence of messages whose fields are all one number type (Point,
ColorRGBA, Quaternion...) is packed as one flat block of that number.

The bytes are CDR's: every number aligned to its size (at most 8) from the start of the
body (after the 4-byte encapsulation header), strings and sequence counts to 4, a
sequence's elements to their alignment only when it has any, padding zero -- exactly what
rosbags writes (tests/test_cdr_serialize.py holds every type of the typestore to it, with
empty and filled sequences). A run's padding depends on where it starts, which a string or
a sequence before it leaves to run time, so each run has a Struct for every start modulo 8.

What it accepts matches rosbags: numeric arrays must be numpy arrays of the field's dtype,
fixed arrays of their length; out-of-range integers raise `struct.error`. The caller
(`messages.serialize`) turns any failure into a MessageError.
"""
from __future__ import annotations

import struct
from typing import Any, Callable

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde.utils import SIZEMAP, ndtype

from .typestore import typestore

ENCAPSULATION = b"\x00\x01\x00\x00"     # CDR_LE

# rosbags packs `byte` signed, `char` unsigned (its deserialiser reads them so)
_CODES = {"bool": "?", "byte": "b", "char": "B", "int8": "b", "uint8": "B", "int16": "h",
          "uint16": "H", "int32": "i", "uint32": "I", "int64": "q", "uint64": "Q",
          "float32": "f", "float64": "d"}
_U32 = struct.Struct("<I")
_PADDING = tuple(b"\x00" * k for k in range(8))

_serializers: dict[str, Callable[[Any], bytes]] = {}


class _Run:
    """Consecutive numbers: a Struct per start position modulo 8 (padding included)."""

    def __init__(self, kinds: list[str]):
        self.kinds = kinds
        self.by_start = tuple(self._struct(start) for start in range(8))

    def _struct(self, start: int) -> struct.Struct:
        fmt, pos = "<", start
        for kind in self.kinds:
            size = SIZEMAP[kind]
            pad = -pos % size
            fmt += f"{pad}x" * bool(pad) + _CODES[kind]
            pos += pad + size
        return struct.Struct(fmt)


def _flat_kind(typename: str) -> str | None:
    """The one number type of a message whose fields (nested ones inlined) are all that type
    and have no padding between them (Point: float64; ColorRGBA: float32), or None."""
    kinds = _inlined_kinds(typename)
    if kinds and len(set(kinds)) == 1:
        return kinds[0]
    return None


def _inlined_kinds(typename: str) -> list[str] | None:
    """The number types of a message's fields in order, nested messages inlined; None if it
    holds a string, an array or a sequence."""
    _, fields = typestore().fielddefs[typename]
    kinds: list[str] = []
    for _, (node, detail) in fields:
        if node == Nodetype.BASE and detail[0] in SIZEMAP:
            kinds.append(detail[0])
        elif node == Nodetype.NAME:
            inner = _inlined_kinds(detail)
            if inner is None:
                return None
            kinds += inner
        else:
            return None
    return kinds


class _Generator:
    """Writes the body of one message type's function, line by line."""

    def __init__(self, typename: str):
        self.typename = typename
        self.lines: list[str] = []
        self.env: dict[str, Any] = {"_U32": _U32, "_PAD": _PADDING, "_np": np}
        self.run: list[tuple[str, str]] = []      # (kind, expression) waiting to be packed
        self.names = 0

    def name(self, prefix: str, value: Any) -> str:
        self.names += 1
        key = f"_{prefix}{self.names}"
        self.env[key] = value
        return key

    def emit(self, line: str, depth: int = 1) -> None:
        self.lines.append("    " * depth + line)

    def flush_run(self, depth: int = 1) -> None:
        if not self.run:
            return
        run = self.name("run", _Run([kind for kind, _ in self.run]).by_start)
        values = ", ".join(expression for _, expression in self.run)
        self.emit(f"s = {run}[pos & 7]", depth)
        self.emit(f"parts.append(s.pack({values})); pos += s.size", depth)
        self.run = []

    def fields(self, typename: str, expression: str, depth: int = 1) -> None:
        _, fields = typestore().fielddefs[typename]
        for field_name, desc in fields:
            self.field(desc, f"{expression}.{field_name}", depth)

    def string(self, expression: str, depth: int) -> None:
        self.emit(f"b = {expression}.encode(); pad = -pos & 3", depth)
        self.emit("parts.append(_PAD[pad] + _U32.pack(len(b) + 1) + b + b'\\x00'); "
                  "pos += pad + 5 + len(b)", depth)

    def field(self, desc: Any, expression: str, depth: int) -> None:
        node, detail = desc
        if node == Nodetype.BASE and detail[0] in SIZEMAP:
            self.run.append((detail[0], expression))
            return
        if node == Nodetype.NAME:
            self.fields(detail, expression, depth)     # inlined: its numbers join the run
            return
        self.flush_run(depth)
        if node == Nodetype.BASE:                         # string (wstring is not in ROS 2 use)
            self.string(expression, depth)
            return
        sub, length = detail
        # names per depth: a sequence inside a sequence's element has its own
        v, item = f"v{depth}", f"item{depth}"
        self.emit(f"{v} = {expression}", depth)
        if node == Nodetype.SEQUENCE:
            self.emit(f"pad = -pos & 3; parts.append(_PAD[pad] + _U32.pack(len({v}))); pos += pad + 4",
                      depth)
        else:
            self.emit(f"if len({v}) != {length}: raise ValueError('{expression}: expected "
                      f"{length} elements, got ' + str(len({v})))", depth)
        if sub[0] == Nodetype.BASE and sub[1][0] in SIZEMAP:
            self.numbers(sub[1][0], depth)
        elif sub[0] == Nodetype.BASE:
            self.emit(f"for {item} in {v}:", depth)
            self.string(item, depth + 1)
        elif (kind := _flat_kind(sub[1])) is not None:
            self.flat_messages(sub[1], kind, depth)
        else:
            self.emit(f"for {item} in {v}:", depth)
            self.fields(sub[1], item, depth + 1)
            self.flush_run(depth + 1)

    def numbers(self, kind: str, depth: int) -> None:
        """A numeric array: the numpy array's own bytes, aligned when it has any. As rosbags
        (which writes the array's bytes as they are), any dtype of the field's size and kind
        goes: uint8 or int8 for `byte`, say."""
        size = SIZEMAP[kind]
        kinds = "f" if kind.startswith("float") else "biu"
        v = f"v{depth}"
        self.emit(f"if {v}.dtype.itemsize != {size} or {v}.dtype.kind not in '{kinds}': "
                  f"raise TypeError('expected {ndtype(kind)} elements, got ' + str({v}.dtype))", depth)
        self.emit(f"if len({v}):", depth)
        if size > 1:
            self.emit(f"pad = -pos & {size - 1}; parts.append(_PAD[pad]); pos += pad", depth + 1)
        self.emit(f"parts.append({v}.astype('<{_CODES[kind]}', copy=False).tobytes()); "
                  f"pos += len({v}) * {size}", depth + 1)

    def flat_messages(self, typename: str, kind: str, depth: int) -> None:
        """Messages of one number type (points): every value in one pack."""
        getters: list[str] = []
        self._paths(typename, "p", getters)
        size, code = SIZEMAP[kind], _CODES[kind]
        per = len(getters)
        v = f"v{depth}"
        self.emit(f"if len({v}):", depth)
        if size > 1:
            self.emit(f"pad = -pos & {size - 1}; parts.append(_PAD[pad]); pos += pad", depth + 1)
        self.emit(f"parts.append(_struct_pack('<' + str({per} * len({v})) + '{code}', "
                  f"*[x for p in {v} for x in ({', '.join(getters)},)])); "
                  f"pos += len({v}) * {per * size}", depth + 1)
        self.env["_struct_pack"] = struct.pack

    def _paths(self, typename: str, expression: str, out: list[str]) -> None:
        _, fields = typestore().fielddefs[typename]
        for field_name, (node, detail) in fields:
            if node == Nodetype.NAME:
                self._paths(detail, f"{expression}.{field_name}", out)
            else:
                out.append(f"{expression}.{field_name}")

    def build(self) -> Callable[[Any], bytes]:
        self.fields(self.typename, "m")
        self.flush_run()
        code = "\n".join(["def serialize(m):", "    parts = [_ENCAPSULATION]", "    pos = 0",
                          *self.lines, "    return b''.join(parts)", ""])
        self.env["_ENCAPSULATION"] = ENCAPSULATION
        exec(compile(code, f"<cdr_serialize {self.typename}>", "exec"), self.env)  # noqa: S102 - our own generated code
        return self.env["serialize"]


def serializer(typename: str) -> Callable[[Any], bytes]:
    """The serialise function of one message type (generated once)."""
    found = _serializers.get(typename)
    if found is None:
        found = _serializers[typename] = _Generator(typename).build()
    return found


def serialize_cdr(message: Any, typename: str) -> bytes:
    """CDR bytes of `message` as `typename`, encapsulation header first."""
    return serializer(typename)(message)
