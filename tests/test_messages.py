"""The domain <-> message mapping: SI on the wire, real CDR, bad values refused."""
import math
import struct

import numpy as np
import pytest
from hypothesis import given, strategies as st

from muaori_ros.errors import MessageError
from muaori_ros.io import messages as m
from muaori_ros.model.pressure_path import plan_pressure_path

finite = st.floats(-1e4, 1e4, allow_nan=False)
times = st.floats(0, 1e6, allow_nan=False)


@pytest.mark.parametrize("typename", sorted(n for n in m.typestore().fielddefs if n.startswith("muaori_msgs/")))
def test_every_muaori_type_round_trips_through_cdr_at_its_defaults(typename):
    message = m.make(typename)
    assert m.serialize(m.deserialize(m.serialize(message), typename)) == m.serialize(message)


def test_pump_command_cdr_is_the_byte_layout_ros_sends():
    data = m.serialize(m.pump_command(3.25, "flow", 6.0))
    body = data[4:]  # after the encapsulation header (CDR little endian)
    assert data[:4] == b"\x00\x01\x00\x00"
    sec, nanosec, length = struct.unpack_from("<iII", body, 0)
    assert (sec, nanosec, length) == (3, 250_000_000, 1)       # frame_id "" = length 1 + NUL
    assert body[13] == 1                                         # mode MODE_FLOW at offset 13
    (flow,) = struct.unpack_from("<d", body, 16)                 # float64 aligned to 8
    assert flow == pytest.approx(1e-7)                           # 6 mL/min in m^3/s
    assert len(body) == 24


@given(times, finite, st.floats(0, 100))
def test_gauge_pressure_round_trips_in_kpa_and_is_pa_on_the_wire(t_s, p_kpa, var):
    msg = m.gauge_pressure(t_s, p_kpa, var)
    assert msg.gauge_pressure == pytest.approx(p_kpa * 1000.0)
    back = m.read_gauge_pressure(m.deserialize(m.serialize(msg), m.GAUGE_PRESSURE))
    assert back.valid and back.pressure_kpa == pytest.approx(p_kpa)
    assert back.t_s == pytest.approx(t_s, abs=1e-9)
    assert back.variance_kpa2 == pytest.approx(var)


@pytest.mark.parametrize("status", ["saturated_high", "saturated_low", "stale", "fault"])
def test_a_pressure_that_is_not_valid_carries_no_number(status):
    msg = m.gauge_pressure(1.0, 50.0, status=status)
    assert math.isnan(msg.gauge_pressure)
    back = m.read_gauge_pressure(msg)
    assert not back.valid and math.isnan(back.pressure_kpa)


def test_a_valid_status_with_a_nan_pressure_reads_as_a_fault():
    msg = m.gauge_pressure(1.0, 0.0)
    msg.gauge_pressure = math.nan
    assert m.read_gauge_pressure(msg).status == "fault"


@pytest.mark.parametrize("call", [
    lambda: m.gauge_pressure(1.0, math.nan),
    lambda: m.gauge_pressure(1.0, 1.0, status="wobbly"),
    lambda: m.gauge_pressure(-1.0, 1.0),
    lambda: m.pump_command(0.0, "sprint", 1.0),
    lambda: m.snap_event(0.0, "up", 1.0),
    lambda: m.make("muaori_msgs/msg/PumpCommand", speed=1.0),
    lambda: m.make("muaori_msgs/msg/Nope"),
])
def test_bad_values_are_refused_with_a_message_error(call):
    with pytest.raises(MessageError):
        call()


def test_fluid_pressure_is_absolute():
    msg = m.fluid_pressure(0.0, 10.0, ambient_kpa=101.325)
    assert msg.fluid_pressure == pytest.approx(111_325.0)


@given(times, st.sampled_from(["stop", "flow", "reset"]), st.floats(-100, 100, allow_nan=False))
def test_pump_command_round_trips_in_ml_per_min(t_s, mode, flow):
    back = m.read_pump_command(m.deserialize(m.serialize(m.pump_command(t_s, mode, flow)), m.PUMP_COMMAND))
    assert back.mode == mode
    assert back.flow_ml_min == pytest.approx(flow if mode == "flow" else 0.0, abs=1e-12)


