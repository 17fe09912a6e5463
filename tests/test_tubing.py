"""Pump rate from a rounded volume column, and tube resistance from a single start."""
import numpy as np
import pytest

from muaori_ros.estimation.tubing import (estimate_tube_resistance, reconstructed_flow_ml_min,
                                       volume_resolution)


def rounded_program(period_s=0.02, resolution=0.001):
    """Rest 3 s, 10 mL/min, 3 mL/min, 20 mL/min, reversal at -10, stop: (t, true rate, volume)."""
    t = np.arange(0.0, 60.0, period_s)
    edges = [(3.0, 10.0), (15.0, 3.0), (27.0, 20.0), (39.0, -10.0), (55.0, 0.0)]
    rate = np.zeros_like(t)
    for start, q in edges:
        rate[t > start] = q
    volume = np.concatenate([[0.0], np.cumsum(rate[1:] * np.diff(t) / 60.0)])
    return t, rate, np.round(volume / resolution) * resolution


def test_a_volume_column_rounded_to_a_microlitre_gives_back_the_pump_rates():
    t, rate, volume = rounded_program()
    assert volume_resolution(volume) == pytest.approx(0.001)
    per_sample = np.diff(volume) / np.diff(t) * 60.0
    assert np.ptp(per_sample[(t[1:] > 5) & (t[1:] < 14)]) > 2.0   # 9 and 12 mL/min alternate
    flow = reconstructed_flow_ml_min(t, volume)
    change = np.flatnonzero(np.diff(rate)) + 1
    steady = np.ones(len(t), bool)
    for k in change:     # a change is placed to within an interval of where it was
        steady[k - 2:k + 3] = False
    assert np.max(np.abs(flow - rate)[steady]) < 0.05
    assert np.sum(np.abs(flow - rate) > 0.5) <= 10     # one or two samples at each change


def test_one_pump_start_is_enough_to_estimate_the_tube_resistance():
    t, rate, volume = rounded_program()
    t, rate, volume = t[t < 12], rate[t < 12], volume[t < 12]
    rng = np.random.default_rng(3)
    cavity = 0.4 * np.concatenate([[0.0], np.cumsum(rate[1:] * np.diff(t) / 60.0)])
    tau = 0.05
    lagged = np.zeros_like(rate)
    for k in range(1, len(t)):
        lagged[k] = lagged[k - 1] + (1 - np.exp(-(t[k] - t[k - 1]) / tau)) * (rate[k] - lagged[k - 1])
    pressure = cavity + 0.12 * lagged + rng.normal(0, 0.05, len(t))
    tube = estimate_tube_resistance(t, volume, pressure)
    assert tube.n_changes == 1 and tube.flow_source == "volume"
    assert tube.resistance_kpa_per_ml_min == pytest.approx(0.12, rel=0.1)
    assert 0 < tube.standard_error_kpa_per_ml_min < 0.02


def _lagged_log(tau, lsb, noise=0.05, seed=4):
    """The rounded program through a tube of R = 0.12 kPa/(mL/min) and lag `tau`, read on a
    grid of `lsb` kPa (0: unquantised)."""
    t, rate, volume = rounded_program()
    rng = np.random.default_rng(seed)
    cavity = 0.4 * np.concatenate([[0.0], np.cumsum(rate[1:] * np.diff(t) / 60.0)])
    lagged = np.zeros_like(rate)
    for k in range(1, len(t)):
        lagged[k] = lagged[k - 1] + (1 - np.exp(-(t[k] - t[k - 1]) / tau)) * (rate[k] - lagged[k - 1])
    pressure = cavity + 0.12 * lagged + rng.normal(0, noise, len(t))
    if lsb > 0:
        pressure = np.round(pressure / lsb) * lsb
    return t, volume, pressure


def test_the_lag_is_read_where_the_readings_resolve_the_relaxation():
    t, volume, pressure = _lagged_log(0.15, 0.0)
    tube = estimate_tube_resistance(t, volume, pressure)
    assert tube.tau_s == pytest.approx(0.15, rel=0.3)


def test_on_a_coarse_adc_the_lag_is_not_read_off_a_count_or_two():
    # 1.2 kPa counts against R dq of 0.8-3.6 kPa: each relaxation spans one to three counts.
    t, volume, pressure = _lagged_log(0.15, 1.2)
    tube = estimate_tube_resistance(t, volume, pressure, lsb_kpa=1.2)
    assert tube.tau_s == 0.0
    assert tube.resistance_kpa_per_ml_min == pytest.approx(0.12, rel=0.3)


def test_a_cavity_that_follows_through_the_lag_leaves_no_bias_on_the_resistance():
    # The cavity fills with the flow that has come through the tube (docs/numerics.md: it lags the
    # pump by tau), so on either side of a change, settled, the reading is the cavity's curve
    # tau behind the pump plus R q. Read at the change itself, the two lines also differ by
    # the cavity's dp/dt times tau: R 8 % low for a stiff cavity (2 kPa/mL) and tau 0.2 s.
    # What is left (-1.8 %) is the relaxation that the 0.8 s guard, 4 tau, does not wait out.
    t, rate, volume = rounded_program()
    t, rate, volume = t[t < 26], rate[t < 26], volume[t < 26]    # a start and a rate change
    tau, resistance, stiffness = 0.2, 0.1, 2.0
    lagged = np.zeros_like(rate)
    for k in range(1, len(t)):
        lagged[k] = lagged[k - 1] + (1 - np.exp(-(t[k] - t[k - 1]) / tau)) * (rate[k] - lagged[k - 1])
    cavity_volume = np.concatenate([[0.0], np.cumsum(0.5 * (lagged[1:] + lagged[:-1]) * np.diff(t) / 60.0)])
    pressure = stiffness * cavity_volume + resistance * lagged \
        + np.random.default_rng(5).normal(0, 0.005, len(t))
    tube = estimate_tube_resistance(t, volume, pressure)
    assert tube.n_changes == 2
    assert tube.tau_s == pytest.approx(tau, rel=0.1)
    assert tube.resistance_kpa_per_ml_min == pytest.approx(resistance, rel=0.025)
