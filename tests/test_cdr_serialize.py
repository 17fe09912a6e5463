"""The generated CDR serialiser: rosbags' bytes exactly, for every type of the typestore."""
import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from rosbags.interfaces import Nodetype
from rosbags.serde.utils import SIZEMAP, ndtype

from muaori_ros.errors import MessageError
from muaori_ros.io import messages as m
from muaori_ros.io.cdr_serialize import serializer

INTEGER_RANGES = {"byte": (-128, 127), "char": (0, 255), "int8": (-128, 127), "uint8": (0, 255),
                  "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
                  "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1),
                  "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1)}
STRINGS = ["", "a", "ab", "abc", "abcd", "héllo wörld", "frame_with_a_long_name_1234567"]


def random_value(desc, rng: random.Random, empty: bool):
    node, detail = desc
    if node == Nodetype.BASE:
        kind = detail[0]
        if kind == "string":
            return "" if empty else rng.choice(STRINGS)
        if kind == "bool":
            return rng.random() < 0.5
        if kind in ("float32", "float64"):
            return rng.choice([rng.uniform(-1e3, 1e3), float("nan"), -0.0, float("inf")])
        return rng.randint(*INTEGER_RANGES[kind])
    if node == Nodetype.NAME:
        return random_message(detail, rng, empty)
    sub, length = detail
    n = length if node == Nodetype.ARRAY else (0 if empty else rng.randint(0, 6))
    values = [random_value(sub, rng, empty) for _ in range(n)]
    if sub[0] == Nodetype.BASE and sub[1][0] in SIZEMAP:
        return np.array(values, dtype="int8" if sub[1][0] == "byte" else ndtype(sub[1][0]))
    return values


def random_message(typename, rng, empty=False):
    store = m.typestore()
    _, fields = store.fielddefs[typename]
    return store.types[typename](**{name: random_value(desc, rng, empty) for name, desc in fields})


def rosbags_bytes(message, typename=None):
    typename = typename or message.__msgtype__
    return bytes(m.typestore().serialize_cdr(message, typename))


@pytest.mark.parametrize("typename", sorted(m.typestore().fielddefs))
def test_every_type_serialises_as_rosbags_does(typename):
    rng = random.Random(typename)
    # empty sequences and strings first (alignment with nothing to align), then filled ones
    for trial in range(25):
        message = random_message(typename, rng, empty=trial == 0)
        assert serializer(typename)(message) == rosbags_bytes(message), f"trial {trial}"


def markers(n_path, n_caps=3, n_targets=1, frame="muaori_base", seed=0):
    rng = np.random.default_rng(seed)
    outlines = [rng.normal(size=(6, 3)) * 10 for _ in range(n_caps)]
    path = [m.point_m(p) for p in rng.normal(size=(n_path, 3)) * 30]
    return m.actuator_markers(12.5, frame, outlines, (1.0, 2.0, 3.0),
                              [tuple(t) for t in rng.normal(size=(n_targets, 3))], tip_path_points=path)


@pytest.mark.parametrize("n_path", [0, 1, 63, 2000])
@pytest.mark.parametrize("n_caps, n_targets, frame", [(3, 0, "b"), (13, 3, "muaori_base"), (0, 1, "xyz12")])
def test_the_markers_with_a_long_path_serialise_as_rosbags_does(n_path, n_caps, n_targets, frame):
    message = markers(n_path, n_caps, n_targets, frame)
    assert m.serialize(message) == rosbags_bytes(message)
    assert len(message.markers[-1].points) == n_path      # the message itself is left as it was


coordinate = st.floats(allow_nan=True, allow_infinity=True, width=64)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 300), st.integers(0, 5), st.integers(0, 4), st.text(max_size=7),
       st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=1, max_size=3))
def test_any_markers_serialise_as_rosbags_does(n_path, n_caps, n_targets, frame, odd):
    message = markers(n_path, n_caps, n_targets, frame, seed=n_path)
    message.markers[-1].points[:len(odd)] = [m.make("geometry_msgs/msg/Point", x=x, y=y, z=z)
                                            for x, y, z in odd][:n_path]
    message.markers[-1].text = frame    # a tail that is not at its defaults
    assert m.serialize(message) == rosbags_bytes(message)


@settings(max_examples=80, deadline=None)
@given(st.text(max_size=12), st.floats(width=64), st.floats(width=64), st.integers(0, 255),
       st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))
def test_any_pressure_reading_serialises_as_rosbags_does(frame, kpa, variance, status, sec, nanosec):
    message = m.gauge_pressure(0.0, 1.0, 0.0, "valid")
    message.header.frame_id, message.gauge_pressure, message.variance = frame, kpa, variance
    message.status, message.header.stamp.sec, message.header.stamp.nanosec = status, sec, nanosec
    assert m.serialize(message) == rosbags_bytes(message)


def test_what_rosbags_refuses_is_refused_with_a_message_error():
    reading = m.gauge_pressure(1.0, 2.0, 0.0, "valid")
    reading.status = 256                                   # out of uint8's range
    with pytest.raises(MessageError, match="GaugePressure"):
        m.serialize(reading)
    reading.status, reading.gauge_pressure = 0, "2 kPa"    # not a number
    with pytest.raises(MessageError):
        m.serialize(reading)
    state = m.typestore().types["muaori_msgs/msg/ActuatorState"]
    message = random_message("muaori_msgs/msg/ActuatorState", random.Random(1))
    assert isinstance(message, state)
    message.belief = [0.5, 0.5]                            # a list, not a float64 array
    with pytest.raises(MessageError):
        m.serialize(message)
    message.belief = np.array([0.5, 0.5], dtype=np.float32)   # the wrong dtype
    with pytest.raises(MessageError, match="float64"):
        m.serialize(message)
    covariance = random_message("geometry_msgs/msg/PoseWithCovariance", random.Random(2))
    covariance.covariance = np.zeros(35)                   # a fixed array of the wrong length
    with pytest.raises(MessageError, match="36"):
        m.serialize(covariance)


def test_a_float32_field_is_rounded_as_cdr_stores_it():
    color = m.make("std_msgs/msg/ColorRGBA", r=0.1, g=0.2, b=0.3, a=1.0)
    data = m.serialize(color)
    assert data[4:] == struct.pack("<4f", 0.1, 0.2, 0.3, 1.0) == rosbags_bytes(color)[4:]
