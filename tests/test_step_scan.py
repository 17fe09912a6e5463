"""The pair fit of step_scan.py on streams with known steps."""
import math

import numpy as np
import pytest

from muaori_ros.control.step_scan import best_pair

PERIOD_S, TAU_S, NOISE = 0.02, 0.1, 0.1


def stream(steps, seed, n=600, earlier=0):
    """A rising sweep p = 2 v + 0.1 v^2 with relaxing drops at (sample, size) of `steps`,
    after `earlier` samples of an earlier segment (an intercept 0.5 kPa apart)."""
    rng = np.random.default_rng(seed)
    v = np.arange(n + earlier) * PERIOD_S * 0.5
    p = 2.0 * v + 0.1 * v * v
    p[:earlier] += 0.5
    a = math.exp(-PERIOD_S / TAU_S)
    for at, size in steps:
        k = np.arange(n + earlier - (earlier + at))
        p[earlier + at:] += size * (1.0 - a ** (k + 0.5))
    return v, p + rng.normal(0.0, NOISE, len(p))


def fit(v, p, start, segments=()):
    return best_pair(v, p, np.zeros(len(v)), period_s=PERIOD_S, tau_s=TAU_S, sigma=NOISE,
                     direction=1, prior_sd=0.0, first=(segments[-1] if segments else 0) + 20,
                     last=len(v) - 20, min_separation=48, start=start, segments=list(segments))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_two_drops_are_found_where_they_are_from_a_start_between_them(seed):
    v, p = stream([(200, -0.3), (380, -0.25)], seed)
    first, second = fit(v, p, start=290)
    assert abs(first.position - 200) <= 3 and abs(second.position - 380) <= 3
    assert first.step == pytest.approx(-0.3, abs=0.06) and second.step == pytest.approx(-0.25, abs=0.06)
    assert min(first.signed_z, second.signed_z) > 8


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_one_drop_leaves_no_second_step_worth_the_name(seed):
    v, p = stream([(300, -0.4)], seed)
    pair = fit(v, p, start=300)
    found = max(pair, key=lambda f: f.signed_z)
    assert abs(found.position - 300) <= 3
    assert min(f.signed_z for f in pair) < 5


@pytest.mark.parametrize("seed", [5, 6])
def test_an_earlier_segment_pins_the_curve_and_positions_index_the_whole_arrays(seed):
    v, p = stream([(200, -0.2), (380, -0.2)], seed, n=600, earlier=300)
    alone = fit(v[300:], p[300:], start=290)
    pinned = fit(v, p, start=590, segments=[0, 300])
    assert [f.position for f in pinned] == pytest.approx([500, 680], abs=3)
    # The curve's slope and bend fixed by 300 more samples: the steps are known better.
    assert min(f.sd for f in pinned) < min(f.sd for f in alone)


def test_a_stretch_too_short_for_two_steps_gives_none():
    v, p = stream([(20, -0.3)], 1, n=60)
    assert fit(v, p, start=20) is None


@pytest.mark.parametrize("a", [0.05, 0.5, 0.9, 0.999, 0.99999])
def test_the_blocked_tail_sums_are_the_recursion(a):
    from muaori_ros.control.step_scan import _decayed_tail_sums
    values = np.random.default_rng(3).normal(size=(3000, 2))
    expected = np.zeros_like(values)
    carry = np.zeros(2)
    for c in range(len(values) - 1, -1, -1):
        carry = values[c] + a * carry
        expected[c] = carry
    assert np.allclose(_decayed_tail_sums(values, a), expected, rtol=1e-12, atol=1e-12)
