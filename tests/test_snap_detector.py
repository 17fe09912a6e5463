"""Snap detection and attribution on the real simulator's sweeps (10-bit ADC, noisy sensor)."""
import math

import numpy as np
import pytest

from muaori_ros.control.estimator import run_estimator
from muaori_ros.control.snap_detector import DetectorConfig, SnapDetector, detect_snaps
from muaori_ros.control.tubing import estimate_tube_resistance
from tests.sim_traces import THREE_GROUPS, THREE_GROUPS_TWO_UNITS_EACH, simulate

LSB_10_BIT_KPA = 206.84 / 0.8 / 1024     # +-15 psi spans 80 % of supply; 1024 codes


def config_for(trace, **kwargs):
    guard = max(3, math.ceil(3 * trace.tau_s / 0.01))
    return DetectorConfig(guard=guard, tube_resistance_kpa_per_ml_min=trace.resistance_kpa_per_ml_min,
                          tube_tau_s=trace.tau_s, **kwargs)


def sample_lag(trace, event, snap):
    """Samples between the first sample after the true snap and the one the event names."""
    return event.snap.index - int(np.searchsorted(trace.t_s, snap.t_s, side="right"))


def match(trace, events, max_samples=3):
    """Pairs (true snap, event) by direction and time; asserts one event per snap, no others."""
    pairs, unused = [], list(events)
    for snap in trace.snaps:
        near = [e for e in unused if e.snap.direction == snap.direction
                and abs(sample_lag(trace, e, snap)) <= max_samples]
        assert len(near) == 1, f"snap {snap} matched {len(near)} events"
        pairs.append((snap, near[0]))
        unused.remove(near[0])
    assert unused == [], f"false events: {[(e.snap.t_s, e.snap.direction) for e in unused]}"
    return pairs


@pytest.fixture(scope="module")
def three_groups():
    trace = simulate(THREE_GROUPS, seed=0, noise_kpa=0.1, adc_bits=10)
    return trace, run_estimator(trace.actuator, trace.t_s, trace.volume_ml, trace.pressure_kpa,
                                config_for(trace))


def test_the_trace_is_a_long_real_simulation(three_groups):
    trace, _ = three_groups
    assert trace.t_s[-1] > 600.0 and len(trace.snaps) == 6
    steps = np.unique(np.round(np.diff(trace.pressure_kpa[np.isfinite(trace.pressure_kpa)]), 6))
    assert np.min(np.abs(steps[steps != 0])) == pytest.approx(LSB_10_BIT_KPA, rel=0.01)


def test_every_snap_of_three_groups_is_found_within_three_samples_and_nothing_else(three_groups):
    trace, estimator = three_groups
    pairs = match(trace, estimator.events, max_samples=3)
    for snap, event in pairs:
        assert event.attribution.delta_mm == snap.delta_mm and event.attribution.fault is None
        assert event.attribution.units == 1 and event.snap.confidence > 0.99


def test_states_follow_the_snaps_and_end_where_they_started(three_groups):
    trace, estimator = three_groups
    assert [e.state_after for e in estimator.events] == [0b001, 0b011, 0b111, 0b110, 0b100, 0b000]
    states, partial = estimator.belief.state_probabilities()
    assert states[0] > 0.99 and estimator.belief.faults == []


def test_reported_pressures_are_the_cavity_pressures_at_the_snap(three_groups):
    trace, estimator = three_groups
    for snap, event in match(trace, estimator.events):
        assert event.snap.pressure_before_kpa == pytest.approx(snap.pressure_kpa, abs=0.25)
        assert event.snap.pressure_after_kpa == pytest.approx(snap.pressure_after_kpa, abs=0.4)
        assert (event.snap.step_kpa < 0) == (snap.direction == "+")
        pop = trace.actuator.library.module_type(snap.delta_mm).cavity.pop_volume_ml
        assert event.snap.popped_volume_ml == pytest.approx(pop, rel=0.35)


def test_noise_level_is_estimated_with_the_quantisation_in_it(three_groups):
    _, estimator = three_groups
    expected = math.hypot(0.1, LSB_10_BIT_KPA / math.sqrt(12))
    assert estimator.detector.noise_kpa == pytest.approx(expected, rel=0.15)


def test_tube_resistance_and_time_constant_come_out_of_the_rate_changes(three_groups):
    trace, _ = three_groups
    tube = estimate_tube_resistance(trace.t_s, trace.volume_ml, trace.pressure_kpa)
    assert tube.n_changes >= 5
    assert tube.resistance_kpa_per_ml_min == pytest.approx(trace.resistance_kpa_per_ml_min, rel=0.05)
    assert 0.5 * trace.tau_s < tube.tau_s < 2 * trace.tau_s


