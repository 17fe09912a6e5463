"""The pressure reader against the ADC bridge twin, byte level and over real PTYs alike,
with the pump twin on the same plant: what the pump pumps is what the sensor sees."""
import time

import pytest

from muaori_ros.drivers.asdx_bridge import open_sensor
from muaori_ros.drivers.errors import SensorDataError
from muaori_ros.drivers.harvard_pump import open_pump
from sim_driver.pump_twin import UltraPumpTwin
from sim_driver.sensor import SensorModel
from sim_driver.sensor_twin import AdcBridgeTwin, WireSensorFaults
from tests.twin_rig import SETTLE_S, TIMEOUT_S, TRANSPORTS, make_plant, port_for, within

pytestmark = pytest.mark.parametrize("transport", TRANSPORTS)


@pytest.fixture
def bench(request):
    opened = []

    def make(transport, output="analog", noise_kpa=0.05, zero_offset_kpa=0.0, **twin_options):
        plant = make_plant()
        model = SensorModel(output=output, noise_kpa=noise_kpa, zero_offset_kpa=zero_offset_kpa)
        twin = AdcBridgeTwin(plant, model, **twin_options)
        ctx = port_for(twin, transport)
        port, _ = ctx.__enter__()
        reader = open_sensor(port, stale_after_s=STALE_AFTER_S)
        opened.append((reader, ctx))
        return plant, twin, reader
    yield make
    for reader, ctx in opened:
        reader.close()
        ctx.__exit__(None, None, None)


# The twin streams in real time from a thread: on a loaded machine its samples can be late by
# more than the reader's 0.1 s default, which these tests are not about (the age rule itself
# is tested on a fake clock in test_asdx_bridge.py).
STALE_AFTER_S = 0.5


def settle(reader, seconds=0.15):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        reader.poll(wait_s=0.02)
    return reader.reading()


def test_zero_calibration_removes_the_sensor_offset(transport, bench):
    plant, twin, reader = bench(transport, zero_offset_kpa=1.2)
    calibration = within(5, reader.calibrate_zero, 30)
    assert calibration.offset_kpa == pytest.approx(1.2, abs=0.3)  # quantisation 0.25 kPa/count
    reading = settle(reader)
    assert reading.valid and reading.pressure_kpa == pytest.approx(0.0, abs=0.4)


def test_calibration_refuses_a_line_under_pressure(transport, bench):
    plant, twin, reader = bench(transport, faults=WireSensorFaults(force_pressure_kpa=20.0))
    with pytest.raises(SensorDataError, match="open to atmosphere"):
        within(5, reader.calibrate_zero, 20)


def test_pumped_pressure_is_what_the_sensor_reads(transport, bench):
    plant, twin, reader = bench(transport, noise_kpa=0.02)
    pump_twin = UltraPumpTwin(plant)
    with port_for(pump_twin, transport) as (pump_port, _):
        with open_pump(pump_port, "ultra", timeout_s=TIMEOUT_S, settle_s=SETTLE_S) as pump:
            before = settle(reader)
            assert before.valid and before.pressure_kpa == pytest.approx(0.0, abs=0.4)
            pump.set_infuse_rate(10.0)
            pump.infuse()
            time.sleep(0.2)
            pump.stop()
            reading = settle(reader)
            assert reading.valid
            assert reading.pressure_kpa == pytest.approx(plant.plant.sensor_pressure_kpa, abs=0.6)
            assert reading.pressure_kpa - before.pressure_kpa > 0.3
            assert pump.volumes().infused_ml > 0.3


def test_digital_bridge_reads_pressure(transport, bench):
    plant, twin, reader = bench(transport, "digital",
                                faults=WireSensorFaults(force_pressure_kpa=30.0))
    reading = settle(reader)
    assert reading.valid and reading.pressure_kpa == pytest.approx(30.0, abs=0.2)
    assert reader.fmt.format == "digital14"


@pytest.mark.parametrize("pressure_kpa", [110.0, -120.0])
def test_saturated_sensor_is_never_a_pressure(transport, bench, pressure_kpa):
    plant, twin, reader = bench(transport, faults=WireSensorFaults(force_pressure_kpa=pressure_kpa))
    reading = settle(reader)
    assert not reading.valid and reading.status == "saturated" and reading.pressure_kpa is None


@pytest.mark.parametrize("fault, status", [({"stream_stopped": True}, "stale"),
                                           ({"frozen": True}, "stale")])
def test_stopped_or_frozen_bridge_is_stale(transport, bench, fault, status):
    plant, twin, reader = bench(transport)
    assert settle(reader).valid
    for key, value in fault.items():
        setattr(twin.faults, key, value)
    reading = settle(reader, STALE_AFTER_S + 0.3)
    assert not reading.valid and reading.status == status and reading.pressure_kpa is None


@pytest.mark.parametrize("status_bits, status", [(2, "stale"), (3, "fault"), (1, "command_mode")])
def test_digital_status_faults_are_never_a_pressure(transport, bench, status_bits, status):
    plant, twin, reader = bench(transport, "digital",
                                faults=WireSensorFaults(digital_status=status_bits))
    reading = settle(reader)
    assert not reading.valid and reading.status == status


def test_line_noise_is_dropped_and_never_read_as_pressure(transport, bench):
    plant, twin, reader = bench(transport, noise_kpa=0.0,
                                faults=WireSensorFaults(garble_probability=0.3, force_pressure_kpa=10.0))
    values = []
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        values += [s.pressure_kpa for s in reader.poll(wait_s=0.02) if s.status == "valid"]
    assert twin.garbled_lines > 0 and reader.counts["parse_errors"] > 0
    assert values and all(abs(v - 10.0) < 0.3 for v in values)
