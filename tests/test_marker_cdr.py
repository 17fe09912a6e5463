"""The markers' CDR with the tip path spliced in: rosbags' bytes exactly, for any path."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from muaori_ros.io import messages as m
from muaori_ros.io.marker_cdr import MIN_POINTS, serialize_marker_array

coordinate = st.floats(allow_nan=True, allow_infinity=True, width=64)


def markers(n_path, n_caps=3, n_targets=1, frame="muaori_base", seed=0):
    rng = np.random.default_rng(seed)
    outlines = [rng.normal(size=(6, 3)) * 10 for _ in range(n_caps)]
    path = [m.point_m(p) for p in rng.normal(size=(n_path, 3)) * 30]
    return m.actuator_markers(12.5, frame, outlines, (1.0, 2.0, 3.0),
                              [tuple(t) for t in rng.normal(size=(n_targets, 3))], tip_path_points=path)


def rosbags_bytes(message):
    return bytes(m.typestore().serialize_cdr(message, m.MARKER_ARRAY))


@pytest.mark.parametrize("n_path", [MIN_POINTS, MIN_POINTS + 1, 333, 2000])
@pytest.mark.parametrize("n_caps, n_targets, frame", [(3, 0, "b"), (13, 3, "muaori_base"), (0, 1, "xyz12")])
def test_the_spliced_path_gives_rosbags_bytes(n_path, n_caps, n_targets, frame):
    message = markers(n_path, n_caps, n_targets, frame)
    spliced = serialize_marker_array(message, m._serialize)
    assert spliced is not None and spliced == rosbags_bytes(message) == m.serialize(message)
    assert len(message.markers[-1].points) == n_path      # the message itself is left as it was


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 300), st.integers(0, 5), st.integers(0, 4), st.text(max_size=7),
       st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=1, max_size=3))
def test_any_markers_serialise_as_rosbags_does(n_path, n_caps, n_targets, frame, odd):
    message = markers(n_path, n_caps, n_targets, frame, seed=n_path)
    message.markers[-1].points[:len(odd)] = [m.make("geometry_msgs/msg/Point", x=x, y=y, z=z)
                                            for x, y, z in odd][:n_path]
    message.markers[-1].text = frame    # a tail that is not at its defaults
    assert m.serialize(message) == rosbags_bytes(message)


def test_a_short_path_is_left_to_rosbags():
    assert serialize_marker_array(markers(MIN_POINTS - 1), m._serialize) is None
