"""Simulated ASDX pressure sensor: noise, zero offset, quantisation, saturation, dropouts.

The chain is the real part's, through `muaori_ros.sensors.asdx` (one transfer function for
the simulator and the driver): true gauge pressure -> plus zero offset and noise -> output
on the ideal line -> clipped at the rails (the part saturates outside its 10..90 % band) ->
quantised (14-bit digital counts, or an `adc_bits` ADC on the ratiometric analog output)
-> decoded back. A raw value at or beyond a band edge is flagged saturated and carries no
pressure. Noise is drawn by sample index from the seed, in fixed blocks, so it does not
depend on how the plant was stepped; it never feeds back into the physics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np

from muaori_ros.errors import SimulationError
from muaori_ros.sensors.asdx import BAND, COUNTS_MAX, COUNTS_MIN, AsdxTransfer

from .parameters import check_seed

_NOISE_BLOCK = 4096


@dataclass(frozen=True)
class SensorFaults:
    """Windows (start_s, end_s) of sensor faults."""

    dropouts_s: tuple[tuple[float, float], ...] = ()        # no reading arrives
    stuck_high_s: tuple[tuple[float, float], ...] = ()      # output pinned at the upper rail

    def check(self) -> None:
        for name in ("dropouts_s", "stuck_high_s"):
            for window in getattr(self, name):
                if len(window) != 2 or not all(math.isfinite(v) for v in window) \
                        or window[1] < window[0]:
                    raise SimulationError(f"sensor fault {name}: window {window!r} must be "
                                          "(start_s, end_s) with start <= end")


@dataclass(frozen=True)
class SensorReadings:
    """Arrays of one batch of samples. `pressure_kpa` is NaN where `valid` is False."""

    index: np.ndarray
    t_s: np.ndarray
    raw: np.ndarray           # counts (digital) or ADC codes (analog); -1 where dropped
    pressure_kpa: np.ndarray
    saturated: np.ndarray
    dropped: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return ~(self.saturated | self.dropped)


@dataclass(frozen=True)
class SensorModel:
    transfer: AsdxTransfer = field(default_factory=AsdxTransfer)
    output: str = "digital"               # "digital" (14-bit counts) or "analog" (via ADC)
    adc_bits: int = 10                    # analog only: 10 bits on 5 V is about 0.25 kPa/code
    noise_kpa: float = 0.05               # one sigma, estimate
    zero_offset_kpa: float = 0.0
    seed: int = 0
    faults: SensorFaults = field(default_factory=SensorFaults)

    def __post_init__(self) -> None:
        check_seed(self.seed, "sensor seed")
        if self.output not in ("digital", "analog"):
            raise SimulationError(f"sensor output {self.output!r}: expected digital or analog")
        if not 4 <= int(self.adc_bits) <= 24:
            raise SimulationError(f"sensor adc_bits {self.adc_bits}: expected 4..24")
        for name in ("noise_kpa", "zero_offset_kpa"):
            if not math.isfinite(getattr(self, name)):
                raise SimulationError(f"sensor {name} must be finite")
        if self.noise_kpa < 0:
            raise SimulationError("sensor noise_kpa must be >= 0")
        self.faults.check()

    def noise(self, index) -> np.ndarray:
        """Standard normal draws for sample indices (independent of stepping)."""
        index = np.atleast_1d(np.asarray(index, dtype=np.int64))
        if np.any(index < 0):
            raise SimulationError("sensor sample index must be >= 0")
        out = np.empty(index.shape)
        blocks = index // _NOISE_BLOCK
        for block in np.unique(blocks):
            mask = blocks == block
            out[mask] = _noise_block(self.seed, int(block))[index[mask] % _NOISE_BLOCK]
        return out

    def read(self, index, t_s, true_pressure_kpa) -> SensorReadings:
        """What the sensor reports for samples `index` at times `t_s` of true pressures."""
        index = np.atleast_1d(np.asarray(index, dtype=np.int64))
        t = np.broadcast_to(np.asarray(t_s, dtype=float), index.shape)
        p = np.broadcast_to(np.asarray(true_pressure_kpa, dtype=float), index.shape)
        measured = p + self.zero_offset_kpa + self.noise_kpa * self.noise(index)
        stuck = _in_windows(t, self.faults.stuck_high_s)
        dropped = _in_windows(t, self.faults.dropouts_s) | ~np.isfinite(p)
        tr = self.transfer
        if self.output == "digital":
            raw = np.rint(np.clip(tr.counts(np.where(np.isfinite(measured), measured, 0.0)),
                                  COUNTS_MIN, COUNTS_MAX))
            raw = np.where(stuck, COUNTS_MAX, raw)
            saturated = tr.counts_saturated(raw)
            decoded = tr.pressure_from_counts(raw)
        else:
            full = 1 << int(self.adc_bits)
            fraction = np.clip(tr.fraction(np.where(np.isfinite(measured), measured, 0.0)), *BAND)
            fraction = np.where(stuck, BAND[1], fraction)
            raw = np.clip(np.rint(fraction * full), 0, full - 1)
            saturated = tr.fraction_saturated(raw / full)
            decoded = tr.pressure_from_fraction(raw / full)
        saturated = saturated & ~dropped
        pressure = np.where(saturated | dropped, np.nan, decoded)
        raw = np.where(dropped, -1, raw).astype(np.int64)
        return SensorReadings(index, np.array(t), raw, pressure, saturated, dropped)


    def read_one(self, index: int, t_s: float, true_pressure_kpa: float) -> tuple[float, bool, bool]:
        """One sample as `read` gives it, on floats: (pressure_kpa or NaN, saturated, dropped).

        The simulator's per-sample path (the sim node reads one sample per tick); the same
        chain and the same arithmetic as `read`, which tests/test_sensor_model.py checks."""
        if index < 0:
            raise SimulationError("sensor sample index must be >= 0")
        p = float(true_pressure_kpa)
        block, values = self._noise_block_kept
        if index // _NOISE_BLOCK != block:
            block = index // _NOISE_BLOCK
            values = _noise_block(self.seed, block).tolist()
            self._noise_block_kept[:] = block, values
        noise = values[index % _NOISE_BLOCK]
        measured = p + self.zero_offset_kpa + self.noise_kpa * noise
        faults = self.faults
        stuck = _inside(t_s, faults.stuck_high_s)
        dropped = not math.isfinite(p) or _inside(t_s, faults.dropouts_s)
        pmin, span = self._range_kpa
        level = measured if math.isfinite(measured) else 0.0
        if self.output == "digital":
            counts = COUNTS_MIN + (COUNTS_MAX - COUNTS_MIN) * (level - pmin) / span
            raw = COUNTS_MAX if stuck else float(round(min(max(counts, COUNTS_MIN), COUNTS_MAX)))
            saturated = raw <= COUNTS_MIN or raw >= COUNTS_MAX
            decoded = (raw - COUNTS_MIN) * span / (COUNTS_MAX - COUNTS_MIN) + pmin
        else:
            full = 1 << int(self.adc_bits)
            fraction = 0.8 * (level - pmin) / span + 0.1
            fraction = BAND[1] if stuck else min(max(fraction, BAND[0]), BAND[1])
            code = min(max(float(round(fraction * full)), 0.0), full - 1.0)
            saturated = code / full <= BAND[0] or code / full >= BAND[1]
            decoded = (code / full - 0.1) / 0.8 * span + pmin
        saturated = saturated and not dropped
        return (math.nan if saturated or dropped else decoded), saturated, dropped

    @cached_property
    def _range_kpa(self) -> tuple[float, float]:
        """(pmin, span) of the transfer, asked once per sample."""
        return self.transfer.pmin_kpa, self.transfer.span_kpa

    @cached_property
    def _noise_block_kept(self) -> list:
        """[block, its draws as floats] of the last sample read: a sample's draw without
        numpy's scalar boxing (the draws are `_noise_block`'s)."""
        return [-1, []]


def _inside(t_s: float, windows) -> bool:
    """t_s in one of the (start, end) windows (the scalar `_in_windows`)."""
    for start, end in windows:
        if start <= t_s <= end:
            return True
    return False


@lru_cache(maxsize=8)
def _noise_block(seed: int, block: int) -> np.ndarray:
    return np.random.default_rng([seed, block]).standard_normal(_NOISE_BLOCK)


def _in_windows(t: np.ndarray, windows) -> np.ndarray:
    inside = np.zeros(t.shape, dtype=bool)
    for start, end in windows:
        inside |= (t >= start) & (t <= end)
    return inside
