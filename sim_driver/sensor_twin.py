"""Serial twin of the ADC bridge: streams the plant's sensor pressure in the bridge protocol.

Each sample takes the plant's true `sensor_pressure_kpa` (after syncing it to now, so the
pump twin's flow is what moved it) through the simulator's `SensorModel` (zero offset, noise
by sample index, rails, quantisation: the same chain `muaori sim` uses, on the one ASDX
transfer function) and writes its raw value as a line of `muaori_ros.drivers.asdx_bridge`
(header, then `t_ms,value*CC`). The bridge format follows the model: `digital14` for a
digital part, a ratiometric `analog` ADC of `adc_bits` otherwise.

Faults on the wire (`WireSensorFaults`, changeable while serving): garbled lines, a pressure
forced past the range (saturation), a stopped stream, a frozen bridge repeating its last
line, a digital status other than 00. Sensor faults proper (drift, dropouts, stuck output)
are the SensorModel's.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from muaori_ros.drivers.asdx_bridge import BridgeFormat, encode_header, encode_sample
from muaori_ros.sensors.asdx import status_word

from .sensor import SensorModel


@dataclass
class WireSensorFaults:
    garble_probability: float = 0.0      # per line
    force_pressure_kpa: float | None = None
    stream_stopped: bool = False         # nothing on the wire: the reader must call it stale
    frozen: bool = False                 # the last line again and again
    digital_status: int = 0              # 1 command mode, 2 stale, 3 fault


def bridge_format(model: SensorModel, rate_hz: float = 100.0) -> BridgeFormat:
    """The header a bridge in front of this sensor model sends."""
    if model.output == "digital":
        return BridgeFormat(format="digital14", rate_hz=rate_hz)
    supply = model.transfer.supply_v
    return BridgeFormat(format="analog", bits=int(model.adc_bits), vref_v=supply,
                        supply_v=supply, ratiometric=True, rate_hz=rate_hz)


class AdcBridgeTwin:
    def __init__(self, backend, model: SensorModel | None = None, *, rate_hz: float = 100.0,
                 header_period_s: float = 1.0, faults: WireSensorFaults | None = None,
                 max_lines_per_tick: int = 20, seed: int = 0):
        self.backend = backend
        self.model = model or SensorModel(output="analog")
        self.fmt = bridge_format(self.model, rate_hz)
        self.header_period_s, self.faults = header_period_s, faults or WireSensorFaults()
        self.max_lines_per_tick = max_lines_per_tick
        self._t0: float | None = None
        self._index = 0
        self._next_header = -math.inf
        self._last_line = b""
        self.garbled_lines = 0
        self._garble_rng = np.random.default_rng([seed, 1])

    def feed(self, data: bytes, now: float) -> None:
        """Any line from the host asks for the header (asdx_bridge protocol)."""
        if b"\n" in data or b"\r" in data:
            self._next_header = -math.inf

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
        self._index += max(0, due - self.max_lines_per_tick)
        due = min(due, self.max_lines_per_tick)
        with self.backend.lock:
            plant = self.backend.sync(now)
            pressure, plant_t = plant.sensor_pressure_kpa, plant.t_s
        if self.faults.force_pressure_kpa is not None:
            pressure = self.faults.force_pressure_kpa
        indices = np.arange(self._index, self._index + due)
        readings = self.model.read(indices, plant_t, pressure)
        for index, raw in zip(indices, readings.raw):
            if self.faults.frozen and self._last_line:
                line = self._last_line
            elif raw < 0:   # the sensor model dropped this sample
                continue
            else:
                value = int(raw)
                if self.fmt.format == "digital14":
                    value = status_word(self.faults.digital_status, value)
                line = encode_sample(self.fmt, int(round(index * period * 1000.0)), value)
                self._last_line = line
            if self.faults.garble_probability and \
                    self._garble_rng.random() < self.faults.garble_probability:
                line = self._garble(line)
            out += line
        self._index += due
        return bytes(out)
