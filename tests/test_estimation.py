"""The estimator on short logs from two unlike generators: snaps found where they happened,
nothing where the readings' model explains them, log problems named with their spans."""
import math
from dataclasses import replace

import numpy as np
import pytest

from muaori_ros.estimation.detector import DetectorConfig, SnapDetector
from muaori_ros.estimation.readings import NoiseScales, interval_log_likelihood_ratio
from tests.estimation_logs import (GENERATORS, Leg, clipped, replayed, short_log,
                                   with_gap)

ONE_SNAP = [Leg(30.0, 22.0), Leg(-30.0, 10.0)]      # past Delta 2's p+ (17.5 kPa) and back
PLAIN = "[K//;K//]"                                  # no thresholds: nothing may snap
PLAIN_PROGRAM = [Leg(3.0, 3.0), Leg(10.0, 8.0), Leg(0.0, duration_s=3.0), Leg(20.0, 15.0),
                 Leg(-20.0, 5.0), Leg(-3.0, 0.0)]


@pytest.mark.parametrize("generator", GENERATORS)
def test_a_snap_is_found_where_it_happened_at_the_cavity_pressure_it_happened(generator):
    actuator, log = short_log("paper_2unit", ONE_SNAP, generator, seed=1)
    (truth,) = log.snaps
    events = replayed(actuator, log).estimator.events
    assert len(events) == 1
    snap = events[0].snap
    assert snap.direction == "+" and events[0].attribution.delta_mm == 2
    assert abs(snap.t_s - truth.t_s) < 0.1
    assert snap.pressure_before_kpa == pytest.approx(truth.let_go_kpa, abs=0.3)
    assert snap.confidence > 0.9 and snap.earliest_t_s is None


@pytest.mark.parametrize("generator", GENERATORS)
def test_starts_stops_reversals_and_rate_changes_are_no_snaps(generator):
    actuator, log = short_log(PLAIN, PLAIN_PROGRAM, generator, seed=2, hz=60.0)
    result = replayed(actuator, log)
    assert result.estimator.events == []
    assert result.estimator.problems == []


def test_one_count_staircase_steps_are_no_snaps_on_a_coarse_adc():
    # 8 bits: 1 kPa a count, 0.02 kPa of noise inside it: the readings are a staircase.
    actuator, log = short_log(PLAIN, PLAIN_PROGRAM, "sweep", seed=3, adc_bits=8, noise_kpa=0.02)
    assert len(np.unique(np.round(np.diff(log.pressure_kpa), 6))) <= 5
    assert replayed(actuator, log).estimator.events == []


def test_the_interval_likelihood_tells_a_staircase_crossing_from_a_drop_of_one_count():
    lsb, sigma = 1.0, 0.05
    volume = np.linspace(0.0, 6.0, 600)
    line = 10.2 + volume                     # crosses six counts, no snap
    staircase = np.round(line / lsb) * lsb
    ratio, _ = interval_log_likelihood_ratio(volume, staircase, np.zeros(600), 300, lsb, sigma, 0.0)
    dropped = np.round((line - 1.0 * (np.arange(600) >= 300)) / lsb) * lsb
    ratio_drop, step = interval_log_likelihood_ratio(volume, dropped, np.zeros(600), 300, lsb, sigma, 0.0)
    assert ratio < 9.0 < 100.0 < ratio_drop
    assert step == pytest.approx(-1.0, abs=0.1)


def test_the_noise_is_measured_at_the_scale_a_window_averages_over():
    # White noise through a first-order filter of 4 samples: second differences of single
    # samples see a fraction of what a window's mean carries.
    rng = np.random.default_rng(0)
    a = math.exp(-1 / 4.0)
    x, y = rng.normal(0, 0.1, 20000), np.zeros(20000)
    for k in range(1, 20000):
        y[k] = a * y[k - 1] + (1 - a) * x[k]
    scales = NoiseScales()
    for value in y:
        scales.push(float(value))
    sigmas = scales.sigmas()
    assert sigmas[0] < 0.04
    assert sigmas[-1] == pytest.approx(0.1, rel=0.25)      # the filter's DC gain is 1


