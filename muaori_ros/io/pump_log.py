"""CSV pump logs: time, pumped volume and pressure per row, with configurable columns and units.

Default columns `t_s,volume_ml,pressure_kpa` (other columns are ignored, `#` lines are
comments; `muaori sim --csv` names `pumped_volume_ml`, `sensor_pressure_kpa` are understood
when the default names are absent). Logs written by real rigs go wrong in a few ways; each
bad row is skipped and reported with its line number and kind, the rows around it kept:

- wrong number of fields, or a value that is not a number (`malformed`);
- NaN or infinite values (`non_finite`);
- a pressure outside the sensor's range (the ASDX's +-15 psi: a reading past it is no
  measurement) or a volume no syringe holds (`out_of_range`);
- a time equal to the previous kept one (`duplicate`) or earlier (`out_of_order`);
- a last line without its newline (`truncated`): the writer died mid-line, so even a line
  that parses may hold a cut number (`12.3` of `12.375`); it is dropped, not guessed at.

Gaps (a time step far above the log's typical step) keep their rows but are reported, so a
user knows where events cannot be timed. A file with no usable header or no usable row is a
LogError.
"""
from __future__ import annotations

import csv
import dataclasses
import io
import logging
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from .. import units
from ..errors import LogError
from ..sensors.asdx import AsdxTransfer

_ASDX = AsdxTransfer()

log = logging.getLogger(__name__)

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0}
VOLUME_UNITS = {"ml": 1.0, "ul": 1e-3, "l": 1e3, "m3": 1e6}
PRESSURE_UNITS = {"kpa": 1.0, "pa": 1e-3, "mbar": 0.1, "bar": 100.0, "psi": 6.894757293168361}
DEFAULT_COLUMNS = ("t_s", "volume_ml", "pressure_kpa")
# Other names the default columns go by, used only when a log has no column of the default name.
COLUMN_ALIASES = {"volume_ml": ("pumped_volume_ml",), "pressure_kpa": ("sensor_pressure_kpa",)}
# A time step this many times the median step counts as a gap.
GAP_FACTOR = 5.0
# What a reading can be: the sensor's range (a log of this stack is read by an ASDX +-15 psi;
# past it the part saturates), and a pumped volume of less than a cubic metre.
PRESSURE_RANGE_KPA = (_ASDX.pmin_kpa, _ASDX.pmax_kpa)
MAX_VOLUME_ML = 1e6
# A log is unusable past this share of skipped rows, or with fewer usable samples than a
# sweep needs to be seen (a few of the detector's 12-sample windows either side of a snap).
MAX_SKIPPED_SHARE = 0.5
MIN_SAMPLES = 100


@dataclass(frozen=True)
class PumpLogColumns:
    time: str = "t_s"
    volume: str = "volume_ml"
    pressure: str = "pressure_kpa"
    time_unit: str = "s"
    volume_unit: str = "ml"
    pressure_unit: str = "kpa"

    def __post_init__(self):
        for what, unit, table in (("time", self.time_unit, TIME_UNITS),
                                  ("volume", self.volume_unit, VOLUME_UNITS),
                                  ("pressure", self.pressure_unit, PRESSURE_UNITS)):
            if unit.lower() not in table:
                raise LogError(f"unknown {what} unit {unit!r}; use one of {', '.join(table)}")


@dataclass(frozen=True)
class PumpLogRow:
    t_s: float
    volume_ml: float
    pressure_kpa: float
    flow_ml_min: float = math.nan   # the pump's rate, where the log says it (a bag's status)


@dataclass(frozen=True)
class LogProblem:
    """One thing wrong with a log: where (1-based line, 0 for a gap), what kind, and why."""

    line: int
    kind: str
    message: str


