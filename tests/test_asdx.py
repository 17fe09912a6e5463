import pytest
from hypothesis import given
from hypothesis import strategies as st

from muaori_ros.sensors.asdx import (COUNTS_MAX, COUNTS_MIN, PSI_KPA, AsdxTransfer, SensorError,
                                     split_status_word, status_word)

PART = AsdxTransfer()   # ASDXRRX015PDAA5: +-15 psi, 5 V


def test_datasheet_points_of_the_fifteen_psi_part():
    assert PART.pmax_kpa == pytest.approx(103.421, abs=1e-3)
    assert PART.voltage([-15 * PSI_KPA, 0.0, 15 * PSI_KPA]) == pytest.approx([0.5, 2.5, 4.5])
    assert PART.counts([PART.pmin_kpa, PART.pmax_kpa]) == pytest.approx([1638, 14745])
    assert 1000 * (PART.voltage(1.0) - PART.voltage(0.0)) == pytest.approx(19.34, abs=0.01)


@given(st.floats(-103.4, 103.4))
def test_pressure_survives_both_round_trips(p):
    assert PART.pressure_from_fraction(PART.fraction(p)) == pytest.approx(p, abs=1e-9)
    assert PART.pressure_from_counts(PART.counts(p)) == pytest.approx(p, abs=1e-9)
    assert PART.pressure_from_voltage(PART.voltage(p)) == pytest.approx(p, abs=1e-9)


def test_outputs_at_or_beyond_the_band_edges_are_saturated():
    assert list(PART.fraction_saturated([0.05, 0.1, 0.1001, 0.5, 0.8999, 0.9, 0.97])) == [
        True, True, False, False, False, True, True]
    assert list(PART.counts_saturated([COUNTS_MIN, COUNTS_MIN + 1, COUNTS_MAX - 1, COUNTS_MAX])) == [
        True, False, False, True]
    assert list(PART.in_range([-104.0, 0.0, 104.0])) == [False, True, False]


def test_gauge_part_and_other_supply():
    gauge = AsdxTransfer.from_psi(5.0, differential=False, supply_v=3.3)
    assert gauge.pmin_kpa == 0.0 and gauge.voltage(0.0) == pytest.approx(0.33)


@given(st.integers(0, 3), st.integers(0, (1 << 14) - 1))
def test_status_word_splits_back_into_status_and_counts(status, counts):
    assert split_status_word(status_word(status, counts)) == (status, counts)


@pytest.mark.parametrize("bad", [dict(pmin_kpa=10.0, pmax_kpa=-10.0), dict(supply_v=0.0),
                                 dict(pmax_kpa=float("nan"))])
def test_a_bad_part_is_refused(bad):
    with pytest.raises(SensorError):
        AsdxTransfer(**bad)


def test_a_word_out_of_range_is_refused():
    with pytest.raises(SensorError, match="expected 0..65535"):
        split_status_word(1 << 16)
