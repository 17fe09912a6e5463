"""The ADC bridge line protocol and the reader's meaning, without a port."""
import pytest
from hypothesis import given, settings, strategies as st

from muaori_ros.drivers.asdx_bridge import (BridgeFormat, LineSplitter, PressureSensorReader,
                                            ZeroCalibration, encode_header, encode_sample,
                                            parse_header, parse_sample)
from muaori_ros.drivers.errors import ProtocolParseError, SensorDataError
from muaori_ros.drivers.serial_link import SerialLink
from muaori_ros.sensors.asdx import AsdxTransfer, status_word

ANALOG = BridgeFormat()
DIGITAL = BridgeFormat(format="digital14")


class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


@pytest.fixture
def reader():
    clock = Clock()
    r = PressureSensorReader(SerialLink("loop://"), clock=clock, stale_after_s=0.1)
    r.test_clock = clock
    yield r
    r.close()


@pytest.mark.parametrize("fmt", [ANALOG, DIGITAL, BridgeFormat(bits=16, vref_v=4.096, ratiometric=False,
                                                               rate_hz=860, checksum=False)])
def test_header_round_trips(fmt):
    assert parse_header(encode_header(fmt).decode()) == fmt


@pytest.mark.parametrize("line", [
    "#MUAORI-ADC v=1 format=analog bits=10 colour=red", "#MUAORI-ADC v=2 format=analog",
    "#MUAORI-ADC format=pwm", "#MUAORI-ADC bits=4", "#MUAORI-ADC vref_v=-5", "#ADC bits=10",
    "#MUAORI-ADC ratiometric=yes", "#MUAORI-ADC rate_hz=nan"])
def test_bad_headers_are_refused(line):
    with pytest.raises(ProtocolParseError):
        parse_header(line)


def test_samples_round_trip_with_checksum_and_wrap():
    assert parse_sample(encode_sample(ANALOG, 1234, 512).decode(), ANALOG).counts == 512
    assert parse_sample(encode_sample(ANALOG, 2**32 + 5, 1).decode(), ANALOG).t_ms == 5
    word = status_word(2, 8191)
    sample = parse_sample(encode_sample(DIGITAL, 10, word).decode(), DIGITAL)
    assert (sample.counts, sample.status) == (8191, "stale")


@pytest.mark.parametrize("line", ["1234,512*00", "1234,512", "1234;512*17", "x,512*00", "12,1024*00",
                                  "12,-5*00"])
def test_bad_samples_are_refused(line):
    with pytest.raises(ProtocolParseError):
        parse_sample(line, ANALOG)


def test_a_flipped_bit_fails_the_checksum():
    good = encode_sample(ANALOG, 1234, 612).decode().strip()
    bad = good.replace("612", "613")
    with pytest.raises(ProtocolParseError, match="checksum"):
        parse_sample(bad, ANALOG)


def test_ratiometric_zero_is_count_512_of_1024(reader):
    assert reader.raw_pressure_kpa(512, ANALOG) == pytest.approx(0.0, abs=1e-9)
    step = reader.raw_pressure_kpa(513, ANALOG) - reader.raw_pressure_kpa(512, ANALOG)
    assert step == pytest.approx(0.2525, abs=1e-3)  # about 0.25 kPa per count (HARDWARE.md)


def test_non_ratiometric_adc_uses_reference_and_supply(reader):
    fmt = BridgeFormat(bits=16, vref_v=4.096, supply_v=5.0, ratiometric=False)
    counts_at_zero = round(2.5 / 4.096 * 65536)
    assert reader.raw_pressure_kpa(counts_at_zero, fmt) == pytest.approx(0.0, abs=0.01)


def feed_lines(reader, fmt, values, t0=0, dt_s=0.01):
    samples = []
    reader.feed(encode_header(fmt), reader.test_clock.now)
    for i, value in enumerate(values):
        reader.test_clock.now += dt_s
        samples += reader.feed(encode_sample(fmt, t0 + int(i * dt_s * 1000), value))
    return samples