@dataclass
class PumpLog:
    """Usable rows of a log, in time order, and every problem met while reading it."""

    rows: list[PumpLogRow]
    skipped: list[tuple[int, str]] = field(default_factory=list)   # (line number, reason)
    problems: list[LogProblem] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)
    origin: str = "pump log"
    # Bag readings from before the pump's first status: no volume yet, left out (not bad).
    before_first_status: int = 0

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def duration_s(self) -> float:
        return self.rows[-1].t_s - self.rows[0].t_s if self.rows else 0.0

    @cached_property
    def _arrays(self) -> np.ndarray:
        return np.array([(r.t_s, r.volume_ml, r.pressure_kpa, r.flow_ml_min) for r in self.rows],
                        dtype=float).reshape(-1, 4)

    @property
    def t_s(self) -> np.ndarray:
        return self._arrays[:, 0]

    @property
    def volume_ml(self) -> np.ndarray:
        return self._arrays[:, 1]

    @property
    def pressure_kpa(self) -> np.ndarray:
        return self._arrays[:, 2]

    @property
    def flow_ml_min(self) -> np.ndarray | None:
        """The pump's rate at each sample where the log carries it (bags), else None."""
        flow = self._arrays[:, 3]
        return flow if len(flow) and np.all(np.isfinite(flow)) else None

    @property
    def skipped_rows(self) -> int:
        return len(self.skipped)

    def skip(self, number: int, kind: str, reason: str, what: str = "line") -> None:
        """Record a row (or message) left out, with its kind and why."""
        self.skipped.append((number, reason))
        self.problems.append(LogProblem(number, kind, f"{what} {number}: {reason}; skipped"))

    def report_gaps(self, gap_factor: float = GAP_FACTOR) -> None:
        self.gaps = find_gaps(self.t_s, gap_factor)
        for start, end in self.gaps:
            self.problems.append(LogProblem(0, "gap", f"gap of {end - start:.3g} s from "
                                                      f"{start:.6g} s to {end:.6g} s (samples kept)"))

    def unusable_reason(self, max_skipped_share: float = MAX_SKIPPED_SHARE,
                        min_samples: int = MIN_SAMPLES) -> str | None:
        """Why the log cannot be replayed (None if it can): most of its rows skipped, or too
        few samples to see a sweep. What a log is missing is never turned into certainty."""
        read = len(self.rows) + len(self.skipped)
        if read and len(self.skipped) > max_skipped_share * read:
            kinds = ", ".join(f"{n} {kind.replace('_', ' ')}" for kind, n in self.problem_counts().items()
                              if kind != "gap")
            return (f"{len(self.skipped)} of {read} rows skipped ({kinds}): more than "
                    f"{max_skipped_share:.0%} of the log is unusable")
        if len(self.rows) < min_samples:
            return (f"only {len(self.rows)} usable samples; a sweep needs at least "
                    f"{min_samples} to be seen")
        return None

    def problem_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for problem in self.problems:
            counts[problem.kind] = counts.get(problem.kind, 0) + 1
        return counts


def _resolve(wanted: str, default: str, header: list[str]) -> str:
    if wanted == default and wanted not in header:
        return next((alias for alias in COLUMN_ALIASES.get(wanted, ()) if alias in header), wanted)
    return wanted


