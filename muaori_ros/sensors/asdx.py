"""Honeywell ASDX pressure sensor transfer function, pressure to output and back.

The analog parts give a ratiometric voltage `V = Vs (0.8 (p - pmin) / (pmax - pmin) + 0.1)`
(10 % of supply at `pmin`, 90 % at `pmax`); the digital parts send 14-bit counts over the
same 10..90 % band, 1638 at `pmin` and 14745 at `pmax`, after two status bits
(HARDWARE.md). Outside the band the output saturates: a reading at or beyond a band edge
cannot be told apart from an over-range pressure, so it is flagged and never reported as a
pressure. The default part is the ASDXRRX015PDAA5: +-15 psi differential, 5 V supply.

Pressures here are gauge kPa (human edge, as the drivers and the simulator use them).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import MuaoriError

PSI_KPA = 6.894757293168361          # 1 psi in kPa (exact by definition of the psi)
BAND = (0.1, 0.9)                    # valid output band as a fraction of supply / of 2^14
COUNTS_MIN, COUNTS_MAX = 1638, 14745  # digital output at pmin and pmax (10 % and 90 % of 2^14)
COUNTS_FULL = 1 << 14

# Status bits of the digital parts (the two most significant bits of the 16-bit word).
STATUS_NAMES = {0: "valid", 1: "command mode", 2: "stale", 3: "fault"}


class SensorError(MuaoriError):
    """A sensor reading or configuration that cannot be turned into a pressure."""


@dataclass(frozen=True)
class AsdxTransfer:
    """Transfer function of one ASDX part: its range and supply voltage."""

    pmin_kpa: float = -15.0 * PSI_KPA
    pmax_kpa: float = 15.0 * PSI_KPA
    supply_v: float = 5.0

    def __post_init__(self) -> None:
        values = (self.pmin_kpa, self.pmax_kpa, self.supply_v)
        if not all(np.isfinite(values)) or not self.pmin_kpa < self.pmax_kpa or self.supply_v <= 0:
            raise SensorError(f"ASDX range [{self.pmin_kpa}, {self.pmax_kpa}] kPa at "
                              f"{self.supply_v} V: need finite pmin < pmax and supply > 0")

    @classmethod
    def from_psi(cls, range_psi: float, differential: bool = True, supply_v: float = 5.0):
        """A part by its datasheet range: +-range (differential) or 0..range (gauge)."""
        high = range_psi * PSI_KPA
        return cls(-high if differential else 0.0, high, supply_v)

    @property
    def span_kpa(self) -> float:
        return self.pmax_kpa - self.pmin_kpa

    # -- analog output: fraction of supply and volts -------------------------------------
    def fraction(self, pressure_kpa):
        """Output as a fraction of supply, on the ideal line (not clipped)."""
        return 0.8 * (np.asarray(pressure_kpa, dtype=float) - self.pmin_kpa) / self.span_kpa + 0.1

    def pressure_from_fraction(self, fraction):
        """Pressure (kPa) on the ideal line for an output fraction of supply."""
        return (np.asarray(fraction, dtype=float) - 0.1) / 0.8 * self.span_kpa + self.pmin_kpa

    def voltage(self, pressure_kpa):
        return self.supply_v * self.fraction(pressure_kpa)

    def pressure_from_voltage(self, volts):
        return self.pressure_from_fraction(np.asarray(volts, dtype=float) / self.supply_v)

    # -- digital output: 14-bit counts ---------------------------------------------------
    def counts(self, pressure_kpa):
        """Digital output on the ideal line, as a float (round and clip to build a word)."""
        p = np.asarray(pressure_kpa, dtype=float)
        return COUNTS_MIN + (COUNTS_MAX - COUNTS_MIN) * (p - self.pmin_kpa) / self.span_kpa

    def pressure_from_counts(self, counts):
        c = np.asarray(counts, dtype=float)
        return (c - COUNTS_MIN) * self.span_kpa / (COUNTS_MAX - COUNTS_MIN) + self.pmin_kpa

    @property
    def kpa_per_count(self) -> float:
        return self.span_kpa / (COUNTS_MAX - COUNTS_MIN)

    # -- the valid band --------------------------------------------------------------------
    @staticmethod
    def fraction_saturated(fraction):
        """True where the output sits at or beyond an edge of the 10..90 % band."""
        f = np.asarray(fraction, dtype=float)
        return (f <= BAND[0]) | (f >= BAND[1]) | ~np.isfinite(f)

    @staticmethod
    def counts_saturated(counts):
        c = np.asarray(counts, dtype=float)
        return (c <= COUNTS_MIN) | (c >= COUNTS_MAX) | ~np.isfinite(c)

    def in_range(self, pressure_kpa):
        """True where a true pressure lies strictly inside the measurable range."""
        p = np.asarray(pressure_kpa, dtype=float)
        return (p > self.pmin_kpa) & (p < self.pmax_kpa)


def split_status_word(word: int) -> tuple[int, int]:
    """(status, counts) from a 16-bit digital reading: two status bits, then 14 bits."""
    if not 0 <= int(word) < 1 << 16:
        raise SensorError(f"ASDX word {word!r}: expected 0..65535")
    word = int(word)
    return word >> 14, word & (COUNTS_FULL - 1)


def status_word(status: int, counts: int) -> int:
    """The 16-bit word a digital part sends for `status` (0..3) and `counts` (0..16383)."""
    if status not in STATUS_NAMES or not 0 <= counts < COUNTS_FULL:
        raise SensorError(f"ASDX status {status!r} / counts {counts!r} out of range")
    return (status << 14) | counts