def test_the_threshold_follows_the_false_alarm_rate_and_a_marginal_event_is_not_sure():
    thresholds = []
    for rate in (0.01, 0.1, 1.0):
        detector = SnapDetector(DetectorConfig(false_alarms_per_hour=rate))
        detector._period = 0.01
        thresholds.append(detector.threshold_z())
    assert thresholds[0] > thresholds[1] > thresholds[2] > 3.0
    detector = SnapDetector(DetectorConfig())
    detector._period = 0.01
    h = detector.threshold_z()
    assert detector.confidence(h) < 0.9
    assert detector.confidence(h - 1.0) < detector.confidence(h) < detector.confidence(h + 1.0)
    assert detector.confidence(h + 3.0) > 0.99
    with pytest.raises(ValueError, match="false_alarms_per_hour"):
        DetectorConfig(false_alarms_per_hour=0.0)


@pytest.mark.parametrize("generator", GENERATORS)
def test_a_clipped_sensor_is_named_and_the_snap_behind_its_rail_is_unobserved(generator):
    # The sensor clips at 30 kPa; Delta 4 (35 kPa) snaps behind the rail.
    actuator, log = short_log("paper_2unit", [Leg(30.0, 40.0), Leg(-30.0, 10.0)], generator, seed=4)
    log = clipped(log, 30.0, 12)
    result = replayed(actuator, log)
    estimator = result.estimator
    saturated = [p for p in estimator.problems if p.kind == "saturated"]
    behind = [s for s in log.snaps if s.delta_mm == 4]
    assert any(p.start_s < behind[0].t_s < p.end_s for p in saturated)
    timed = [e for e in estimator.events if e.snap.earliest_t_s is None]
    assert [e.attribution.delta_mm for e in timed] == [2]
    (unobserved,) = [e for e in estimator.events if not e.observed]
    assert unobserved.attribution.delta_mm == 4
    assert unobserved.snap.earliest_t_s <= behind[0].t_s <= unobserved.snap.t_s
    assert result.thresholds[4]["plus"].n == 0      # kept out of calibration


@pytest.mark.parametrize("generator", GENERATORS)
def test_a_unit_that_never_snaps_is_no_event_and_its_state_is_left_open(generator):
    # Delta 4 broken: the sweep goes 5 kPa past its p+ (35 kPa) in readings that show it
    # and hold no step. The belief may weigh a missed snap, but no event says it happened.
    actuator, log = short_log("paper_2unit", [Leg(30.0, 40.0), Leg(-30.0, 10.0)], generator,
                              seed=5, broken_delta_mm=4)
    assert log.snaps and all(s.delta_mm == 2 for s in log.snaps)
    estimator = replayed(actuator, log).estimator
    assert [e.attribution.delta_mm for e in estimator.events] == [2] * len(log.snaps)
    assert all(e.observed for e in estimator.events)
    assert max(estimator.belief.projected_state_probabilities()) < 0.9


@pytest.mark.parametrize("generator, seed, gap_s, adc_bits, hz", [
    ("sweep", 5, 10.0, 12, 50.0),      # the step across the gap is found by the test
    ("rig", 1, 30.0, 10, 34.0),        # it is not (5 mL unseen, a 10-bit staircase): the
])                                     # belief holds it snapped where the gap hid its threshold
def test_a_snap_in_a_gap_has_the_gap_as_its_interval_and_no_threshold(generator, seed, gap_s,
                                                                      adc_bits, hz):
    actuator, log = short_log("paper_2unit", [Leg(30.0 if gap_s < 30 else 10.0, 40.0), Leg(-30.0, 10.0)],
                              generator, seed=seed, adc_bits=adc_bits, hz=hz)
    log = with_gap(log, gap_s, np.random.default_rng(0))
    start, end = log.info["gap"]
    result = replayed(actuator, log)
    (gap,) = [p for p in result.estimator.problems if p.kind == "gap"]
    in_gap = [e for e in result.estimator.events if e.snap.earliest_t_s is not None]
    assert len(in_gap) == 1 and in_gap[0].attribution.delta_mm == 4
    assert in_gap[0].snap.earliest_t_s <= start + 0.1 and in_gap[0].snap.t_s >= end - 0.1
    assert not in_gap[0].snap.pressure_observed
    assert result.thresholds[4]["plus"].n == 0