def parse_pump_log(text: str, columns: PumpLogColumns = PumpLogColumns(),
                   source: str = "pump log", gap_factor: float = GAP_FACTOR) -> PumpLog:
    """Parse the text of a CSV pump log; see the module docstring for what is skipped."""
    head = text[:4096]
    if "\x00" in head or head.count("\ufffd") > 8:   # read_pump_log decodes with errors="replace"
        raise LogError(f"{source}: binary data, not a CSV pump log (a text file with a header "
                       f"such as t_s,volume_ml,pressure_kpa)")
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise LogError(f"{source}: no header line")
    header_no, header_line = lines[0]
    header = [h.strip() for h in next(csv.reader([header_line]))]
    wanted = tuple(_resolve(w, d, header) for w, d in
                   zip((columns.time, columns.volume, columns.pressure), DEFAULT_COLUMNS))
    missing = [c for c in wanted if c not in header]
    if missing:
        shown = ", ".join(header)
        shown = shown if shown.isprintable() and len(shown) <= 200 else repr(shown[:80]) + " ..."
        raise LogError(f"{source} line {header_no}: missing column(s) {', '.join(missing)} "
                       f"(header has {shown or 'nothing'})")
    index = [header.index(c) for c in wanted]
    scale = (TIME_UNITS[columns.time_unit.lower()], VOLUME_UNITS[columns.volume_unit.lower()],
             PRESSURE_UNITS[columns.pressure_unit.lower()])
    result = PumpLog([], origin=source)
    skip = result.skip
    truncated_tail = not text.endswith(("\n", "\r"))

    for position, (number, line) in enumerate(lines[1:], start=2):
        if position == len(lines) and truncated_tail:
            skip(number, "truncated", "truncated last line")
            continue
        fields = next(csv.reader(io.StringIO(line)), [])
        if len(fields) != len(header):
            skip(number, "malformed", f"{len(fields)} fields, expected {len(header)}")
            continue
        try:
            values = [float(fields[i]) * s for i, s in zip(index, scale)]
        except ValueError:
            skip(number, "malformed", "a value is not a number")
            continue
        if not all(math.isfinite(v) for v in values):
            skip(number, "non_finite", "a value is NaN or infinite")
            continue
        why = out_of_range(values[2], values[1])
        if why:
            skip(number, "out_of_range", why)
            continue
        if result.rows and values[0] <= result.rows[-1].t_s:
            previous = result.rows[-1]
            if values[0] == previous.t_s:
                same = "same values" if values == [previous.t_s, previous.volume_ml,
                                                   previous.pressure_kpa] else "different values"
                skip(number, "duplicate", f"duplicated time {values[0]:g} s ({same})")
            else:
                skip(number, "out_of_order", f"out-of-order time {values[0]:g} s "
                                             f"(previous {previous.t_s:g} s)")
            continue
        result.rows.append(PumpLogRow(*values))
    if not result.rows:
        raise LogError(f"{source}: no usable row ({len(result.skipped)} skipped"
                       + (f", first: line {result.skipped[0][0]}: {result.skipped[0][1]}"
                          if result.skipped else "") + ")")
    result.report_gaps(gap_factor)
    for problem in result.problems:
        log.warning("%s: %s", source, problem.message)
    return result


def out_of_range(pressure_kpa: float, volume_ml: float = 0.0) -> str | None:
    """Why a reading is no measurement (None if it can be one)."""
    low, high = PRESSURE_RANGE_KPA
    if not low <= pressure_kpa <= high:
        return f"pressure {pressure_kpa:.6g} kPa is outside the sensor's {low:.1f}..{high:.1f} kPa"
    if not abs(volume_ml) <= MAX_VOLUME_ML:
        return f"volume {volume_ml:.6g} mL is more than any syringe holds"
    return None


def find_gaps(t_s: np.ndarray, gap_factor: float = GAP_FACTOR) -> list[tuple[float, float]]:
    """(start, end) of every time step longer than `gap_factor` times the median step."""
    if len(t_s) < 3:
        return []
    steps = np.diff(t_s)
    typical = float(np.median(steps))
    return [(float(t_s[i]), float(t_s[i + 1])) for i in np.flatnonzero(steps > gap_factor * typical)]


def read_pump_log(path: str | Path, columns: PumpLogColumns = PumpLogColumns(),
                  gap_factor: float = GAP_FACTOR) -> PumpLog:
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise LogError(f"cannot read pump log {path}: {exc.strerror}") from exc
    return parse_pump_log(text, columns, str(path), gap_factor)


def write_pump_log(path: str | Path, t_s, volume_ml, pressure_kpa) -> Path:
    """Write samples in the default column layout (what read_pump_log reads back exactly)."""
    path = Path(path)
    data = np.column_stack([np.asarray(t_s, float), np.asarray(volume_ml, float),
                            np.asarray(pressure_kpa, float)])
    with path.open("w", encoding="utf-8") as handle:
        handle.write(",".join(DEFAULT_COLUMNS) + "\n")
        for t, v, p in data.tolist():
            # repr keeps every digit: a log read back gives the same floats.
            handle.write(f"{t!r},{v!r},{p!r}\n")
    return path


