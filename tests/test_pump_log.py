"""CSV pump logs: default and configured columns, bad rows reported and skipped."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from muaori_ros.errors import LogError
from muaori_ros.io.pump_log import PumpLogColumns, parse_pump_log, read_pump_log, write_pump_log

HEADER = "t_s,volume_ml,pressure_kpa\n"


def test_default_columns_read_in_the_models_units(tmp_path):
    (tmp_path / "log.csv").write_text("t_s,volume_ml,pressure_kpa\n0,0,0\n0.5,0.1,2.5\n1.0,0.2,5\n")
    log = read_pump_log(tmp_path / "log.csv")
    assert [(r.t_s, r.volume_ml, r.pressure_kpa) for r in log.rows] == [(0, 0, 0), (0.5, 0.1, 2.5), (1, 0.2, 5)]
    assert log.skipped == [] and log.duration_s == 1.0


def test_other_column_names_and_units_are_converted():
    text = "time_ms;vol_ul;p_psi;extra\n0;0;0;x\n1000;500;1;y\n".replace(";", ",")
    columns = PumpLogColumns("time_ms", "vol_ul", "p_psi", "ms", "ul", "psi")
    row = parse_pump_log(text, columns).rows[1]
    assert (row.t_s, row.volume_ml) == (1.0, 0.5)
    assert row.pressure_kpa == pytest.approx(6.894757)


def test_bad_rows_are_reported_with_their_line_and_the_rest_kept():
    text = ("# lab log\nt_s,volume_ml,pressure_kpa\n0,0,0\n1,0.1,1\n1,0.1,1\n0.5,0,0\n"
            "2,nan,2\n3,x,3\n4,0.4\n5,0.5,5\n6,0.6,6\n7,0.7")
    log = parse_pump_log(text)
    assert [r.t_s for r in log.rows] == [0, 1, 5, 6]
    reasons = dict(log.skipped)
    assert "duplicated" in reasons[5] and "out-of-order" in reasons[6]
    assert "NaN" in reasons[7] and "not a number" in reasons[8]
    assert "2 fields" in reasons[9] and reasons[12] == "truncated last line"


@pytest.mark.parametrize("text, match", [
    ("", "no header"),
    ("a,b,c\n1,2,3\n", "missing column"),
    ("t_s,volume_ml,pressure_kpa\nx,y,z\n", "no usable row"),
])
def test_a_log_with_nothing_usable_is_an_error(text, match):
    with pytest.raises(LogError, match=match):
        parse_pump_log(text)


def test_an_unknown_unit_is_refused():
    with pytest.raises(LogError, match="pressure unit"):
        PumpLogColumns(pressure_unit="atm")


def test_a_missing_file_is_an_error(tmp_path):
    with pytest.raises(LogError, match="cannot read"):
        read_pump_log(tmp_path / "none.csv")


@given(st.text(max_size=300))
def test_any_text_gives_rows_or_a_log_error_never_a_crash(text):
    try:
        log = parse_pump_log("t_s,volume_ml,pressure_kpa\n" + text)
    except LogError:
        return
    times = [r.t_s for r in log.rows]
    assert times == sorted(set(times))




def test_written_log_reads_back_exactly(tmp_path):
    t = np.linspace(0, 1, 11)
    v, p = 0.1 * t + 1e-9, np.sin(t) * 30
    log = read_pump_log(write_pump_log(tmp_path / "a.csv", t, v, p))
    assert np.array_equal(log.t_s, t) and np.array_equal(log.volume_ml, v)
    assert np.array_equal(log.pressure_kpa, p) and log.problems == []


@pytest.mark.parametrize("bad_line, kind", [
    ("0.3,nan,1.0", "non_finite"),
    ("0.3,0.3,inf", "non_finite"),
    ("0.2,0.2,2.0", "duplicate"),
    ("0.1,0.1,1.0", "out_of_order"),
    ("0.3,0.3", "malformed"),
    ("0.3,abc,1.0", "malformed"),
])
def test_a_bad_row_is_reported_with_its_line_and_skipped(bad_line, kind):
    text = HEADER + "0.0,0.0,0.0\n0.1,0.1,1.0\n0.2,0.2,2.0\n" + bad_line + "\n0.4,0.4,4.0\n"
    log = parse_pump_log(text)
    assert log.t_s.tolist() == [0.0, 0.1, 0.2, 0.4]
    assert [(p.line, p.kind) for p in log.problems] == [(5, kind)]
    assert "line 5" in log.problems[0].message and log.skipped[0][0] == 5


def test_a_duplicate_with_other_values_says_so():
    log = parse_pump_log(HEADER + "0.0,0,0\n0.1,1,1\n0.1,1,9\n0.2,2,2\n")
    assert log.problems[0].kind == "duplicate" and "different values" in log.problems[0].message
    assert log.pressure_kpa.tolist() == [0.0, 1.0, 2.0]


def test_a_last_line_without_newline_is_dropped_even_if_it_parses():
    log = parse_pump_log(HEADER + "0.0,0,0\n0.1,1,1\n0.2,2,2.7")
    assert log.t_s.tolist() == [0.0, 0.1]
    assert [p.kind for p in log.problems] == ["truncated"]


def test_a_gap_is_reported_and_its_samples_kept():
    rows = "".join(f"{t / 10},{t},{t}\n" for t in range(10)) + "5.0,10,10\n5.1,11,11\n"
    log = parse_pump_log(HEADER + rows)
    assert len(log) == 12 and log.skipped_rows == 0
    assert log.gaps == [(0.9, 5.0)] and log.problems[0].kind == "gap"


def test_extra_columns_and_comments_are_ignored_and_columns_can_be_renamed():
    text = "# rig 3\ntime,p,vol,note\n0,1.5,0.0,a\n1,2.5,0.1,b\n"
    log = parse_pump_log(text, PumpLogColumns("time", "vol", "p"))
    assert log.pressure_kpa.tolist() == [1.5, 2.5] and log.volume_ml.tolist() == [0.0, 0.1]


def test_the_simulators_csv_names_are_understood():
    log = parse_pump_log("t_s,pumped_volume_ml,sensor_pressure_kpa,cavity_pressure_kpa,unit_states\n"
                         "0,0,0.5,0.4,000\n0.01,0.1,0.6,0.5,000\n")
    assert log.pressure_kpa.tolist() == [0.5, 0.6]


rows = st.lists(st.tuples(st.sampled_from(["ok", "nan", "dup", "back", "short", "junk"]),
                          st.floats(0.001, 1.0), st.floats(-50, 50)), min_size=1, max_size=60)


@settings(max_examples=200, deadline=None)
@given(rows, st.booleans())
def test_any_mix_of_bad_rows_keeps_exactly_the_good_ones_in_order(spec, cut_tail):
    lines, expected, t, last_good_t = [], [], 0.0, -math.inf
    for kind, dt, p in spec:
        if kind == "ok":
            t += dt
            lines.append(f"{t!r},{t!r},{p!r}")
            expected.append((t, p))
            last_good_t = t
        elif kind == "nan":
            lines.append(f"{t + dt!r},nan,{p!r}")
        elif kind == "dup" and expected:
            lines.append(f"{last_good_t!r},1,{p!r}")
        elif kind == "back" and expected:
            lines.append(f"{last_good_t - dt!r},1,{p!r}")
        elif kind == "short":
            lines.append(f"{t + dt!r},1")
        else:
            lines.append("x,y,z")
    text = HEADER + "\n".join(lines) + ("" if cut_tail else "\n")
    if cut_tail and lines and spec[-1][0] == "ok" and len(expected) >= 1:
        expected = expected[:-1]
    if not expected:
        with pytest.raises(LogError):
            parse_pump_log(text)
        return
    log = parse_pump_log(text)
    assert list(zip(log.t_s.tolist(), log.pressure_kpa.tolist())) == expected
    assert np.all(np.diff(log.t_s) > 0) and np.all(np.isfinite(log.pressure_kpa))
    skipped = len([line for line in lines]) - len(expected)
    assert log.skipped_rows == skipped


@pytest.mark.parametrize("state, flow, expected", [
    ("infusing", 12.0, 2.0 + 12.0 / 60.0 * 0.5),   # carried forward at the flow
    ("withdrawing", -6.0, 2.0 - 6.0 / 60.0 * 0.5),
    ("safety_stop", 12.0, 2.0),                     # a stopped pump displaces nothing
    ("idle", 12.0, 2.0),
])
def test_the_pumped_volume_is_carried_forward_from_the_last_status(state, flow, expected):
    from muaori_ros.io.messages import PumpStatus
    from muaori_ros.io.pump_log import pumped_volume_at
    status = PumpStatus(t_s=10.0, state=state, flow_ml_min=flow, pumped_volume_ml=2.0,
                        syringe_remaining_ml=50.0, fault="")
    assert pumped_volume_at(status, 10.5) == pytest.approx(expected, abs=1e-12)


def _status(t, state, flow, volume):
    from muaori_ros.io.messages import PumpStatus
    return PumpStatus(t_s=t, state=state, flow_ml_min=flow, pumped_volume_ml=volume,
                      syringe_remaining_ml=50.0, fault="")


def test_a_status_sent_on_a_stop_with_its_previous_polls_volume_does_not_make_a_flow_spike():
    # What the simulated pump sends: at the stop (t = 1.1) an idle status still carrying the
    # volume of the 1.0 poll; the 1.2 status shows the 0.1 s run that really happened.
    from muaori_ros.io.pump_log import PumpVolumeTrack
    rate = 6.0 / 60.0   # mL/s
    track = PumpVolumeTrack([_status(1.0, "infusing", 6.0, 1.0), _status(1.1, "idle", 0.0, 1.0),
                             _status(1.2, "idle", 0.0, 1.0 + 0.1 * rate)], stop_times_s=[1.1])
    volumes = [track.volume_ml(t) for t in (1.05, 1.1, 1.15, 1.2)]
    assert volumes == pytest.approx([1.0 + 0.05 * rate] + [1.0 + 0.1 * rate] * 3, abs=1e-12)


def test_the_volume_is_not_carried_forward_past_a_commanded_stop_between_statuses():
    from muaori_ros.io.pump_log import PumpVolumeTrack
    track = PumpVolumeTrack([_status(0.0, "infusing", 6.0, 0.0), _status(1.0, "idle", 0.0, 0.03)],
                            stop_times_s=[0.3])
    assert track.volume_ml(0.2) == pytest.approx(0.02, abs=1e-12)
    assert track.volume_ml(0.6) == pytest.approx(0.03, abs=1e-12)   # stopped at 0.3 s
    assert track.volume_ml(1.0) == pytest.approx(0.03, abs=1e-12)


def test_a_rate_change_status_with_a_stale_volume_is_anchored_to_the_next_status():
    from muaori_ros.io.pump_log import PumpVolumeTrack
    # Reversal at 2.0: the withdrawing status reports the 1.9 volume (0.5); really 0.51.
    track = PumpVolumeTrack([_status(1.9, "infusing", 6.0, 0.5), _status(2.0, "withdrawing", -6.0, 0.5),
                             _status(2.1, "withdrawing", -6.0, 0.5)])
    assert [track.volume_ml(t) for t in (2.0, 2.05, 2.1)] == pytest.approx([0.51, 0.505, 0.5])


def test_a_run_of_rate_changes_acknowledged_with_the_last_polls_volume_is_anchored_from_the_poll():
    # A sequencer changes the rate every 0.05 s; each change is acknowledged with the volume
    # of the last 0.1 s poll. The true volume grows at each status's rate throughout.
    from muaori_ros.io.pump_log import PumpVolumeTrack
    flows = [10.0, 9.0, 8.0, 7.0, 6.0]
    times = [0.0, 0.05, 0.1, 0.15, 0.2]
    true = [0.0]
    for k in range(1, len(times)):
        true.append(true[-1] + flows[k - 1] / 60.0 * 0.05)
    statuses = [_status(0.0, "infusing", 10.0, 0.0),
                _status(0.05, "infusing", 9.0, 0.0),           # ack: volume of the 0.0 poll
                _status(0.1, "infusing", 9.0, true[2]),        # poll
                _status(0.1, "infusing", 8.0, true[2]),        # ack at the poll's time
                _status(0.15, "infusing", 7.0, true[2]),       # ack: stale
                _status(0.2, "infusing", 7.0, true[4])]        # poll
    track = PumpVolumeTrack(statuses)
    assert [track.volume_ml(t) for t in times] == pytest.approx(true, abs=1e-12)


def test_a_run_starts_at_the_flow_command_its_late_status_answers():
    # A serial driver's status reports the start 0.1 s after the command (the pump ran from
    # the command: the status's volume says so): the rate steps at the command, not the stamp.
    from muaori_ros.io.pump_log import PumpVolumeTrack
    rate = 20.0 / 60.0
    statuses = [_status(0.0, "idle", 0.0, 1.0), _status(1.1, "infusing", 20.0, 1.0 + 0.1 * rate),
                _status(1.2, "infusing", 20.0, 1.0 + 0.2 * rate)]
    track = PumpVolumeTrack(statuses, flow_commands=[(1.0, 20.0)])
    assert [track.volume_ml(t) for t in (0.95, 1.0, 1.05, 1.1, 1.2)] == pytest.approx(
        [1.0, 1.0, 1.0 + 0.05 * rate, 1.0 + 0.1 * rate, 1.0 + 0.2 * rate], abs=1e-12)
    assert track.mean_flow_ml_min(0.9, 1.0) == 0.0
    assert track.mean_flow_ml_min(1.0, 1.1) == pytest.approx(20.0)
    assert track.mean_flow_ml_min(0.95, 1.05) == pytest.approx(10.0)
    # a command the status does not answer (another rate) moves nothing before the status
    other = PumpVolumeTrack(statuses, flow_commands=[(1.0, 5.0)])
    assert other.volume_ml(1.05) == 1.0 and other.mean_flow_ml_min(1.0, 1.09) == 0.0


def test_bag_readings_before_the_first_pump_status_are_counted_apart_and_not_warned_about(
        tmp_path, caplog):
    import logging
    from muaori_ros.io import messages as m, topics
    from muaori_ros.io.bag import BagRecorder
    from muaori_ros.io.pump_log import read_pump_bag
    recorder = BagRecorder(tmp_path / "bag")
    recorder.write(topics.PRESSURE, 50_000_000, m.serialize(m.gauge_pressure(0.05, 0.1), m.GAUGE_PRESSURE))
    recorder.write(topics.PUMP_STATUS, 100_000_000,
                   m.serialize(m.pump_status(0.1, "idle", 0.0, 0.0), m.PUMP_STATUS))
    for k in range(2, 6):
        recorder.write(topics.PRESSURE, k * 50_000_000,
                       m.serialize(m.gauge_pressure(0.05 * k, 0.2), m.GAUGE_PRESSURE))
    recorder.close()
    with caplog.at_level(logging.DEBUG, logger="muaori_ros.io.pump_log"):
        pump_log = read_pump_bag(tmp_path / "bag")
    assert (len(pump_log), pump_log.skipped_rows, pump_log.before_first_status) == (4, 0, 1)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert any("before any pump status" in r.getMessage() for r in caplog.records)
