"""The message types: msg_defs/ (interface package muaori_msgs) plus ROS 2 Jazzy's standard set.

rosbags parses `.msg` files; `.srv` and `.action` files it does not know, so they are split
here into the parts rosidl generates for them: `X_Request`/`X_Response` for a service, and
for an action `X_Goal`, `X_Result`, `X_Feedback` plus the wrappers that travel on the wire
(`X_SendGoal_Request/_Response`, `X_GetResult_Request/_Response`, `X_FeedbackMessage`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ..errors import MessageError
from ..paths import shipped_dir

PACKAGE = "muaori_msgs"
SEPARATOR = "---"


@dataclass(frozen=True)
class Interface:
    """One interface file: kind is "msg", "srv" or "action"; parts maps type name -> text."""

    kind: str
    name: str
    path: Path
    parts: dict[str, str]


def msg_defs_dir() -> Path:
    """msg_defs/ in a checkout, share/muaori_ros/msg_defs after pip, share/muaori_msgs on ROS
    (rosidl copies the interface files there)."""
    try:
        return shipped_dir("msg_defs", "msg", ament_package=PACKAGE, ament_subdir="")
    except FileNotFoundError as exc:
        raise MessageError(f"cannot find the muaori_msgs interface files: {exc}") from None


def _split(text: str, n_parts: int, path: Path) -> list[str]:
    parts: list[list[str]] = [[]]
    for line in text.splitlines():
        if line.strip() == SEPARATOR:
            parts.append([])
        else:
            parts[-1].append(line)
    if len(parts) != n_parts:
        raise MessageError(f"{path}: expected {n_parts} parts separated by '---', found {len(parts)}")
    return ["\n".join(p) + "\n" for p in parts]


def read_interfaces(root: Path | None = None) -> list[Interface]:
    """Every interface file under root (default: msg_defs_dir()), split into its parts."""
    root = root or msg_defs_dir()
    found: list[Interface] = []
    for path in sorted((root / "msg").glob("*.msg")):
        name = path.stem
        found.append(Interface("msg", name, path, {f"{PACKAGE}/msg/{name}": path.read_text()}))
    for path in sorted((root / "srv").glob("*.srv")):
        name, base = path.stem, f"{PACKAGE}/srv/{path.stem}"
        request, response = _split(path.read_text(), 2, path)
        found.append(Interface("srv", name, path, {f"{base}_Request": request,
                                                   f"{base}_Response": response}))
    for path in sorted((root / "action").glob("*.action")):
        name, base = path.stem, f"{PACKAGE}/action/{path.stem}"
        goal, result, feedback = _split(path.read_text(), 3, path)
        found.append(Interface("action", name, path, {
            f"{base}_Goal": goal,
            f"{base}_Result": result,
            f"{base}_Feedback": feedback,
            f"{base}_SendGoal_Request": f"unique_identifier_msgs/UUID goal_id\n{base}_Goal goal\n",
            f"{base}_SendGoal_Response": "bool accepted\nbuiltin_interfaces/Time stamp\n",
            f"{base}_GetResult_Request": "unique_identifier_msgs/UUID goal_id\n",
            f"{base}_GetResult_Response": f"int8 status\n{base}_Result result\n",
            f"{base}_FeedbackMessage": f"unique_identifier_msgs/UUID goal_id\n{base}_Feedback feedback\n",
        }))
    return found


def build_typestore(root: Path | None = None) -> Typestore:
    """A fresh Jazzy typestore with every muaori_msgs type registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for interface in read_interfaces(root):
        for typename, text in interface.parts.items():
            # rosidl resolves a bare type name in a .srv/.action file to this package's msg/;
            # rosbags would look beside the owner (srv/msg/...), so parse under a msg/ name.
            parse_as = f"{PACKAGE}/msg/{typename.rsplit('/', 1)[1]}"
            try:
                (_, definition), = get_types_from_msg(text, parse_as).items()
                types[typename] = definition
            except TypesysError as exc:
                raise MessageError(f"{interface.path}: {typename}: {exc}") from exc
    try:
        store.register(types)
    except TypesysError as exc:
        raise MessageError(f"muaori_msgs: {exc}") from exc
    # Fail now, not at the first publish, if a field names a type nobody defines.
    for typename in types:
        try:
            store.get_msgdef(typename)
        except (TypesysError, KeyError) as exc:
            raise MessageError(f"muaori_msgs: {typename} refers to an unknown type: {exc}") from exc
    return store


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The process-wide typestore (msg_defs read once)."""
    return build_typestore()
