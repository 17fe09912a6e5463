"""The pair fit and the finished-sweep search of step_scan.py on streams with known steps."""
import math

import numpy as np
import pytest

from muaori_ros.control.step_scan import best_pair, best_steps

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


def search(v, p, count, sigma):
    return best_steps(v, p, np.zeros(len(v)), period_s=PERIOD_S, tau_s=TAU_S, sigma=sigma,
                      direction=1, prior_sd=0.0, held=[], count=count, first=40,
                      last=len(v) - 40, min_separation=48)


def staircase(positions, size, seed, bend, n=1500, noise=0.124):
    """A long rising stretch p = v + bend v^2 (v 0..6 mL) with drops of `size` at
    `positions`, relaxing through the tube, in `noise`: a group's range of a long stack."""
    rng = np.random.default_rng(seed)
    v = np.linspace(0.0, 6.0, n)
    p = v + bend * v * v
    a = math.exp(-PERIOD_S / TAU_S)
    for at in positions:
        p[at:] += size * (1.0 - a ** (np.arange(n - at) + 0.5))
    return v, p + rng.normal(0.0, noise, n)


def test_small_steps_on_a_straight_stretch_are_found_with_a_straight_curve():
    # Steps of 1 sigma, 200-300 samples apart (a long stack's smallest inward snaps), on a
    # stretch that asks for no bend: a line shows them at about 8 sigma, where a cubic's
    # freedom over the stretch took them to 5-6 (the bench's stack_12 before this).
    positions = [300, 590, 790, 1070]
    placed, zs = 0, []
    for seed in range(1, 9):
        v, p = staircase(positions, -0.12, seed, bend=0.0)
        fits = search(v, p, 4, 0.124)
        placed += [f.position for f in fits] == pytest.approx(positions, abs=15)
        zs += [f.signed_z for f in fits]
    assert placed >= 7
    assert np.mean(zs) > 7.5


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_a_bent_stretch_without_steps_shows_none_past_the_bar(seed):
    # The stiffening bends the curve 1.8 kPa over the stretch: a line would take the bend for
    # steps, so the bend is bought, and what is left is noise.
    v, p = staircase([], 0.0, seed, bend=0.05)
    assert max(f.signed_z for f in search(v, p, 3, 0.124)) < 5
