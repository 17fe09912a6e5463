"""ASDX pressure sensor through the lab's ADC bridge: line protocol, zero calibration, reader.

## The bridge line protocol (version 1)

ASCII lines ending in LF (a CR before it is tolerated), at most 120 characters.

Header, sent at start and again every second or so, so a reader that joins mid-stream
learns how to read the numbers:

    #MUAORI-ADC v=1 format=analog bits=10 vref_v=5 supply_v=5 ratiometric=1 rate_hz=100 checksum=1

- `format`: `analog` (an ADC samples the sensor's voltage) or `digital14` (the bridge
  forwards the 16-bit word of a digital ASDX: two status bits, then 14 pressure bits).
- `bits`, `vref_v`: the ADC's resolution and reference (analog only). `ratiometric=1` when
  the reference is the sensor's supply (then the supply cancels); otherwise `supply_v` says
  the sensor's supply, so that volts become a fraction of supply.
- `rate_hz`: nominal sample rate; `checksum=1`: every sample line carries `*CC`.

A host that joins mid-stream need not wait: any line it sends (`?` then LF by convention)
makes the bridge send its header at once.

Sample lines: `T,V` or `T,V*CC`. `T` is the bridge's clock in integer milliseconds
(wrapping at 2^32), `V` the raw ADC counts in decimal (analog) or the raw word as four hex
digits (digital14), `CC` the XOR of every byte before `*` as two hex digits. A line that
does not parse, fails its checksum or comes before any header is counted and dropped.

## Meaning

Counts become a fraction of supply (`counts / 2^bits` ratiometric, else
`counts * vref / 2^bits / supply`), and the ASDX transfer function of
`muaori_ros.sensors.asdx` (written once, shared with the simulator) turns it into gauge
pressure. A sample at or past an edge of the 10..90 % band, or at an ADC rail, is
`saturated`; a digital word with status 10 is `stale`, 11 `fault`, 01 `command_mode`; a
bridge clock that does not advance, or no sample for `stale_after_s`, is `stale`. Only
`valid` samples carry a pressure. The zero offset is measured at atmosphere before a run
(`calibrate_zero`) and stored as JSON.
"""
from __future__ import annotations

import json
import logging
import math
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

from ..sensors.asdx import AsdxTransfer, split_status_word
from .errors import DeviceLost, LinkError, ProtocolParseError, SensorDataError
from .serial_link import SerialLink

log = logging.getLogger(__name__)

HEADER_TAG = "#MUAORI-ADC"
MAX_LINE = 120
FORMATS = ("analog", "digital14")
STATUS_BY_BITS = {0: "valid", 1: "command_mode", 2: "stale", 3: "fault"}
T_WRAP_MS = 1 << 32
HEADER_REQUEST = b"?\n"
HEADER_REQUEST_EVERY = 10  # headerless samples between two requests


