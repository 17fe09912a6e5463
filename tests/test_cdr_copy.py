"""cdr_copy: the copy a CDR round trip gives, field by field and type by type, without bytes."""
import math
import struct

import numpy as np
import pytest
from hypothesis import given, strategies as st

from muaori_ros.io import messages as m
from muaori_ros.io.cdr_copy import cdr_copy
from muaori_ros.model.actuator import load_actuator


def assert_same(a, b, where="message"):
    """Equal values of equal types: floats bit for bit (NaN, -0.0), arrays dtype and flags too."""
    assert type(a) is type(b), f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert a.flags.writeable == b.flags.writeable, f"{where}: writeable"
        assert a.tobytes() == b.tobytes(), where
    elif isinstance(a, float):
        assert struct.pack("<d", a) == struct.pack("<d", b), f"{where}: {a!r} vs {b!r}"
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{k}]")
    elif hasattr(a, "__msgtype__"):
        assert a is not b, f"{where}: the copy shares the object"
        for name in a.__dataclass_fields__:
            assert_same(getattr(a, name), getattr(b, name), f"{where}.{name}")
    else:
        assert a == b, f"{where}: {a!r} vs {b!r}"


def round_trip(message):
    return m.deserialize(m.serialize(message), message.__msgtype__)


@pytest.mark.parametrize("typename", sorted(m.typestore().fielddefs))
def test_every_type_in_the_typestore_copies_as_it_round_trips_at_its_defaults(typename):
    message = m.make(typename)
    assert_same(cdr_copy(message), round_trip(message))


ACTUATOR = load_actuator("[2//3;4//6]")


def stack_messages():
    """What the nodes publish, built by messages.py with awkward values in awkward types."""
    diagram = ACTUATOR.diagram
    path = ACTUATOR.diagram  # noqa: F841 - the diagram labels the states below
    yield m.gauge_pressure(12.25, 3.1, 0.0025, "valid")
    yield m.gauge_pressure(0.0, math.nan, 0.0, "saturated_high")
    yield m.pump_status(np.float64(7.5), "infusing", 10, np.float64(3.2), math.nan, "fault ü")
    yield m.pump_command(1.0, "flow", -0.0)
    yield m.snap_event(2.0, "+", 17.5, unit=np.int64(3), group=1, delta_mm=2.0,
                       pressure_before_kpa=17.4, pressure_after_kpa=9.0, confidence=np.float32(0.7))
    yield m.actuator_state(3.0, diagram, "[2//3;4//6]", [0.1, 0.2, 0.3, 0.4], 12.0, 3.0,
                           np.array([1.5, -2.25, 40.125]), fault_reason="estimator: lost")
    yield m.diagnostic_status("warn", "muaori/sequencer", "waiting", "x", {"a": 1, "b": 2.5})
    yield m.point_stamped(4.0, "muaori_base", (1, 2, 3))
    yield m.clock(5.5)
    outline = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.1, 0.2, 0.3]])
    markers = m.actuator_markers(6.0, "muaori_base", [outline], (0.1, 0.2, 0.3),
                                 [(1.0, 2.0, 3.0)], [(0.0, 0.0, 1.0), (0.5, 0.5, 1.5)])
    markers.markers[0].colors = [m.make("std_msgs/msg/ColorRGBA", r=0.3, g=1 / 3, b=2.0, a=1)]
    markers.markers[0].frame_locked = 1      # an int in a bool field: CDR reads back True
    yield markers
    yield m.reach_feedback(np.int32(1), 3, 2, 15.0, "sweeping")
    yield m.reach_result(True, "reached", diagram, 2, (1.0, 2.0, 3.0), 0.25)
    yield m.plan_request(m.point_stamped(0.0, "muaori_base", (1.0, 2.0, 3.0)))


@pytest.mark.parametrize("message", list(stack_messages()), ids=lambda msg: msg.__msgtype__)
def test_the_stacks_messages_copy_as_they_round_trip(message):
    assert_same(cdr_copy(message), round_trip(message))


@given(st.floats(allow_nan=True, allow_infinity=True, width=64))
def test_float32_fields_round_to_single_precision_as_cdr_does(value):
    color = m.make("std_msgs/msg/ColorRGBA", r=value)
    try:
        expected = round_trip(color)
    except m.MessageError:
        return      # out of float32 range: the runtime's serialise refuses it before any copy
    assert_same(cdr_copy(color), expected)


def test_a_copy_shares_nothing_a_subscriber_could_change_for_another():
    message = m.actuator_state(3.0, ACTUATOR.diagram, "d", [0.25] * 4, 1.0, 2.0, (1.0, 2.0, 3.0))
    copy = cdr_copy(message)
    assert copy.belief is not message.belief and not copy.belief.flags.writeable
    copy.header.stamp.sec = 99
    assert message.header.stamp.sec == 3