def test_valid_analog_samples_carry_pressure_with_variance(reader):
    samples = feed_lines(reader, ANALOG, [600, 602, 601, 603, 602])
    assert all(s.status == "valid" for s in samples)
    reading = reader.reading()
    expected = AsdxTransfer().pressure_from_fraction(602 / 1024)
    assert reading.valid and reading.pressure_kpa == pytest.approx(expected)
    assert reading.variance_kpa2 > reader.quantisation_variance_kpa2() > 0


@pytest.mark.parametrize("counts", [0, 50, 102, 922, 1000, 1023])
def test_saturated_analog_output_is_never_a_pressure(reader, counts):
    samples = feed_lines(reader, ANALOG, [counts])
    assert samples[0].status == "saturated" and samples[0].pressure_kpa is None
    assert not reader.reading().valid and reader.reading().pressure_kpa is None


@pytest.mark.parametrize("status, name", [(1, "command_mode"), (2, "stale"), (3, "fault")])
def test_digital_status_bits_other_than_valid_are_never_a_pressure(reader, status, name):
    samples = feed_lines(reader, DIGITAL, [status_word(status, 8192)])
    assert samples[0].status == name and reader.reading().pressure_kpa is None


def test_digital_counts_outside_band_are_saturated(reader):
    samples = feed_lines(reader, DIGITAL, [status_word(0, 1638), status_word(0, 14745), status_word(0, 8192)])
    assert [s.status for s in samples] == ["saturated", "saturated", "valid"]


def test_a_bridge_repeating_its_clock_is_stale(reader):
    reader.feed(encode_header(ANALOG))
    reader.feed(encode_sample(ANALOG, 100, 600))
    assert reader.feed(encode_sample(ANALOG, 100, 600))[0].status == "stale"
    assert not reader.reading().valid


def test_no_sample_for_stale_after_s_is_stale(reader):
    feed_lines(reader, ANALOG, [600, 601, 600])
    assert reader.reading().valid
    reader.test_clock.now += 0.2
    reading = reader.reading()
    assert not reading.valid and reading.status == "stale" and reading.pressure_kpa is None


def test_samples_before_any_header_are_not_interpreted(reader):
    assert reader.feed(encode_sample(ANALOG, 1, 600)) == []
    assert reader.counts["no_header"] == 1 and not reader.reading().valid


def test_zero_calibration_is_subtracted_and_stored(reader, tmp_path):
    calibration = ZeroCalibration(1.5, 0.01, 100, "2026-01-01T00:00:00Z")
    path = calibration.save(tmp_path / "cal" / "zero.json")
    reader.calibration = ZeroCalibration.load(path)
    feed_lines(reader, ANALOG, [512, 512, 513])
    raw = reader.raw_pressure_kpa(513, ANALOG)
    assert reader.reading().pressure_kpa == pytest.approx(raw - 1.5)
    assert reader.reading().variance_kpa2 >= 0.01


def test_unreadable_calibration_file_is_a_clear_error(tmp_path):
    (tmp_path / "zero.json").write_text('{"offset_kpa": "soon"}')
    with pytest.raises(SensorDataError, match="cannot read zero calibration"):
        ZeroCalibration.load(tmp_path / "zero.json")


def test_runaway_line_is_dropped_not_grown():
    splitter = LineSplitter(max_line=20)
    assert splitter.feed(b"x" * 100) == [] and splitter.dropped >= 1
    assert splitter.feed(b"\n1,2\n") == ["1,2"]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_reader_survives_arbitrary_bytes(data):
    reader = PressureSensorReader(SerialLink("loop://"), fmt=ANALOG)
    try:
        for sample in reader.feed(data):
            assert (sample.pressure_kpa is not None) == (sample.status == "valid")
        reading = reader.reading()
        assert reading.valid == (reading.pressure_kpa is not None)
    finally:
        reader.close()


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=60), st.sampled_from([ANALOG, DIGITAL, BridgeFormat(checksum=False)]))
def test_line_parsers_raise_only_parse_errors(line, fmt):
    for parse in (lambda l: parse_sample(l, fmt), parse_header):
        try:
            parse(line)
        except ProtocolParseError:
            pass
