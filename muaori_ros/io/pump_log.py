"""CSV pump logs: time, pumped volume and sensor pressure, read defensively.

A log is a header line naming the columns, then one sample per line (default columns
`t_s,volume_ml,pressure_kpa`; other columns are ignored, `#` lines are comments). Logs written
by real rigs go wrong in a few ways; each is reported and the row skipped, never guessed at:

- a row with the wrong number of fields or a field that is not a number (`malformed`);
- NaN or infinite values (`non_finite`);
- a timestamp equal to the previous accepted one (`duplicate`) or earlier (`out_of_order`);
- a last line without its newline (`truncated`): the writer died mid-line, so even a line
  that parses may hold a cut number (`12.3` of `12.375`), and it is dropped.

Gaps (a time step far above the log's typical step) keep their rows but are reported, so a
user knows where events cannot be timed. A file with no valid row or without the required
columns is a LogError.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import LogError

log = logging.getLogger(__name__)

DEFAULT_COLUMNS = ("t_s", "volume_ml", "pressure_kpa")
# Other names the default columns go by (`muaori sim --csv` writes these), used only when a
# log has no column of the default name.
COLUMN_ALIASES = {"volume_ml": ("pumped_volume_ml",), "pressure_kpa": ("sensor_pressure_kpa",)}
# A time step this many times the median step counts as a gap.
GAP_FACTOR = 5.0


@dataclass(frozen=True)
class LogProblem:
    """One thing wrong with a log: where (1-based line), what kind, and a readable message."""

    line: int
    kind: str
    message: str


@dataclass
class PumpLog:
    """Valid samples of a log, in time order, and every problem met while reading it."""

    t_s: np.ndarray
    volume_ml: np.ndarray
    pressure_kpa: np.ndarray
    origin: str = "<memory>"
    problems: list[LogProblem] = field(default_factory=list)
    gaps: list[tuple[float, float]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def skipped_rows(self) -> int:
        return sum(1 for p in self.problems if p.kind != "gap")

    def problem_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for problem in self.problems:
            counts[problem.kind] = counts.get(problem.kind, 0) + 1
        return counts


def _split(line: str) -> list[str]:
    return [field.strip() for field in line.split(",")]


def parse_pump_csv(text: str, origin: str = "<memory>",
                   columns: tuple[str, str, str] = DEFAULT_COLUMNS,
                   gap_factor: float = GAP_FACTOR) -> PumpLog:
    """Parse the text of a CSV pump log; see the module docstring for what is skipped."""
    lines = text.split("\n")
    # split("\n") leaves "" after a final newline; anything else there is a cut last line.
    truncated_tail = lines[-1].strip() != ""
    problems: list[LogProblem] = []
    header_index = next((i for i, line in enumerate(lines)
                         if line.strip() and not line.lstrip().startswith("#")), None)
    if header_index is None:
        raise LogError(f"log {origin}: empty (no header line)")
    header = _split(lines[header_index])
    if tuple(columns) == DEFAULT_COLUMNS:
        columns = tuple(name if name in header else next(
            (alias for alias in COLUMN_ALIASES.get(name, ()) if alias in header), name)
            for name in columns)
    missing = [name for name in columns if name not in header]
    if missing:
        raise LogError(f"log {origin}: line {header_index + 1}: missing column(s) "
                       f"{', '.join(missing)} (found: {', '.join(header)})")
    where = [header.index(name) for name in columns]
    rows: list[tuple[float, float, float]] = []
    last_t = -math.inf
    last_row: tuple[float, float, float] | None = None
    for index in range(header_index + 1, len(lines)):
        line = lines[index]
        number = index + 1
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        if index == len(lines) - 1 and truncated_tail:
            problems.append(LogProblem(number, "truncated",
                                       f"line {number}: last line has no newline (cut off); skipped"))
            continue
        fields = _split(line)
        if len(fields) != len(header):
            problems.append(LogProblem(number, "malformed", f"line {number}: {len(fields)} fields, "
                                       f"header has {len(header)}; skipped"))
            continue
        try:
            row = tuple(float(fields[i]) for i in where)
        except ValueError:
            problems.append(LogProblem(number, "malformed",
                                       f"line {number}: not a number in {line.strip()!r}; skipped"))
            continue
        if not all(math.isfinite(v) for v in row):
            problems.append(LogProblem(number, "non_finite",
                                       f"line {number}: NaN or infinite value; skipped"))
            continue
        t = row[0]
        if t == last_t:
            same = "same values" if row == last_row else "different values"
            problems.append(LogProblem(number, "duplicate",
                                       f"line {number}: duplicated timestamp {t} s ({same}); skipped"))
            continue
        if t < last_t:
            problems.append(LogProblem(number, "out_of_order", f"line {number}: timestamp {t} s is "
                                       f"before the previous sample ({last_t} s); skipped"))
            continue
        rows.append(row)
        last_t, last_row = t, row
    if not rows:
        raise LogError(f"log {origin}: no valid sample (" + (
            "; ".join(p.message for p in problems[:3]) or "no data rows") + ")")
    data = np.array(rows, dtype=float)
    result = PumpLog(data[:, 0], data[:, 1], data[:, 2], origin, problems)
    result.gaps = find_gaps(result.t_s, gap_factor)
    for start, end in result.gaps:
        result.problems.append(LogProblem(0, "gap", f"gap of {end - start:.3g} s from {start:.6g} s "
                                                   f"to {end:.6g} s (samples kept)"))
    for problem in result.problems:
        log.warning("log %s: %s", origin, problem.message)
    return result


def find_gaps(t_s: np.ndarray, gap_factor: float = GAP_FACTOR) -> list[tuple[float, float]]:
    """(start, end) of every time step longer than `gap_factor` times the median step."""
    if len(t_s) < 3:
        return []
    steps = np.diff(t_s)
    typical = float(np.median(steps))
    return [(float(t_s[i]), float(t_s[i + 1])) for i in np.flatnonzero(steps > gap_factor * typical)]


def read_pump_csv(path: str | Path, columns: tuple[str, str, str] = DEFAULT_COLUMNS,
                  gap_factor: float = GAP_FACTOR) -> PumpLog:
    """Read a CSV pump log from a file (see parse_pump_csv)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise LogError(f"log {path}: cannot read ({exc.strerror})") from exc
    return parse_pump_csv(text, str(path), columns, gap_factor)


def write_pump_csv(path: str | Path, t_s, volume_ml, pressure_kpa) -> Path:
    """Write samples in the default column layout (what read_pump_csv reads back)."""
    path = Path(path)
    data = np.column_stack([np.asarray(t_s, float), np.asarray(volume_ml, float),
                            np.asarray(pressure_kpa, float)])
    with path.open("w", encoding="utf-8") as handle:
        handle.write(",".join(DEFAULT_COLUMNS) + "\n")
        for t, v, p in data.tolist():
            # repr keeps every digit: a log read back gives the same floats.
            handle.write(f"{t!r},{v!r},{p!r}\n")
    return path