def test_a_frozen_pump_counter_is_a_pump_problem_and_feeds_no_fit_and_no_event():
    # The counter freezes 20 s and shows the volume again 3 s before the snap: its catch-up
    # jump is no flow of one interval (it fed 25,000 mL/min into the tube's offset, and that
    # sample into the snap's before-window: a threshold 22 kPa off), and the span's readings,
    # taken with the pump running, carry the tube's offset (read as the cavity's pressure they
    # passed Delta 2's threshold: an unseen snap "inside" the span).
    actuator, log = short_log("paper_2unit", [Leg(10.0, 22.0), Leg(-30.0, 10.0)], "sweep", seed=6)
    (truth,) = log.snaps
    frozen = (log.t_s >= truth.t_s - 23.0) & (log.t_s < truth.t_s - 3.0)
    volume = log.volume_ml.copy()
    volume[frozen] = volume[np.flatnonzero(frozen)[0]]
    result = replayed(actuator, replace(log, volume_ml=volume))
    (pump,) = result.estimator.problems
    assert pump.kind == "pump"
    assert pump.start_s <= log.t_s[frozen][0] + 0.1 and abs(pump.end_s - log.t_s[frozen][-1]) < 0.5
    assert result.config.tube_resistance_kpa_per_ml_min == pytest.approx(0.1, rel=0.15)
    (event,) = result.estimator.events
    assert event.snap.earliest_t_s is None and abs(event.snap.t_s - truth.t_s) < 0.1
    assert event.snap.pressure_before_kpa == pytest.approx(truth.let_go_kpa, abs=0.3)


def test_a_long_sweep_forgets_what_no_window_reaches_and_finds_the_same_snaps(monkeypatch):
    from dataclasses import replace as with_settings

    from muaori_ros.estimation import detector
    from muaori_ros.estimation.estimator import run_estimator
    from muaori_ros.estimation.replay import detector_config, pump_flow
    from tests.estimation_logs import to_pump_log

    actuator, log = short_log("paper_2unit", [Leg(30.0, 40.0), Leg(-30.0, 10.0)], "sweep", seed=3)
    pump_log = to_pump_log(log)
    config, _ = detector_config(pump_log)
    config = with_settings(config, max_window=64)       # windows short against the sweep
    sizes = []
    grow = detector._Sweep._grow
    monkeypatch.setattr(detector._Sweep, "_grow", lambda sweep: (grow(sweep), sizes.append(len(sweep.t))))

    def run(compact_rows):
        monkeypatch.setattr(detector, "COMPACT_ROWS", compact_rows)
        sizes.clear()
        estimator = run_estimator(actuator, pump_log.t_s, pump_log.volume_ml, pump_log.pressure_kpa,
                                  config, flow_ml_min=pump_flow(pump_log)[0])
        return estimator, max(sizes)
    kept, kept_size = run(1 << 30)
    forgetting, size = run(1024)
    assert size <= 2048 < kept_size
    assert len(forgetting.events) == len(kept.events) == 2
    for a, b in zip(kept.events, forgetting.events):
        assert (a.snap.index, a.snap.direction) == (b.snap.index, b.snap.direction)
        assert b.snap.pressure_before_kpa == pytest.approx(a.snap.pressure_before_kpa, abs=1e-6)
        assert b.snap.z == pytest.approx(a.snap.z, rel=1e-6)
    extremes = [s.extreme_kpa for s in forgetting.detector.finished]
    assert extremes == pytest.approx([s.extreme_kpa for s in kept.detector.finished], abs=1e-9)
