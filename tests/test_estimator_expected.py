"""Units the belief says must have snapped: the finished sweep searched for them again
(Estimator._expected_snaps, SnapDetector.search_finished_sweep), and the ones still not
found left to the belief's unseen snaps."""
import math

import numpy as np
import pytest

import muaori_ros.control.estimator as estimator_module
import muaori_ros.control.snap_detector as snap_detector_module
from muaori_ros.control.estimator import Estimator
from muaori_ros.control.snap_detector import DetectorConfig, SnapDetector
from muaori_ros.model.actuator import load_actuator

K_SIGMA = DetectorConfig().k_sigma
TWELVE = "[2//1;3//2;4//3;2//4;3//5;4//6;2//1;3//2;4//3;2//4;3//5;4//6]"
INWARD_KPA = (-12.5, -13.3, -14.0, -14.6)    # the four Delta 2 units (library: -14 +- 0.6)


def deflation(seed, size_kpa=0.07, slope=0.07, noise_kpa=0.12, period_s=0.015):
    """A 12-module stack with its Delta 2 units out, deflated at 30 mL/min from -11 kPa to
    past -18: dp/dV `slope`, each unit going in at its pressure of INWARD_KPA (a rise of the
    library's popped volume times dp/dV), Gaussian noise; volumes rounded to 1 uL."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 230.0, period_s)
    v = -0.5 * t
    p = -11.0 + slope * v + rng.normal(0.0, noise_kpa, len(t))
    times = []
    rate = 0.5 * slope            # kPa/s
    for k, target in enumerate(INWARD_KPA):
        at = (-11.0 - target) / rate + k * size_kpa / rate
        times.append(at)
        p = p + np.where(t >= at, size_kpa, 0.0)
    return t, np.round(v, 3), p, times


def run(t, v, p):
    estimator = Estimator(load_actuator(TWELVE), initial_state=0b001)
    for sample in zip(t.tolist(), v.tolist(), p.tolist()):
        estimator.push(*sample)
    estimator.finish()
    return estimator


@pytest.mark.parametrize("seed", [80, 85, 89])
def test_inward_snaps_the_moving_windows_miss_are_found_by_searching_the_group_range(seed, monkeypatch):
    t, v, p, times = deflation(seed)
    found = run(t, v, p)
    # A step of 0.6 sigma is placed to what its likelihood allows: flat over about 0.6 s at
    # 66 Hz (seed 85's first: z 10.5 at the true sample, 10.7 at 41 samples on).
    assert sorted(e.snap.t_s for e in found.events) == pytest.approx(times, abs=0.7)
    assert all(e.snap.direction == "-" and e.attribution.delta_mm == 2 for e in found.events)
    assert found.belief.most_probable_counts() == (0, 0, 0)
    monkeypatch.setattr(estimator_module, "EXPECTED_SIGMA", math.inf)
    unsearched = run(t, v, p)
    assert unsearched.events == []
    # ... and the belief still has them in: the sweep went far past where they go, and
    # steps this small the detector misses (its miss probability for the group).
    assert unsearched.belief.most_probable_counts() == (0, 0, 0)


def test_a_sweep_longer_than_the_windows_keep_is_searched_whole(monkeypatch):
    # At 200 Hz the windows keep about 20 s of the sweep; the group's range was 2 minutes
    # before the sweep's end. The samples they dropped are kept for the search.
    t, v, p, times = deflation(80, period_s=0.005)
    found = run(t, v, p)
    assert sorted(e.snap.t_s for e in found.events) == pytest.approx(times, abs=0.7)
    # The moving windows find three at 200 Hz; the fourth only the search of the whole range.
    monkeypatch.setattr(snap_detector_module, "MAX_SWEEP_ARCHIVE", 0)
    assert len(run(t, v, p).events) < len(times)


def test_a_sweep_short_of_the_group_range_is_not_searched():
    t, v, p, _ = deflation(81)
    short = t < 60.0                 # down to -13.1 kPa: not 3 sigma past -14
    estimator = run(t[short], v[short], p[short])
    assert all(e.snap.t_s < 60.0 for e in estimator.events)
    assert estimator.belief.most_probable_counts()[0] >= 2


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_a_search_of_noise_alone_finds_nothing(seed):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 120.0, 0.015)
    v = -0.5 * t
    p = -11.0 + 0.07 * v + rng.normal(0.0, 0.12, len(t))
    detector = SnapDetector(DetectorConfig())
    for sample in zip(t.tolist(), np.round(v, 3).tolist(), p.tolist()):
        assert detector.push(*sample) == []
    assert detector.finish() == []
    assert detector.finished_sweeps == 1
    assert detector.search_finished_sweep(-20.0, -10.0, 4, K_SIGMA, -1) == []


def test_a_sweep_is_searched_only_for_snaps_of_its_own_direction():
    # A sweep that ended in a stop is finished by the detector only at the next reversal:
    # the estimator's next sweep end must not search it with the other direction's groups.
    t, v, p, _ = deflation(80)
    detector = SnapDetector(DetectorConfig())
    for sample in zip(t.tolist(), v.tolist(), p.tolist()):
        detector.push(*sample)
    detector.finish()
    assert detector.search_finished_sweep(-16.3, -11.7, 4, K_SIGMA, -1)
    assert detector.search_finished_sweep(-16.3, -11.7, 4, K_SIGMA, 1) == []