@dataclass(frozen=True)
class BridgeFormat:
    """What the header says (defaults: a 10-bit ratiometric ADC on a 5 V sensor)."""

    format: str = "analog"
    bits: int = 10
    vref_v: float = 5.0
    supply_v: float = 5.0
    ratiometric: bool = True
    rate_hz: float = 100.0
    checksum: bool = True
    version: int = 1

    def __post_init__(self):
        if self.format not in FORMATS:
            raise ProtocolParseError(f"bridge format must be one of {FORMATS}, not {self.format!r}")
        if not 8 <= self.bits <= 24:
            raise ProtocolParseError(f"ADC bits must be 8..24, not {self.bits}")
        for name in ("vref_v", "supply_v", "rate_hz"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ProtocolParseError(f"bridge {name} must be a positive number, not {value}")
        if self.version != 1:
            raise ProtocolParseError(f"bridge protocol version {self.version} is not supported (1)")

    @property
    def full_scale(self) -> int:
        return (1 << 14) if self.format == "digital14" else (1 << self.bits)

    def fraction(self, counts: int) -> float:
        """Output as a fraction of the sensor's supply."""
        if self.format == "digital14":
            return counts / (1 << 14)
        fraction = counts / (1 << self.bits)
        return fraction if self.ratiometric else fraction * self.vref_v / self.supply_v


def checksum(text: str) -> int:
    value = 0
    for byte in text.encode("ascii"):
        value ^= byte
    return value


def encode_header(fmt: BridgeFormat) -> bytes:
    return (f"{HEADER_TAG} v={fmt.version} format={fmt.format} bits={fmt.bits} "
            f"vref_v={fmt.vref_v:g} supply_v={fmt.supply_v:g} ratiometric={int(fmt.ratiometric)} "
            f"rate_hz={fmt.rate_hz:g} checksum={int(fmt.checksum)}\n").encode("ascii")


def encode_sample(fmt: BridgeFormat, t_ms: int, value: int) -> bytes:
    """One sample line; `value` is counts (analog) or the 16-bit word (digital14)."""
    text = f"{t_ms % T_WRAP_MS},{value:04X}" if fmt.format == "digital14" else f"{t_ms % T_WRAP_MS},{value}"
    if fmt.checksum:
        text += f"*{checksum(text):02X}"
    return (text + "\n").encode("ascii")


_HEADER_KEYS = {"v": ("version", int), "format": ("format", str), "bits": ("bits", int),
                "vref_v": ("vref_v", float), "supply_v": ("supply_v", float),
                "ratiometric": ("ratiometric", lambda s: {"0": False, "1": True}[s]),
                "rate_hz": ("rate_hz", float), "checksum": ("checksum", lambda s: {"0": False, "1": True}[s])}


def parse_header(line: str) -> BridgeFormat:
    """A header line -> BridgeFormat; unknown keys are refused so typos do not pass."""
    words = line.strip().split()
    if not words or words[0] != HEADER_TAG:
        raise ProtocolParseError(f"not a bridge header: {line[:60]!r}")
    values = {}
    for word in words[1:]:
        key, sep, text = word.partition("=")
        if not sep or key not in _HEADER_KEYS:
            raise ProtocolParseError(f"bridge header: unknown or malformed field {word[:30]!r}")
        name, convert = _HEADER_KEYS[key]
        try:
            values[name] = convert(text)
        except (ValueError, KeyError):
            raise ProtocolParseError(f"bridge header: bad value in {word[:30]!r}") from None
    return BridgeFormat(**values)


@dataclass(frozen=True)
class RawSample:
    t_ms: int
    counts: int
    status: str  # from the digital status bits; "valid" for analog


def parse_sample(line: str, fmt: BridgeFormat) -> RawSample:
    """A sample line -> RawSample (ProtocolParseError for anything else)."""
    text = line.strip()
    if fmt.checksum:
        body, sep, check = text.rpartition("*")
        if not sep or len(check) != 2:
            raise ProtocolParseError(f"sample without checksum: {text[:40]!r}")
        try:
            expected = int(check, 16)
        except ValueError:
            raise ProtocolParseError(f"bad checksum digits: {text[:40]!r}") from None
        if checksum(body) != expected:
            raise ProtocolParseError(f"checksum mismatch: {text[:40]!r}")
        text = body
    t_text, sep, value_text = text.partition(",")
    if not sep or not t_text.isdigit() or len(t_text) > 10:
        raise ProtocolParseError(f"not a sample 't_ms,value': {text[:40]!r}")
    t_ms = int(t_text)
    if t_ms >= T_WRAP_MS:
        raise ProtocolParseError(f"bridge time {t_ms} beyond 2^32 ms")
    if fmt.format == "digital14":
        if len(value_text) != 4 or any(c not in "0123456789abcdefABCDEF" for c in value_text):
            raise ProtocolParseError(f"digital word must be 4 hex digits: {text[:40]!r}")
        status_bits, counts = split_status_word(int(value_text, 16))
        return RawSample(t_ms, counts, STATUS_BY_BITS[status_bits])
    if not value_text.isdigit() or len(value_text) > 8:
        raise ProtocolParseError(f"counts must be a decimal integer: {text[:40]!r}")
    counts = int(value_text)
    if counts >= fmt.full_scale:
        raise ProtocolParseError(f"counts {counts} beyond {fmt.bits}-bit full scale")
    return RawSample(t_ms, counts, "valid")


class LineSplitter:
    """Bytes in, complete lines out; a runaway line (noise, no LF) is dropped, never grown."""

    def __init__(self, max_line: int = MAX_LINE):
        self.max_line = max_line
        self._buffer = bytearray()
        self._discarding = False  # inside a runaway line: skip to its LF
        self.dropped = 0

    def feed(self, data: bytes) -> list[str]:
        lines = []
        for byte in data:
            if byte == 0x0A:
                raw = bytes(self._buffer)
                self._buffer.clear()
                if self._discarding:
                    self._discarding = False
                    continue
                try:
                    lines.append(raw.decode("ascii").rstrip("\r"))
                except UnicodeDecodeError:
                    self.dropped += 1
            elif self._discarding:
                continue
            elif len(self._buffer) < self.max_line:
                self._buffer.append(byte)
            else:
                self._buffer.clear()
                self._discarding = True
                self.dropped += 1
        return lines


# --------------------------------------------------------------------------- meaning

@dataclass(frozen=True)
class ZeroCalibration:
    """The sensor's reading at atmosphere, subtracted from every sample (kPa)."""

    offset_kpa: float
    offset_variance_kpa2: float
    n_samples: int
    created_utc: str
    bridge: dict = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(asdict(self), indent=2))
        return path

    @classmethod
    def load(cls, path: str | Path) -> "ZeroCalibration":
        try:
            data = json.loads(Path(path).read_text())
            calibration = cls(float(data["offset_kpa"]), float(data["offset_variance_kpa2"]),
                              int(data["n_samples"]), str(data["created_utc"]), dict(data.get("bridge", {})))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SensorDataError(f"cannot read zero calibration {path}: {exc}") from exc
        if not math.isfinite(calibration.offset_kpa) or calibration.offset_variance_kpa2 < 0:
            raise SensorDataError(f"zero calibration {path}: offset must be finite, variance >= 0")
        return calibration


