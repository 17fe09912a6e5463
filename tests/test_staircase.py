"""Snaps and tube resistance on a coarse ADC (8-bit: 1 kPa a count, noise far below a count)."""
import numpy as np
import pytest

from muaori_ros.control.replay import replay
from muaori_ros.control.snap_detector import DetectorConfig, detect_snaps, estimate_lsb
from muaori_ros.control.staircase import StaircaseTracker
from muaori_ros.io.pump_log import PumpLog, PumpLogRow
from tests.sim_traces import THREE_GROUPS, simulate

LSB_KPA = 206.84 / 0.8 / 255      # an 8-bit converter over +-15 psi
GRID_OFFSET_KPA = 0.37            # its counts need not hold 0
SLOPE_KPA_PER_ML = 1.1
FLOW_ML_MIN = 10.0
PERIOD_S = 0.012


def quantise(p):
    return np.round((p - GRID_OFFSET_KPA) / LSB_KPA) * LSB_KPA + GRID_OFFSET_KPA


def cavity_pressure(t):
    return 2.0 + SLOPE_KPA_PER_ML * FLOW_ML_MIN / 60.0 * t


def staircase_sweep(seed, drops=(), noise_kpa=0.05, duration_s=120.0):
    """An inflation at 10 mL/min, dp/dV 1.1 kPa/mL (a count every 5.5 s), readings on an
    8-bit grid; each (t, kPa) of `drops` a snap (the pressure falls and stays down)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, PERIOD_S)
    p = cavity_pressure(t)
    for at, size in drops:
        p = p - np.where(t >= at, size, 0.0)
    reading = quantise(p + rng.normal(0.0, noise_kpa, len(t)))
    return t, np.round(FLOW_ML_MIN / 60.0 * t, 3), reading


def detector_config():
    return DetectorConfig(lsb_kpa=LSB_KPA)


def time_at(pressure_kpa):
    return (pressure_kpa - 2.0) / (SLOPE_KPA_PER_ML * FLOW_ML_MIN / 60.0)


def test_the_sweep_is_a_staircase_the_detector_sees_as_one():
    t, v, p = staircase_sweep(0)
    assert estimate_lsb(p) == pytest.approx(LSB_KPA, rel=1e-6)
    assert len(np.unique(p)) < 25


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_clean_staircase_has_no_snap(seed):
    t, v, p = staircase_sweep(seed)
    assert detect_snaps(t, v, p, detector_config()) == []


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_drop_of_one_count_and_a_bit_is_a_snap_at_its_time_and_pressure(seed):
    # 1.3 kPa: one or two counts, below the 1.5 counts the window test asks of a staircase.
    boundary = 12 * LSB_KPA + GRID_OFFSET_KPA + 0.5 * LSB_KPA
    at = time_at(boundary + 0.6)          # mid-dwell: the fall crosses one boundary
    t, v, p = staircase_sweep(seed, [(at, 1.3)])
    events = detect_snaps(t, v, p, detector_config())
    assert [e.direction for e in events] == ["+"]
    assert abs(events[0].t_s - at) < 0.3 and events[0].earliest_t_s is None
    # The staircase knows the pressure to far better than its count.
    assert events[0].pressure_before_kpa == pytest.approx(cavity_pressure(at), abs=0.15)


@pytest.mark.parametrize("seed", [1, 2])
def test_a_drop_that_crosses_no_count_is_reported_without_a_time(seed):
    boundary = 12 * LSB_KPA + GRID_OFFSET_KPA + 0.5 * LSB_KPA
    at = time_at(boundary + 0.75)         # a 0.5 kPa fall stays above the boundary
    t, v, p = staircase_sweep(seed, [(at, 0.5)])
    events = detect_snaps(t, v, p, detector_config())
    assert [e.direction for e in events] == ["+"]
    event = events[0]
    assert event.earliest_t_s is not None and event.earliest_t_s <= at <= event.t_s
    assert event.t_s - event.earliest_t_s < 2.5 * LSB_KPA / (SLOPE_KPA_PER_ML * FLOW_ML_MIN / 60.0)


def test_noise_across_counts_leaves_no_staircase_to_read():
    def tracker_after(noise_kpa):
        t, v, p = staircase_sweep(4, noise_kpa=noise_kpa)
        tracker = StaircaseTracker(LSB_KPA, +1)
        for k, (vk, pk) in enumerate(zip(v, p)):
            tracker.push(k, t[k], vk, pk)
        return tracker

    calm = tracker_after(0.05)
    assert calm.dwell_ml == pytest.approx(LSB_KPA / SLOPE_KPA_PER_ML, rel=0.1)
    assert tracker_after(0.3 * LSB_KPA).dwell_ml is None


@pytest.fixture(scope="module")
def eight_bit_sweep():
    trace = simulate(THREE_GROUPS, seed=3, noise_kpa=0.05, adc_bits=8, rate_changes=False)
    rows = [PumpLogRow(*r) for r in zip(trace.t_s.tolist(), np.round(trace.volume_ml, 3).tolist(),
                                        trace.pressure_kpa.tolist())]
    return trace, replay(trace.actuator, PumpLog(rows, origin="8-bit simulation"))


def test_a_coarse_adcs_tube_resistance_comes_from_its_reversals(eight_bit_sweep):
    trace, result = eight_bit_sweep
    assert result.tube.method == "reversals"
    assert result.config.tube_resistance_kpa_per_ml_min == pytest.approx(
        trace.resistance_kpa_per_ml_min, rel=0.05)


def test_every_snap_of_an_eight_bit_sweep_is_found_and_nothing_else(eight_bit_sweep):
    trace, result = eight_bit_sweep
    found = [(e.snap.t_s, e.snap.direction) for e in result.estimator.events]
    assert len(found) == len(trace.snaps)
    for snap, (t, direction) in zip(trace.snaps, found):
        assert direction == snap.direction and abs(t - snap.t_s) < 0.3