PUMP_MOVING_STATES = ("infusing", "withdrawing")


def running_flow_ml_min(status) -> float:
    """The flow a pump status says the pump runs at: its flow while infusing or withdrawing,
    else 0 (a stopped, stalled or safety-stopped pump displaces nothing, whatever was set)."""
    return status.flow_ml_min if status.state in PUMP_MOVING_STATES else 0.0


def pumped_volume_at(status, t_s: float) -> float:
    """Net pumped volume (mL) at `t_s`, carried forward from the last pump status (a
    messages.PumpStatus) at its flow: the pump runs at a constant rate between statuses."""
    return status.pumped_volume_ml + units.ml_min_to_ml_s(running_flow_ml_min(status)) \
        * (t_s - status.t_s)


def interval_flow_ml_min(t0_s: float | None, t1_s: float, flow_before_ml_min: float,
                         flow_ml_min: float, switch_s: float) -> float:
    """Mean pump rate (mL/min) over (t0, t1] when the rate went from `flow_before` to `flow`
    at `switch_s`: what a live reader knows from the statuses, the same rule as
    PumpVolumeTrack.mean_flow_ml_min without the stops it learns only from a recording."""
    if t0_s is None or not t1_s > t0_s:
        return flow_ml_min
    switch = min(max(switch_s, t0_s), t1_s)
    return (flow_before_ml_min * (switch - t0_s) + flow_ml_min * (t1_s - switch)) / (t1_s - t0_s)


def settle_stale_volumes(statuses: list, stop_times_s=()) -> list:
    """Statuses (time order), each one that starts a run anchored to the status after it.

    A status that reports a new state or rate (the one a pump sends on a command) may carry
    the volume of its previous poll, read before the old run's last stretch was counted;
    carrying that forward, the volume would jump at the next status (a flow spike the snap
    detector takes for a rate change, then a second one back). The next status measures the
    run that really started: the volume at the transition is that status's volume less what
    the new rate displaced in between (not when a stop was commanded in between: the run then
    ended early). A status that changes nothing is left as it is."""
    stops = np.sort(np.asarray(list(stop_times_s), float))
    settled = list(statuses)
    # Backwards, so a run of such statuses (a sequencer changing the rate at every sample,
    # each acknowledged with the last poll's volume) is anchored from the poll that ends it.
    for i in range(len(settled) - 2, 0, -1):
        before, here, after = settled[i - 1], settled[i], settled[i + 1]
        dt = after.t_s - here.t_s
        starts_run = (here.state, here.flow_ml_min) != (before.state, before.flow_ml_min)
        stopped_between = np.any((stops > here.t_s) & (stops < after.t_s))
        if starts_run and dt > 0 and not stopped_between:
            volume = after.pumped_volume_ml - units.ml_min_to_ml_s(running_flow_ml_min(here)) * dt
            settled[i] = dataclasses.replace(here, pumped_volume_ml=volume)
    return settled


# A flow command starts the run a later status reports when their rates agree this closely.
COMMAND_RATE_TOLERANCE = 0.01


