"""CDR of a MarkerArray whose last marker carries a long point list, without a call per point.

The markers node's tip path is the last marker of its MarkerArray, up to 2000 points that
rosbags' serialiser walks twice (size, then bytes), one Python call per point per pass: most
of the cost of recording the markers. A point list is one block in CDR -- a uint32 count,
padding to 8, then x, y, z as float64 per point -- so the array is serialised here with
that list left empty and the block spliced in at the count, its coordinates packed in one
`struct` call (about three times faster for a long path). Nothing after the path's points needs more than 4-byte alignment (the rest of
a Marker: colours, strings, the texture and mesh records), so the bytes after the block are
the same wherever it ends; the count's offset is found from the marker alone, serialised
with no point and with one (the first byte where they differ). `serialize` gives exactly the
bytes rosbags gives (tests/test_marker_cdr.py holds it to them); any other message, or a
short path, goes to rosbags as before.
"""
from __future__ import annotations

import copy
import struct
from typing import Any, Callable

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
MIN_POINTS = 64            # below this the splice saves nothing worth its two extra passes

_COUNT = struct.Struct("<I")


def _without_points(marker: Any) -> Any:
    empty = copy.copy(marker)
    empty.points = []
    return empty


def _count_offset(serialize: Callable[[Any, str], bytes], marker: Any) -> tuple[int, int]:
    """(offset of the points count in the marker's own CDR, bytes after the count), found by
    serialising it with no point and with one."""
    empty = _without_points(marker)
    one = copy.copy(empty)
    one.points = [marker.points[0]]
    none_bytes, one_bytes = serialize(empty, "visualization_msgs/msg/Marker"), \
        serialize(one, "visualization_msgs/msg/Marker")
    offset = next(k for k, (a, b) in enumerate(zip(none_bytes, one_bytes)) if a != b)
    return offset, len(none_bytes) - offset - _COUNT.size


def serialize_marker_array(message: Any, serialize: Callable[[Any, str], bytes]) -> bytes | None:
    """The CDR bytes of a MarkerArray with a long last point list, or None (use `serialize`).

    `serialize(message, typename)` is the full serialiser (rosbags' through messages.py)."""
    markers = message.markers
    if not markers or len(markers[-1].points) < MIN_POINTS:
        return None
    last = markers[-1]
    _, after = _count_offset(serialize, last)
    shallow = copy.copy(message)
    shallow.markers = markers[:-1] + [_without_points(last)]
    data = serialize(shallow, MARKER_ARRAY)
    count_at = len(data) - after - _COUNT.size
    if data[count_at:count_at + _COUNT.size] != b"\x00\x00\x00\x00":
        return None                   # not the layout this relies on: let rosbags do it
    n = len(last.points)
    # After the count the body position (buffer position less the 4-byte encapsulation
    # header) is count_at; float64s start 8-aligned in the body.
    padding = b"\x00" * (-count_at % 8)
    coordinates = struct.pack(f"<{3 * n}d", *[v for p in last.points for v in (p.x, p.y, p.z)])
    return b"".join((data[:count_at], _COUNT.pack(n), padding, coordinates,
                     data[count_at + _COUNT.size:]))
