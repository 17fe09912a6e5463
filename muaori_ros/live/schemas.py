"""What the live server advertises: ROS 2 message definitions (`ros2msg`) and their CDR.

A channel's schema is the full concatenated definition text (the type's own fields, then
each type it uses after a `MSG: pkg/Type` separator line), generated from the same
typestore and in the same way as the bag writer's mcap schemas, so a viewer decodes the live
bytes exactly as it decodes the bag. The stop and reset services take `std_srvs/srv/Trigger`
(empty request; `bool success`, `string message`), which the stack's typestore does not
carry: it lives in a small store of its own here.
"""
from __future__ import annotations

from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .. import units
from ..io import messages
from ..io.typestore import typestore

CLOCK = messages.CLOCK
STRING = "std_msgs/msg/String"
TRIGGER = "std_srvs/srv/Trigger"
_TRIGGER_PARTS = {f"{TRIGGER}_Request": "", f"{TRIGGER}_Response": "bool success\nstring message\n"}


def definition(typename: str) -> str:
    """The ros2msg text of a type of the stack's typestore (what the bag's schema holds)."""
    text, _ = typestore().generate_msgdef(typename, ros_version=2)
    return text


@lru_cache(maxsize=1)
def _trigger_store():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in _TRIGGER_PARTS.items():
        # parsed under a msg/ name (rosbags' parser insists), registered under the srv name
        (_, fields), = get_types_from_msg(text, name.replace("/srv/", "/msg/")).items()
        types[name] = fields
    store.register(types)
    return store


def trigger_definition(part: str) -> str:
    """ros2msg text of std_srvs/srv/Trigger's Request or Response."""
    return _TRIGGER_PARTS[f"{TRIGGER}_{part}"]


def trigger_response(success: bool, message: str) -> bytes:
    store = _trigger_store()
    name = f"{TRIGGER}_Response"
    return bytes(store.serialize_cdr(store.types[name](success=success, message=message), name))


def read_trigger_response(data: bytes) -> tuple[bool, str]:
    response = _trigger_store().deserialize_cdr(data, f"{TRIGGER}_Response")
    return bool(response.success), str(response.message)


def clock(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock at t_ns, as a ROS graph on simulated time publishes on /clock."""
    time = messages.make("builtin_interfaces/msg/Time", sec=t_ns // units.NS_PER_S,
                         nanosec=t_ns % units.NS_PER_S)
    return messages.serialize(messages.make(CLOCK, clock=time), CLOCK)
