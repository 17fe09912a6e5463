import numpy as np
import pytest

from muaori_ros.errors import SimulationError
from muaori_ros.sensors.asdx import AsdxTransfer
from sim_driver.sensor import SensorFaults, SensorModel


def test_noise_depends_on_the_sample_index_not_on_how_samples_are_batched():
    sensor = SensorModel(noise_kpa=0.2, seed=5)
    index = np.arange(10_000)
    all_at_once = sensor.read(index, index * 0.01, 10.0).pressure_kpa
    one_by_one = np.concatenate([sensor.read([i], [i * 0.01], 10.0).pressure_kpa
                                 for i in (0, 4095, 4096, 9999)])
    assert np.array_equal(all_at_once[[0, 4095, 4096, 9999]], one_by_one)
    assert all_at_once.std() == pytest.approx(0.2, rel=0.05)
    other_seed = SensorModel(noise_kpa=0.2, seed=6).read(index, index * 0.01, 10.0).pressure_kpa
    assert not np.array_equal(all_at_once, other_seed)


def test_digital_readings_are_quantised_to_counts():
    sensor = SensorModel(noise_kpa=0.0)
    p = np.linspace(-2.0, 2.0, 1001)
    readings = sensor.read(np.arange(p.size), 0.0, p)
    transfer = AsdxTransfer()
    assert np.array_equal(readings.pressure_kpa, transfer.pressure_from_counts(readings.raw))
    assert np.max(np.abs(readings.pressure_kpa - p)) <= transfer.kpa_per_count / 2 + 1e-12
    assert len(np.unique(readings.raw)) == pytest.approx(4.0 / transfer.kpa_per_count, abs=2)


def test_a_ten_bit_analog_adc_is_about_a_quarter_kpa_per_code():
    sensor = SensorModel(output="analog", adc_bits=10, noise_kpa=0.0)
    p = np.linspace(-5, 5, 2001)
    error = sensor.read(np.arange(p.size), 0.0, p).pressure_kpa - p
    assert 0.1 < np.max(np.abs(error)) <= 0.253 / 2 + 1e-9


def test_out_of_range_pressure_is_flagged_and_carries_no_number():
    sensor = SensorModel(noise_kpa=0.0)
    readings = sensor.read(np.arange(4), 0.0, [150.0, -150.0, 50.0, 103.5])
    assert list(readings.saturated) == [True, True, False, True]
    assert np.isnan(readings.pressure_kpa[[0, 1, 3]]).all()
    assert readings.pressure_kpa[2] == pytest.approx(50.0, abs=0.01)


def test_zero_offset_shifts_the_reading():
    readings = SensorModel(noise_kpa=0.0, zero_offset_kpa=1.5).read([0], 0.0, 10.0)
    assert readings.pressure_kpa[0] == pytest.approx(11.5, abs=0.01)


def test_dropout_and_stuck_output_windows():
    faults = SensorFaults(dropouts_s=((1.0, 2.0),), stuck_high_s=((3.0, 3.5),))
    sensor = SensorModel(noise_kpa=0.0, faults=faults)
    t = np.array([0.5, 1.5, 3.2, 4.0])
    readings = sensor.read(np.arange(4), t, 10.0)
    assert list(readings.dropped) == [False, True, False, False]
    assert list(readings.saturated) == [False, False, True, False]
    assert list(readings.valid) == [True, False, False, True]
    assert readings.raw[1] == -1


@pytest.mark.parametrize("bad", [dict(output="spi"), dict(noise_kpa=-1.0), dict(adc_bits=2),
                                 dict(zero_offset_kpa=float("nan")),
                                 dict(faults=SensorFaults(dropouts_s=((2.0, 1.0),)))])
def test_bad_sensor_settings_are_refused(bad):
    with pytest.raises(SimulationError):
        SensorModel(**bad)


@pytest.mark.parametrize("settings", [dict(), dict(output="analog", adc_bits=10),
                                      dict(output="analog", adc_bits=14, zero_offset_kpa=0.7)])
def test_one_sample_at_a_time_reads_exactly_what_a_batch_reads(settings):
    faults = SensorFaults(dropouts_s=((1.0, 2.0),), stuck_high_s=((3.0, 3.5),))
    sensor = SensorModel(noise_kpa=0.3, seed=2, faults=faults, **settings)
    index = np.arange(5000)
    t = index * 0.001
    # across the whole range, both rails, a NaN (a dead plant reads as a dropout)
    pressure = np.linspace(-130.0, 130.0, len(index))
    pressure[17] = np.nan
    batch = sensor.read(index, t, pressure)
    one = [sensor.read_one(int(i), float(ti), float(p)) for i, ti, p in zip(index, t, pressure)]
    assert np.array_equal(batch.pressure_kpa, [r[0] for r in one], equal_nan=True)
    assert list(batch.saturated) == [r[1] for r in one]
    assert list(batch.dropped) == [r[2] for r in one]
    assert batch.saturated.any() and batch.dropped.any() and batch.valid.any()
