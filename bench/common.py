"""Shared by the benchmarks: timing, a table on stdout, JSON in bench/results/."""
from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def best_time(function, repeats: int = 5, warmup: int = 1) -> float:
    """Minimum wall time over repeats after warm-up (seconds)."""
    for _ in range(warmup):
        function()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        times.append(time.perf_counter() - start)
    return min(times)


def write_results(name: str, rows: list[dict], extra: dict | None = None) -> Path:
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{name}.json"
    document = {"benchmark": name, "machine": {"python": platform.python_version(),
                                               "processor": platform.processor(),
                                               "cpus": os.cpu_count()},
                "rows": rows, **(extra or {})}
    path.write_text(json.dumps(document, indent=2))
    return path


def print_table(rows: list[dict], columns: list[tuple[str, str]]) -> None:
    """columns: (key, format spec)."""
    cells = [[key for key, _ in columns]] + [[format(r[k], f) if f else str(r[k]) for k, f in columns]
                                             for r in rows]
    widths = [max(len(c[i]) for c in cells) for i in range(len(columns))]
    for j, row in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(row, widths)))
        if j == 0:
            print("  ".join("-" * w for w in widths))
