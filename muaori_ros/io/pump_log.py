"""CSV pump logs: time, pumped volume and pressure per row, with configurable columns and units.

Default columns `t_s,volume_ml,pressure_kpa`. A row that cannot be used -- wrong number of
fields, a value that is not a finite number, a time that does not increase (duplicate or out
of order), a truncated last line -- is skipped and reported with its line number; the rows
around it are kept. A file with no usable header or no usable row is an error (LogError).
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import LogError

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0}
VOLUME_UNITS = {"ml": 1.0, "ul": 1e-3, "l": 1e3, "m3": 1e6}
PRESSURE_UNITS = {"kpa": 1.0, "pa": 1e-3, "mbar": 0.1, "bar": 100.0, "psi": 6.894757293168361}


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


@dataclass
class PumpLog:
    rows: list[PumpLogRow]
    skipped: list[tuple[int, str]] = field(default_factory=list)   # (line number, reason)

    @property
    def duration_s(self) -> float:
        return self.rows[-1].t_s - self.rows[0].t_s if self.rows else 0.0


def parse_pump_log(text: str, columns: PumpLogColumns = PumpLogColumns(),
                   source: str = "pump log") -> PumpLog:
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise LogError(f"{source}: no header line")
    header_no, header_line = lines[0]
    header = [h.strip() for h in next(csv.reader([header_line]))]
    wanted = (columns.time, columns.volume, columns.pressure)
    missing = [c for c in wanted if c not in header]
    if missing:
        raise LogError(f"{source} line {header_no}: missing column(s) {', '.join(missing)} "
                       f"(header has {', '.join(header) or 'nothing'})")
    index = [header.index(c) for c in wanted]
    scale = (TIME_UNITS[columns.time_unit.lower()], VOLUME_UNITS[columns.volume_unit.lower()],
             PRESSURE_UNITS[columns.pressure_unit.lower()])
    log = PumpLog([])
    truncated_tail = not text.endswith(("\n", "\r"))
    for position, (number, line) in enumerate(lines[1:], start=2):
        fields = next(csv.reader(io.StringIO(line)), [])
        if len(fields) != len(header):
            last = position == len(lines)
            why = "truncated last line" if last and truncated_tail else \
                f"{len(fields)} fields, expected {len(header)}"
            log.skipped.append((number, why))
            continue
        try:
            values = [float(fields[i]) * s for i, s in zip(index, scale)]
        except ValueError:
            log.skipped.append((number, "a value is not a number"))
            continue
        if not all(math.isfinite(v) for v in values):
            log.skipped.append((number, "a value is NaN or infinite"))
            continue
        if log.rows and values[0] <= log.rows[-1].t_s:
            kind = "duplicated" if values[0] == log.rows[-1].t_s else "out-of-order"
            log.skipped.append((number, f"{kind} time {values[0]:g} s"))
            continue
        log.rows.append(PumpLogRow(*values))
    if not log.rows:
        raise LogError(f"{source}: no usable row ({len(log.skipped)} skipped"
                       + (f", first: line {log.skipped[0][0]}: {log.skipped[0][1]}" if log.skipped else "")
                       + ")")
    return log


def read_pump_log(path: str | Path, columns: PumpLogColumns = PumpLogColumns()) -> PumpLog:
    path = Path(path)
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        raise LogError(f"cannot read pump log {path}: {exc.strerror}") from exc
    return parse_pump_log(text, columns, str(path))