class PumpVolumeTrack:
    """Pumped volume at any time from a recording's pump statuses and commands.

    Between statuses the pump runs at the last status's rate, but not past what the
    recording says ended that run: a stop command (the pump stops when told to, however slow
    its status stream), or a next status that finds the pump stopped at a volume (the run
    ended there, whenever in between it did). Likewise a run starts when it was commanded:
    a status that reports a new run (a start, a reversal, a new rate) answers the flow
    command sent since the status before it, at that command's rate, and the pump ran from
    the command on (a driver's status arrives a poll or a reply after the pump stepped: taken
    from its stamp, every start would come a sample late, and the tube's step R dq with it).
    From the command to that status the volume goes straight from where the old run left it
    to the status's own."""

    def __init__(self, statuses: list, stop_times_s=(), flow_commands=()):
        self._stops = np.sort(np.asarray(list(stop_times_s), float))
        self.statuses = settle_stale_volumes(sorted(statuses, key=lambda status: status.t_s),
                                             self._stops)
        self._t = np.array([status.t_s for status in self.statuses])
        self._run_starts = _commanded_starts(self.statuses, sorted(flow_commands))

    @property
    def start_s(self) -> float:
        return float(self._t[0])

    def volume_ml(self, t_s: float) -> float:
        """Net pumped volume (mL) at `t_s` (not before the first status)."""
        return self.volume_and_flow(t_s)[0]

    def volume_and_flow(self, t_s: float) -> tuple[float, float]:
        """Net pumped volume (mL) at `t_s` and the pump's rate then (mL/min): the status's
        running rate, 0 once a stop or the next status's stopped volume ended the run; from a
        command that started the next status's run, the run towards that status."""
        k = int(np.searchsorted(self._t, t_s, side="right")) - 1
        start = self._run_starts.get(k + 1)
        if start is not None and t_s >= start:
            begin = self._carried(k, start)[0]
            end_t, end = self._t[k + 1], self.statuses[k + 1].pumped_volume_ml
            fraction = (t_s - start) / (end_t - start)
            return begin + (end - begin) * fraction, units.flow_ml_min(end - begin, end_t - start)
        return self._carried(k, t_s)

    def _carried(self, k: int, t_s: float) -> tuple[float, float]:
        """Status k's volume and rate carried forward to `t_s` (see volume_and_flow)."""
        status = self.statuses[k]
        flow = running_flow_ml_min(status)
        if flow == 0.0:
            return status.pumped_volume_ml, 0.0
        # A stop commanded after this status ends the run at the stop.
        s = int(np.searchsorted(self._stops, status.t_s, side="right"))
        end = t_s
        if s < len(self._stops) and self._stops[s] <= t_s:
            end, flow = float(self._stops[s]), 0.0
        volume = pumped_volume_at(status, end)
        if k + 1 < len(self.statuses):
            following = self.statuses[k + 1]
            if following.state not in PUMP_MOVING_STATES:
                # The next status found the pump stopped: the run went no further than that.
                limit = following.pumped_volume_ml
                if (volume - limit) * running_flow_ml_min(status) >= 0:
                    volume, flow = limit, 0.0
        return volume, flow

    def mean_flow_ml_min(self, t0_s: float, t1_s: float) -> float:
        """The pump's mean rate over (t0, t1] (mL/min): what the sensor's sample at t1 saw
        pumped since the one before. The rate is piecewise constant between statuses and
        stops, so it is summed over those pieces; a rate change inside the interval counts
        for the part of the interval after it."""
        if not t1_s > t0_s:
            return self.volume_and_flow(t1_s)[1]
        starts = np.array(list(self._run_starts.values()), float)
        inside = np.concatenate([self._t[(self._t > t0_s) & (self._t < t1_s)],
                                 self._stops[(self._stops > t0_s) & (self._stops < t1_s)],
                                 starts[(starts > t0_s) & (starts < t1_s)]])
        edges = np.concatenate([[t0_s], np.sort(inside), [t1_s]])
        total = 0.0
        for a, b in zip(edges[:-1], edges[1:]):
            if b > a:
                total += (b - a) * self.volume_and_flow(0.5 * (a + b))[1]
        return total / (t1_s - t0_s)


def _commanded_starts(statuses: list, flow_commands: list) -> dict[int, float]:
    """{index of a status that reports a new run: the time of the flow command that started
    it} (the latest command between it and the status before it at the status's rate; a
    status with no such command keeps its own stamp)."""
    times = np.array([t for t, _ in flow_commands], float)
    starts = {}
    for i in range(1, len(statuses)):
        before, here = statuses[i - 1], statuses[i]
        rate = running_flow_ml_min(here)
        if rate == 0.0 or (here.state, rate) == (before.state, running_flow_ml_min(before)):
            continue
        first, last = np.searchsorted(times, [before.t_s, here.t_s], side="right")
        for t, flow in reversed(flow_commands[first:last]):
            if t < here.t_s and abs(flow - rate) <= COMMAND_RATE_TOLERANCE * abs(rate):
                starts[i] = float(t)
                break
    return starts


