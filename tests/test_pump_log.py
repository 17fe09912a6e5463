"""CSV pump logs: default and configured columns, bad rows reported and skipped."""
import pytest
from hypothesis import given, strategies as st

from muaori_ros.errors import LogError
from muaori_ros.io.pump_log import PumpLogColumns, parse_pump_log, read_pump_log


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
