"""rosidl's naming rules for interface files, which rosbags does not enforce.

The patterns are those of rosidl_adapter's parser (package and field names lower case with
single underscores, type names CamelCase, constants upper case). On top of them a field or
constant must not be a keyword of IDL 4.2, C++ or Python: rosidl passes such names through
and the generated code then fails to compile or import (ros2/rosidl#272, #740).
"""
from __future__ import annotations

import keyword
import re

from .typestore import Interface

PACKAGE_NAME = re.compile(r"^(?!.*__)(?!.*_$)[a-z][a-z0-9_]*$")
FIELD_NAME = PACKAGE_NAME
TYPE_NAME = re.compile(r"^[A-Z][A-Za-z0-9]*$")
CONSTANT_NAME = re.compile(r"^[A-Z]([A-Z0-9_]?[A-Z0-9]+)*$")

IDL_KEYWORDS = frozenset("""
abstract any alias attribute bitfield bitmask bitset boolean case char component connector
const consumes context custom default double exception emits enum eventtype factory false
finder fixed float getraises getter home import in inout interface local long manages map
mirrorport module multiple native object octet oneway out primarykey private port porttype
provides public publishes raises readonly setraises setter sequence short string struct
supports switch true truncatable typedef typeid typename typeprefix unsigned union uses
valuebase valuetype void wchar wstring int8 uint8 int16 int32 int64 uint16 uint32 uint64
""".split())
CPP_KEYWORDS = frozenset("""
alignas alignof and and_eq asm auto bitand bitor bool break case catch char char8_t char16_t
char32_t class compl concept const consteval constexpr constinit const_cast continue
co_await co_return co_yield decltype default delete do double dynamic_cast else enum
explicit export extern false float for friend goto if inline int long mutable namespace new
noexcept not not_eq nullptr operator or or_eq private protected public register
reinterpret_cast requires return short signed sizeof static static_assert static_cast
struct switch template this thread_local throw true try typedef typeid typename union
unsigned using virtual void volatile wchar_t while xor xor_eq
""".split())
PYTHON_KEYWORDS = frozenset(k.lower() for k in keyword.kwlist)
RESERVED = IDL_KEYWORDS | CPP_KEYWORDS | PYTHON_KEYWORDS

_COMMENT = re.compile(r"#.*$")
_LINE = re.compile(r"^(?P<type>\S+)\s+(?P<name>[^\s=]+)\s*(?P<const>=)?")


def name_problems(interface: Interface, package: str) -> list[str]:
    """Every name in one interface file that rosidl (or its generated code) would reject."""
    where = f"{interface.path.name}"
    problems = []
    if not PACKAGE_NAME.match(package):
        problems.append(f"package name {package!r} breaks rosidl's rule {PACKAGE_NAME.pattern}")
    if not TYPE_NAME.match(interface.name):
        problems.append(f"{where}: type name {interface.name!r} must be CamelCase ({TYPE_NAME.pattern})")
    # The file as written (not the action wrappers rosidl generates around it).
    for text in interface.path.read_text().split("\n---"):
        seen: set[str] = set()
        for raw in text.splitlines():
            line = _COMMENT.sub("", raw).strip()
            if not line or line == "---":
                continue
            match = _LINE.match(line)
            if not match:
                problems.append(f"{where}: cannot read line {raw!r}")
                continue
            name, is_constant = match["name"], bool(match["const"])
            rule = CONSTANT_NAME if is_constant else FIELD_NAME
            if not rule.match(name):
                kind = "constant" if is_constant else "field"
                problems.append(f"{where}: {kind} {name!r} breaks rosidl's rule {rule.pattern}")
            if name.lower() in RESERVED:
                problems.append(f"{where}: {name!r} is a keyword of IDL, C++ or Python")
            if name in seen:
                problems.append(f"{where}: {name!r} appears twice")
            seen.add(name)
            base = match["type"].split("[")[0].split("<")[0]
            if "/" in base:
                pkg, _, type_name = base.rpartition("/")
                if not PACKAGE_NAME.match(pkg.split("/")[0]) or not TYPE_NAME.match(type_name):
                    problems.append(f"{where}: type {base!r} is not a valid package/Type reference")
    return problems
