"""Pieces every subcommand shares: library and design arguments, JSON and table output."""
from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any, Iterable, Sequence

import numpy as np

from ..errors import MuaoriError
from ..model.actuator import Actuator, load_actuator


def add_design_arguments(parser: argparse.ArgumentParser, optional_because: str = "") -> None:
    """DESIGN and --library; DESIGN may be left out where `optional_because` says why."""
    parser.add_argument("design", metavar="DESIGN", nargs="?" if optional_because else None,
                        help="design text such as '[2//3;4//6]' (quote it), a design YAML file, "
                             "or the name of a shipped design (e.g. paper_2unit)"
                             + (f"; optional {optional_because}" if optional_because else ""))
    parser.add_argument("--library", metavar="FILE", default=None,
                        help="module library YAML (default: the shipped config/modules.yaml)")


def actuator_from_args(args: argparse.Namespace) -> Actuator:
    return load_actuator(args.design, args.library)


def check_option(option: str, value: float | None, *, at_least: float | None = None,
                 above: float | None = None, at_most: float | None = None) -> None:
    """A numeric option is finite and in range, else one MuaoriError line naming the option as
    the user typed it (`--margin-sigma`, not the model's parameter name). None: not given."""
    if value is None:
        return
    bounds = [f">= {at_least:g}"] if at_least is not None else []
    bounds += [f"> {above:g}"] if above is not None else []
    bounds += [f"<= {at_most:g}"] if at_most is not None else []
    ok = math.isfinite(value) and (at_least is None or value >= at_least) \
        and (above is None or value > above) and (at_most is None or value <= at_most)
    if not ok:
        raise MuaoriError(f"{option} must be a finite number{' ' if bounds else ''}"
                          f"{' and '.join(bounds)}, got {value:g}")


def to_jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def print_json(document: Any) -> None:
    json.dump(to_jsonable(document), sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def format_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A plain aligned text table; floats as given (format them before)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) if i else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths)))
             for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