def test_a_stack_of_plain_kresling_modules_gives_no_events_through_stops_and_reversals():
    trace = simulate("[K//;K\\\\;K//]", seed=4, noise_kpa=0.1, adc_bits=10)
    assert trace.snaps == []
    assert detect_snaps(trace.t_s, trace.volume_ml, trace.pressure_kpa, config_for(trace)) == []


def test_without_flow_compensation_a_rate_drop_looks_like_a_snap():
    # Why the detector subtracts R q: the same K-only trace, compensation off, trips on the
    # pressure drop of a rate change (about R * 5 mL/min = 0.5 kPa) or the stop.
    trace = simulate("[K//;K\\\\;K//]", seed=4, noise_kpa=0.1, adc_bits=10)
    uncompensated = DetectorConfig(guard=8)
    assert detect_snaps(trace.t_s, trace.volume_ml, trace.pressure_kpa, uncompensated) != []


def test_each_unit_of_a_group_is_counted():
    trace = simulate(THREE_GROUPS_TWO_UNITS_EACH, seed=1, rate=15.0, rate_changes=False)
    estimator = run_estimator(trace.actuator, trace.t_s, trace.volume_ml, trace.pressure_kpa,
                              config_for(trace))
    pairs = match(trace, estimator.events, max_samples=3)
    assert all(event.attribution.delta_mm == snap.delta_mm for snap, event in pairs)
    counts = [e.state_after for e in estimator.events]
    assert counts[:6] == [0b000, 0b001, 0b001, 0b011, 0b011, 0b111]
    assert estimator.belief.most_probable_counts() == (0, 0, 0)


def test_unreadable_samples_are_skipped_not_used(three_groups):
    trace, _ = three_groups
    pressure = trace.pressure_kpa.copy()
    pressure[5000:5100] = np.nan
    config = config_for(trace)
    detector = SnapDetector(config)
    found = []
    for t, v, p in zip(trace.t_s[:20000], trace.volume_ml[:20000], pressure[:20000]):
        found += detector.push(t, v, p)
    assert detector.skipped == 100
    # Sample indices count the samples used, so compare times: the one snap in the first
    # 200 s (Delta = 2 at 154 s) is found where it is without the gap.
    clean = detect_snaps(trace.t_s[:20000], trace.volume_ml[:20000], trace.pressure_kpa[:20000], config)
    assert [s.t_s for s in found] == [s.t_s for s in clean] and len(clean) == 1


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

samples = st.tuples(st.floats(0.001, 0.1), st.floats(0.0, 0.05), st.floats(-0.3, 0.3),
                    st.sampled_from([0.0] * 20 + [-2.0, 2.0]), st.sampled_from([1] * 30 + [-1, 0]))


@settings(max_examples=60, deadline=None)
@given(st.lists(samples, min_size=5, max_size=400), st.booleans())
def test_any_stream_gives_events_that_oppose_their_sweep(steps, quantised):
    """Sweeps that turn and stop at random, with noise and random jumps either way: whatever
    the detector reports is a step against its sweep, past its own thresholds."""
    t, v, p, direction, out = 0.0, 0.0, 0.0, 1, []
    detector = SnapDetector(DetectorConfig(window=4, slope_window=16, tube_resistance_kpa_per_ml_min=0.1,
                                           tube_tau_s=0.02))
    for dt, dv, noise, jump, turn in steps:
        direction = direction * turn if turn else direction
        step = direction * dv if turn else 0.0
        t, v, p = t + dt, v + step, p + 2.0 * step + noise + jump
        out += detector.push(t, v, round(p * 4) / 4 if quantised else p)
    out += detector.finish()
    for snap in out:
        assert snap.direction in "+-" and 0.0 <= snap.confidence <= 1.0
        assert (snap.step_kpa < 0) == (snap.direction == "+")
        assert snap.z > detector.config.k_sigma and abs(snap.step_kpa) >= detector.config.min_step_kpa
        assert math.isfinite(snap.pressure_before_kpa) and math.isfinite(snap.volume_ml)