def read_pump_bag(path: str | Path, pressure_topic: str | None = None,
                  status_topic: str | None = None, command_topic: str | None = None) -> PumpLog:
    """The same samples from a rosbag2 bag: each valid pressure reading, with the pumped volume
    carried forward from the latest pump status by its flow rate (the pump runs at a constant
    commanded rate between status messages; interpolating between them instead would smear
    each rate change over a status period, which the snap detector would see as a step), but
    not past a stop that the command stream or the next status reveals (PumpVolumeTrack).

    Readings that are not valid (saturated, stale, fault) and messages that do not decode are
    reported and skipped. Readings from before the pump's first status (every recording starts
    with some) are left out and counted in `before_first_status`, not reported as bad."""
    from . import messages, topics
    from .bag import REPAIR_HINT, is_complete, read_bag
    from ..errors import MessageError

    pressure_topic = pressure_topic or topics.PRESSURE.name
    status_topic = status_topic or topics.PUMP_STATUS.name
    command_topic = command_topic or topics.PUMP_COMMAND.name
    source = str(path)
    pressures: list[tuple[int, float, float]] = []    # (order, t, kPa)
    statuses: list = []                                 # messages.PumpStatus
    stop_times: list[float] = []
    flow_commands: list[tuple[float, float]] = []
    result = PumpLog([], origin=source)

    def skip(number: int, kind: str, reason: str) -> None:
        result.skip(number, kind, reason, what="message")

    for number, logged in enumerate(read_bag(path), start=1):
        if logged.topic not in (pressure_topic, status_topic, command_topic):
            continue
        try:
            message = logged.decode()
            if logged.topic == command_topic:
                command = messages.read_pump_command(message)
        except MessageError as exc:
            skip(number, "malformed", f"{logged.topic} does not decode ({exc})")
            continue
        if logged.topic == command_topic:
            if command.mode == "stop":
                stop_times.append(command.t_s)
            elif command.mode == "flow":
                flow_commands.append((command.t_s, command.flow_ml_min))
        elif logged.topic == pressure_topic:
            reading = messages.read_gauge_pressure(message)
            if not reading.valid:
                skip(number, "non_finite", f"pressure reading is {reading.status}")
                continue
            why = out_of_range(reading.pressure_kpa)
            if why:
                skip(number, "out_of_range", why)
                continue
            pressures.append((number, reading.t_s, reading.pressure_kpa))
        else:
            status = messages.read_pump_status(message)
            if math.isfinite(status.pumped_volume_ml) and math.isfinite(status.flow_ml_min):
                statuses.append(status)
    if not statuses:
        raise LogError(f"bag {source}: no pump status on {status_topic}: the pumped volume is unknown")
    track = PumpVolumeTrack(statuses, stop_times, flow_commands)
    previous_t = None
    for number, t, p in sorted(pressures, key=lambda item: item[1]):
        if t < track.start_s:
            result.before_first_status += 1
            log.debug("%s: message %d: pressure at %g s comes before any pump status; left out",
                      source, number, t)
            continue
        if result.rows and t <= result.rows[-1].t_s:
            skip(number, "duplicate" if t == result.rows[-1].t_s else "out_of_order",
                 f"time {t:g} s does not increase")
            continue
        volume = track.volume_ml(t)
        flow = track.mean_flow_ml_min(t if previous_t is None else previous_t, t)
        previous_t = t
        result.rows.append(PumpLogRow(t, volume, p, flow))
    if not result.rows:
        raise LogError(f"bag {source}: no usable pressure reading on {pressure_topic}")
    result.report_gaps()
    if not is_complete(path):
        result.problems.append(LogProblem(0, "unclosed", f"bag {source} was not closed (the "
                                          f"recording was cut off): read up to its last complete "
                                          f"record; {REPAIR_HINT.replace('BAG', source)}"))
    for problem in result.problems:
        log.warning("%s: %s", source, problem.message)
    return result