@dataclass(frozen=True)
class PressureSample:
    """One bridge sample: host time, bridge time, status and (only if valid) pressure."""

    t_host_s: float
    t_device_ms: int
    counts: int
    status: str           # valid, saturated, stale, fault, command_mode
    pressure_kpa: float | None


@dataclass(frozen=True)
class PressureReading:
    """The latest pressure for publishing: `valid` False means do not use `pressure_kpa`
    (it is then None); `status` says why."""

    pressure_kpa: float | None
    variance_kpa2: float | None
    valid: bool
    status: str
    t_device_ms: int | None
    age_s: float | None


class PressureSensorReader:
    """Reads the bridge on a SerialLink and turns lines into calibrated gauge pressure.

    `fmt` is what to assume until a header arrives (the header wins). Variance of a reading:
    white noise estimated from the window's first differences (var(dp)/2, unbiased under the
    slow ramps of a pressure sweep), plus the quantisation step^2/12, plus the zero offset's
    own variance.
    """

    def __init__(self, link: SerialLink, transfer: AsdxTransfer | None = None, *,
                 fmt: BridgeFormat | None = None, calibration: ZeroCalibration | None = None,
                 window: int = 16, stale_after_s: float = 0.1, clock=time.monotonic):
        if window < 3 or not stale_after_s > 0:
            raise SensorDataError("window must be >= 3 samples and stale_after_s > 0")
        self.link, self.transfer = link, transfer or AsdxTransfer()
        self.fmt, self.calibration = fmt, calibration
        self.stale_after_s, self.clock = float(stale_after_s), clock
        self._lines = LineSplitter()
        self._window: deque[float] = deque(maxlen=window)
        self._last: PressureSample | None = None
        self._last_valid_host: float | None = None
        # bytes received; lines: complete ASCII lines; dropped: undecodable or runaway lines
        self.counts = {"bytes": 0, "lines": 0, "dropped": 0, "parse_errors": 0, "no_header": 0,
                       "headers": 0}

    # ---------------------------------------------------------------- samples
    def raw_pressure_kpa(self, counts: int, fmt: BridgeFormat) -> float:
        if fmt.format == "digital14":
            return float(self.transfer.pressure_from_counts(counts))
        return float(self.transfer.pressure_from_fraction(fmt.fraction(counts)))

    def _classify(self, sample: RawSample, fmt: BridgeFormat) -> str:
        if sample.status != "valid":
            return sample.status
        if fmt.format == "digital14":
            saturated = bool(self.transfer.counts_saturated(sample.counts))
        else:
            saturated = bool(self.transfer.fraction_saturated(fmt.fraction(sample.counts))) \
                or sample.counts in (0, fmt.full_scale - 1)
        if saturated:
            return "saturated"
        if self._last is not None and (sample.t_ms - self._last.t_device_ms) % T_WRAP_MS == 0:
            return "stale"  # the bridge repeats itself: its sampling has stopped
        return "valid"

    def feed(self, data: bytes, now: float | None = None) -> list[PressureSample]:
        """Parse bytes from the bridge (the part of `poll` that needs no port)."""
        now = self.clock() if now is None else now
        samples = []
        self.counts["bytes"] += len(data)
        lines = self._lines.feed(data)
        self.counts["dropped"] = self._lines.dropped
        for line in lines:
            self.counts["lines"] += 1
            if line.startswith(HEADER_TAG):
                try:
                    self.fmt = parse_header(line)
                    self.counts["headers"] += 1
                except ProtocolParseError as exc:
                    self.counts["parse_errors"] += 1
                    log.warning("sensor bridge: %s", exc)
                continue
            if not line.strip():
                continue
            if self.fmt is None:
                self.counts["no_header"] += 1
                continue
            try:
                raw = parse_sample(line, self.fmt)
            except ProtocolParseError as exc:
                self.counts["parse_errors"] += 1
                log.debug("sensor bridge: %s", exc)
                continue
            status = self._classify(raw, self.fmt)
            pressure = None
            if status == "valid":
                value = self.raw_pressure_kpa(raw.counts, self.fmt)
                self._window.append(value)
                pressure = value - (self.calibration.offset_kpa if self.calibration else 0.0)
                self._last_valid_host = now
            sample = PressureSample(now, raw.t_ms, raw.counts, status, pressure)
            self._last = sample
            samples.append(sample)
        return samples

    def request_header(self) -> None:
        """Ask the bridge for its header now (sent on open, and while samples come without one)."""
        self.link.write(HEADER_REQUEST)

    def poll(self, wait_s: float = 0.0) -> list[PressureSample]:
        """Read what the bridge sent (waiting up to `wait_s`) and parse it.

        A port that fails (unplugged) is reopened once; if that fails too the bridge is
        reported lost (DeviceLost) and the readings go stale. A later poll tries again.
        """
        before = self.counts["no_header"]
        try:
            data = self.link.read_available(wait_s)
        except LinkError as exc:
            log.warning("sensor bridge %s failed (%s); reopening", self.link.name, exc)
            try:
                self.link.reopen()
                self.request_header()
            except LinkError as reopen_error:
                raise DeviceLost(f"sensor bridge on {self.link.name} lost: {reopen_error}") from exc
            data = b""
        samples = self.feed(data)
        if self.counts["no_header"] // HEADER_REQUEST_EVERY > before // HEADER_REQUEST_EVERY:
            self.request_header()
        return samples

    # ---------------------------------------------------------------- readings
    def noise_variance_kpa2(self) -> float | None:
        values = list(self._window)
        if len(values) < 3:
            return None
        diffs = [b - a for a, b in zip(values, values[1:])]
        mean = sum(diffs) / len(diffs)
        return sum((d - mean) ** 2 for d in diffs) / (len(diffs) - 1) / 2.0

    def quantisation_variance_kpa2(self) -> float:
        fmt = self.fmt or BridgeFormat()
        step = abs(self.raw_pressure_kpa(1, fmt) - self.raw_pressure_kpa(0, fmt)) \
            if fmt.format == "analog" else self.transfer.kpa_per_count
        return step * step / 12.0

    def reading(self, now: float | None = None) -> PressureReading:
        """The latest sample as a reading to publish; never a pressure unless valid and fresh."""
        now = self.clock() if now is None else now
        last = self._last
        if last is None:
            return PressureReading(None, None, False, "no_data", None, None)
        age = now - last.t_host_s
        if last.status != "valid":
            return PressureReading(None, None, False, last.status, last.t_device_ms, age)
        if age > self.stale_after_s:
            return PressureReading(None, None, False, "stale", last.t_device_ms, age)
        variance = (self.noise_variance_kpa2() or 0.0) + self.quantisation_variance_kpa2() \
            + (self.calibration.offset_variance_kpa2 if self.calibration else 0.0)
        return PressureReading(last.pressure_kpa, variance, True, "valid", last.t_device_ms, age)

    def read(self, timeout_s: float = 1.0) -> PressureReading:
        """Poll until a fresh sample arrives or `timeout_s` passes; returns the reading."""
        deadline = self.clock() + timeout_s
        while True:
            got = self.poll(wait_s=min(0.02, max(0.0, deadline - self.clock())))
            if got or self.clock() >= deadline:
                return self.reading()

    def calibrate_zero(self, n_samples: int = 100, timeout_s: float = 5.0,
                       max_offset_kpa: float = 5.0) -> ZeroCalibration:
        """Average `n_samples` valid raw samples at atmosphere into a zero offset.

        Refuses (SensorDataError) when too few valid samples come in time, or when the offset
        exceeds `max_offset_kpa`: the line is then probably not open to atmosphere.
        """
        values: list[float] = []
        deadline = self.clock() + timeout_s
        while len(values) < n_samples and self.clock() < deadline:
            for sample in self.poll(wait_s=0.02):
                if sample.status == "valid":
                    values.append(self.raw_pressure_kpa(sample.counts, self.fmt))
        if len(values) < max(3, n_samples // 2):
            raise SensorDataError(f"zero calibration: only {len(values)} valid samples in "
                                  f"{timeout_s:g} s (need {n_samples})")
        mean = sum(values) / len(values)
        variance = sum((v - mean) ** 2 for v in values) / (len(values) - 1)
        if abs(mean) > max_offset_kpa:
            raise SensorDataError(f"zero calibration: offset {mean:.2f} kPa exceeds "
                                  f"{max_offset_kpa:g} kPa; is the sensor open to atmosphere?")
        self.calibration = ZeroCalibration(
            mean, (variance + self.quantisation_variance_kpa2()) / len(values), len(values),
            time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), asdict(self.fmt))
        return self.calibration

    def close(self) -> None:
        self.link.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc_info):
        self.close()


def open_sensor(port, *, baudrate: int = 115200, transfer: AsdxTransfer | None = None,
                calibration: ZeroCalibration | str | Path | None = None,
                **reader_options) -> PressureSensorReader:
    """Open the bridge on `port` (path, URL or serial object); a calibration may be a file."""
    if isinstance(calibration, (str, Path)):
        calibration = ZeroCalibration.load(calibration)
    link = SerialLink(port, baudrate=baudrate)
    try:
        reader = PressureSensorReader(link, transfer, calibration=calibration, **reader_options)
        reader.request_header()
        return reader
    except BaseException:
        link.close()
        raise


__all__ = ["BridgeFormat", "PressureSensorReader", "PressureReading", "PressureSample",
           "ZeroCalibration", "encode_header", "encode_sample", "parse_header", "parse_sample",
           "LineSplitter", "open_sensor"]