def small_step_sweep(seed, step_kpa, noise_kpa=0.1, period_s=0.015, flow_ml_min=30.0, slope=0.2):
    """A deflation sweep of a long stack: pressure a line in volume (dp/dV = `slope`), one
    inward snap (a rise of `step_kpa`) half-way, Gaussian noise; volumes rounded to 1 uL."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 40.0, period_s)
    v = -flow_ml_min / 60.0 * t
    p = -10.0 + slope * v + np.where(t >= 20.0, step_kpa, 0.0) + rng.normal(0.0, noise_kpa, len(t))
    return t, np.round(v, 3), p


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_a_step_below_the_short_windows_reach_is_found_by_the_long_scale(seed):
    # 0.15 kPa in 0.1 kPa noise: z ~ 2.6 over 12-sample windows, ~ 11 over the long ones.
    t, v, p = small_step_sweep(seed, 0.15)
    short_only = detect_snaps(t, v, p, DetectorConfig(long_window=0))
    assert short_only == []
    events = detect_snaps(t, v, p, DetectorConfig())
    assert [e.direction for e in events] == ["-"]
    assert abs(events[0].t_s - 20.0) < 0.3
    assert events[0].step_kpa == pytest.approx(0.15, abs=0.05)


@pytest.mark.parametrize("seed", [21, 22, 23, 24])
def test_the_long_scale_adds_no_event_to_noise_alone(seed):
    t, v, p = small_step_sweep(seed, 0.0, noise_kpa=0.3)
    assert detect_snaps(t, v, p, DetectorConfig()) == []


def steps_sweep(seed, steps, noise_kpa=0.12, period_s=0.015, flow_ml_min=30.0, slope=0.18,
                duration_s=60.0):
    """A deflation of a long stack (dp/dV `slope`) with an inward snap, a rise of `size`, at
    each (t, size) of `steps`; Gaussian noise; volumes rounded to 1 uL."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s, period_s)
    v = -flow_ml_min / 60.0 * t
    p = -10.0 + slope * v + rng.normal(0.0, noise_kpa, len(t))
    for at, size in steps:
        p = p + np.where(t >= at, size, 0.0)
    return t, np.round(v, 3), p


FOUR_SMALL_STEPS = [(20.0, 0.13), (27.0, 0.13), (34.0, 0.13), (41.0, 0.13)]


@pytest.mark.parametrize("seed", [41, 42, 43, 44])
def test_small_steps_seconds_apart_are_each_found_through_the_earlier_segments(seed):
    # 0.13 kPa in 0.12 kPa noise, 7 s apart: after the first, each segment alone is too short
    # to pin the curve's slope and bend; the segments before it, an intercept each, do.
    t, v, p = steps_sweep(seed, FOUR_SMALL_STEPS)
    events = detect_snaps(t, v, p, DetectorConfig())
    assert [e.direction for e in events] == ["-"] * 4
    for event, (at, _) in zip(events, FOUR_SMALL_STEPS):
        assert abs(event.t_s - at) < 0.3


@pytest.mark.parametrize("seed", [41, 42, 43])
def test_without_the_earlier_segments_the_later_small_steps_are_lost(seed):
    t, v, p = steps_sweep(seed, FOUR_SMALL_STEPS)
    assert len(detect_snaps(t, v, p, DetectorConfig(long_segment_step_kpa=0.0))) < 4


@pytest.mark.parametrize("seed", [35, 36, 37])
def test_two_steps_seconds_apart_are_two_events(seed):
    # The second (0.25 kPa) is seen by the short windows while the long scale still holds
    # the first: the first goes out first instead of being dropped.
    t, v, p = steps_sweep(seed, [(20.0, 0.25), (22.7, 0.25)])
    events = detect_snaps(t, v, p, DetectorConfig())
    assert len(events) == 2
    assert abs(events[0].t_s - 20.0) < 0.3 and abs(events[1].t_s - 22.7) < 0.3


# Two units of a long stack 2 s apart (0.16 then 0.13 kPa in 0.13 kPa noise): seen through
# the long scale's moving windows, one step between them; seeds where that happens (53 no
# longer: the long scale's step is now placed at the first, and the second found after it).
@pytest.mark.parametrize("seed", [55, 57, 59, 61, 62])
def test_two_small_steps_two_seconds_apart_are_split_into_two_events(seed):
    t, v, p = steps_sweep(seed, [(20.0, 0.16), (22.0, 0.13)], noise_kpa=0.13, slope=0.15)
    merged = detect_snaps(t, v, p, DetectorConfig(pair_margin_sigma=None))
    assert len(merged) == 1
    events = detect_snaps(t, v, p, DetectorConfig())
    assert [e.direction for e in events] == ["-", "-"]
    assert abs(events[0].t_s - 20.0) < 0.3 and abs(events[1].t_s - 22.0) < 0.3
    assert events[0].step_kpa == pytest.approx(0.16, abs=0.05)
    assert events[1].step_kpa == pytest.approx(0.13, abs=0.05)