@pytest.mark.parametrize("mode, flow", [(7, 0.0), (1, math.nan), (1, math.inf)])
def test_an_invalid_pump_command_does_not_read(mode, flow):
    msg = m.pump_command(0.0, "flow", 1.0)
    msg.mode, msg.flow_rate = mode, flow
    with pytest.raises(MessageError):
        m.read_pump_command(msg)


def test_snap_event_from_the_plant_keeps_direction_unit_depth_and_pressure():
    class PlantSnap:  # the simulator's SnapEvent shape (interface fixed in COMMON.md)
        t_s, unit, delta_mm, direction, pressure_kpa = 12.5, 3, 4, "-", -30.5
    back = m.read_snap_event(m.snap_event_from_plant(PlantSnap(), group=1, pumped_volume_ml=2.5))
    assert (back.t_s, back.unit, back.group, back.direction) == (12.5, 3, 1, "-")
    assert back.delta_mm == pytest.approx(4) and back.pressure_kpa == pytest.approx(-30.5)
    assert back.pumped_volume_ml == pytest.approx(2.5)


def test_actuator_state_normalises_belief_and_labels_the_most_probable_state(library):
    from muaori_ros.model.actuator import Actuator
    from muaori_ros.model.design import parse_design
    actuator = Actuator(parse_design("[2//3;4//6]"), library)
    msg = m.actuator_state(1.0, actuator.diagram, "[2//3;4//6]", [1, 0, 3, 0], 5.0, 1.0, (0, 0, 48))
    assert msg.bits == 2 and msg.label == "s^{01}"
    assert np.allclose(msg.belief, [0.25, 0, 0.75, 0])
    assert msg.predicted_tip.z == pytest.approx(0.048)
    with pytest.raises(MessageError):
        m.actuator_state(1.0, actuator.diagram, "x", [1, 0], 0.0, 0.0, (0, 0, 0))


def test_a_planned_path_round_trips_its_waypoints(library):
    from muaori_ros.model.actuator import Actuator
    from muaori_ros.model.design import parse_design
    actuator = Actuator(parse_design("[2//3;4//6]"), library)
    path = plan_pressure_path(actuator.diagram, 0, 0.0, 2, 0.0)
    msg = m.pressure_path(2.0, path, actuator.diagram, "[2//3;4//6]", predicted_seconds=12.5)
    waypoints = m.read_waypoints(m.deserialize(m.serialize(msg), m.PRESSURE_PATH))
    assert [w.expected_state for w in waypoints] == [s.state_after for s in path.sweeps]
    assert [w.pressure_kpa for w in waypoints] == pytest.approx([s.setpoint_kpa for s in path.sweeps])
    assert msg.predicted_duration.sec == 12 and msg.predicted_duration.nanosec == 500_000_000


def test_a_target_with_a_nan_coordinate_is_refused():
    msg = m.point_stamped(0.0, "base", (1.0, 2.0, 3.0))
    assert m.read_point_stamped(msg)[0] == "base"
    msg.point.x = math.nan
    with pytest.raises(MessageError):
        m.read_point_stamped(msg)


@given(st.binary(max_size=64))
def test_arbitrary_bytes_never_crash_the_decoder(data):
    try:
        m.deserialize(data, m.PUMP_COMMAND)
    except MessageError:
        pass


def test_markers_drawn_again_in_place_are_the_markers_drawn_afresh():
    rng = np.random.default_rng(3)
    first, second = rng.normal(size=(5, 6, 3)) * 10, rng.normal(size=(5, 6, 3)) * 10
    path = [m.point_m(p) for p in rng.normal(size=(40, 3)) * 30]
    kept = m.actuator_markers(1.0, "muaori_base", first, (1.0, 2.0, 3.0), [(0.0, 0.0, 40.0)],
                              tip_path_points=path[:30])
    again = m.redraw_actuator_markers(kept, 2.5, "muaori_base", second, (4.0, 5.0, 6.0),
                                      [(0.0, 0.0, 40.0), (1.0, 1.0, 41.0)], tip_path_points=path)
    fresh = m.actuator_markers(2.5, "muaori_base", second, (4.0, 5.0, 6.0),
                               [(0.0, 0.0, 40.0), (1.0, 1.0, 41.0)], tip_path_points=path)
    assert again is kept and m.serialize(again) == m.serialize(fresh)
    assert [marker.ns for marker in again.markers] == ["caps", "tip", "targets", "tip_path"]
