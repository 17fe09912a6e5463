"""Serial twin of the ADC bridge: streams the plant's sensor pressure in the bridge protocol.

Each sample takes the plant's true `sensor_pressure_kpa` (after syncing it to now, so the
pump twin's flow is what moved it), adds the sensor's zero offset and noise (drawn by
sample index from a seeded generator: the same seed gives the same noise whatever the
timing), turns it into output through the shared ASDX transfer function, clips to the
output rails and quantises like the ADC (or a digital part). Lines follow
`muaori_ros.drivers.asdx_bridge` (header, then `t_ms,value*CC`).

Faults (`SensorFaults`, changeable while serving): garbled lines, a pressure forced past the
range (saturation), a stopped stream, a frozen bridge repeating its last line, a digital
status other than 00, and a zero offset (drift).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from muaori_ros.drivers.asdx_bridge import BridgeFormat, encode_header, encode_sample
from muaori_ros.sensors.asdx import COUNTS_FULL, AsdxTransfer, status_word

# Where the analog output clips outside the 10..90 % band (estimate; datasheet gives none here).
OUTPUT_RAILS = (0.025, 0.975)


@dataclass
class SensorFaults:
    garble_probability: float = 0.0      # per line
    force_pressure_kpa: float | None = None
    stream_stopped: bool = False         # nothing on the wire: the reader must call it stale
    frozen: bool = False                 # the last line again and again
    digital_status: int = 0              # 1 command mode, 2 stale, 3 fault
    zero_offset_kpa: float = 0.0


class AdcBridgeTwin:
    def __init__(self, backend, transfer: AsdxTransfer | None = None,
                 fmt: BridgeFormat | None = None, *, noise_kpa: float = 0.05, seed: int = 0,
                 header_period_s: float = 1.0, faults: SensorFaults | None = None,
                 max_lines_per_tick: int = 20):
        self.backend, self.transfer = backend, transfer or AsdxTransfer()
        self.fmt = fmt or BridgeFormat()
        self.noise_kpa, self.seed = float(noise_kpa), int(seed)
        self.header_period_s, self.faults = header_period_s, faults or SensorFaults()
        self.max_lines_per_tick = max_lines_per_tick
        self._t0: float | None = None
        self._index = 0
        self._next_header = -math.inf
        self._last_line = b""
        self.garbled_lines = 0
        self._garble_rng = np.random.default_rng([self.seed, 1])

    def feed(self, data: bytes, now: float) -> None:
        """Any line from the host asks for the header (asdx_bridge protocol)."""
        if b"\n" in data or b"\r" in data:
            self._next_header = -math.inf

    def _sample_value(self, pressure_kpa: float) -> int:
        noise = self.noise_kpa * np.random.default_rng([self.seed, 0, self._index]).standard_normal()
        p = pressure_kpa + self.faults.zero_offset_kpa + noise
        if self.fmt.format == "digital14":
            counts = int(np.clip(round(float(self.transfer.counts(p))), 0, COUNTS_FULL - 1))
            return status_word(self.faults.digital_status, counts)
        fraction = float(np.clip(self.transfer.fraction(p), *OUTPUT_RAILS))
        if not self.fmt.ratiometric:
            fraction *= self.fmt.supply_v / self.fmt.vref_v
        return int(np.clip(math.floor(fraction * (1 << self.fmt.bits)), 0, (1 << self.fmt.bits) - 1))

    def _garble(self, line: bytes) -> bytes:
        data = bytearray(line)
        position = int(self._garble_rng.integers(0, max(1, len(data) - 1)))
        data[position] ^= 1 << int(self._garble_rng.integers(0, 4))  # one flipped bit, never LF
        self.garbled_lines += 1
        return bytes(data)

    def tick(self, now: float) -> bytes:
        if self._t0 is None:
            self._t0 = now
        if self.faults.stream_stopped:
            return b""
        out = bytearray()
        if now >= self._next_header:
            out += encode_header(self.fmt)
            self._next_header = now + self.header_period_s
        period = 1.0 / self.fmt.rate_hz
        due = int((now - self._t0) / period) + 1 - self._index
        if due <= 0:
            return bytes(out)
        # A bridge that fell behind skips ahead rather than bursting stale samples.
        skip = max(0, due - self.max_lines_per_tick)
        self._index += skip
        with self.backend.lock:
            plant = self.backend.sync(now)
            pressure = plant.sensor_pressure_kpa
        if self.faults.force_pressure_kpa is not None:
            pressure = self.faults.force_pressure_kpa
        for _ in range(due - skip):
            if self.faults.frozen and self._last_line:
                line = self._last_line
            else:
                t_ms = int(round(self._index * period * 1000.0))
                line = encode_sample(self.fmt, t_ms, self._sample_value(pressure))
                self._last_line = line
            if self.faults.garble_probability and \
                    self._garble_rng.random() < self.faults.garble_probability:
                line = self._garble(line)
            out += line
            self._index += 1
        return bytes(out)