def test_popped_volumes_in_a_long_stack_come_from_a_slope_that_is_not_noise(monkeypatch):
    # Three units of 1 mL, 4 s apart, where dp/dV is 0.15 kPa/mL in 0.12 kPa noise: a chord
    # of the millilitre before each snap rises 0.15 kPa and gave 0.4-3.7 mL; the long fit's
    # slope gives each within 20 %.
    import muaori_ros.control.snap_detector as detector_module

    def volumes():
        out = []
        for seed in range(90, 100):
            t, v, p = steps_sweep(seed, [(20.0, 0.15), (24.0, 0.15), (28.0, 0.15)],
                                  noise_kpa=0.12, slope=0.15, duration_s=45)
            out += [e.popped_volume_ml for e in detect_snaps(t, v, p, DetectorConfig())]
        return np.array(out)

    kept = volumes()
    assert len(kept) == 30 and np.all(np.abs(kept - 1.0) < 0.2)
    monkeypatch.setattr(detector_module, "CHORD_MIN_SIGMAS", 0.0)
    assert np.max(np.abs(volumes() - 1.0)) > 1.0


def test_the_pressure_before_a_snap_comes_from_the_sweep_since_the_last_one():
    # 0.4 kPa in 0.12 kPa noise at 67 Hz (a 12-module stack's outward snap): four windows
    # before it pin the level to about 0.03 kPa; the line through the kPa before it, 5 s of
    # samples, to about 0.01.
    errors = []
    for seed in range(60, 72):
        t, v, p = steps_sweep(seed, [(20.0, 0.4)])
        (event,) = detect_snaps(t, v, p, DetectorConfig())
        errors.append(event.pressure_before_kpa - (-10.0 + 0.18 * -10.0))
    assert math.sqrt(np.mean(np.square(errors))) < 0.02


@pytest.mark.parametrize("direction", [1, -1])
def test_a_snap_seen_through_a_slow_tube_is_placed_where_it_happened(direction):
    # tau 0.19 s at 95 Hz: the guard after a boundary is 54 samples, and a boundary anywhere
    # up to a guard before the snap passes the windows' test. The run's best fell 0.3-0.5 s
    # early on the estimator bench; the step relaxing with the tube's lag is placed on it.
    period, tau = 0.0105, 0.19
    lags = []
    for seed in range(30, 38):
        rng = np.random.default_rng(seed)
        t = np.arange(0.0, 40.0, period)
        v = direction * 0.5 * t
        relax = np.where(t >= 20.0, 1.0 - np.exp(-np.clip(t - 20.0, 0.0, None) / tau), 0.0)
        p = direction * (5.0 + 0.18 * np.abs(v) - 0.3 * relax) + rng.normal(0.0, 0.12, len(t))
        config = DetectorConfig(tube_tau_s=tau, guard=int(math.ceil(3 * tau / period)))
        (event,) = detect_snaps(t, np.round(v, 3), p, config)
        lags.append(event.t_s - 20.0)
    assert np.max(np.abs(lags)) < 0.15


def test_a_snap_through_a_tube_whose_lag_the_log_did_not_show_is_placed_on_its_start():
    # tau 0.16 s, but the detector told none (a log whose rate steps were too small for its
    # ADC to read the lag off): a plain step fits the relaxation half-way, 60-80 ms late; the
    # lag that fits best of a few puts it within 40 ms. And one event: with a guard of 3
    # samples the long scale's curve began mid-relaxation, and 10-16 false events followed
    # in half the seeds; the lag fitted sets the samples skipped after the snap.
    period, tau = 0.0105, 0.16
    lags = []
    for seed in range(30, 38):
        rng = np.random.default_rng(seed)
        t = np.arange(0.0, 40.0, period)
        v = 10.0 / 60.0 * t
        relax = np.where(t >= 20.0, 1.0 - np.exp(-np.clip(t - 20.0, 0.0, None) / tau), 0.0)
        p = 5.0 + 2.0 * v - 1.9 * relax + rng.normal(0.0, 0.05, len(t))
        (event,) = detect_snaps(t, np.round(v, 3), p, DetectorConfig())
        lags.append(event.t_s - 20.0)
    assert np.max(np.abs(lags)) < 0.04
