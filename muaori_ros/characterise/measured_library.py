"""The measured module library: the prior library with what was characterised replaced.

Every number the characterisation measured is written `source: measured`, with what it
rests on: a threshold with its standard error, its spreads between and within specimens,
the snaps (`n`) and the specimens behind it; a cavity number with its standard error, the
specimens (`n`) and, from two specimens on, its `spread` over them (which the simulator draws
each unit's curve from). A threshold's `spread` (what the belief, the planner's safety
margin and the simulator's units take) needs three specimens: with fewer, the prior
library's is kept where it is the larger. What was not measured (a rest volume of a prefilled specimen, the keys without tip
tracking, every type the design does not hold) keeps the prior library's entry and source.

A top-level `provenance` says who measured what, when, on which rig and from which logs.
The file is created, never written over (`open(..., "x")`); what is written is parsed
back first, so it loads as any library.
"""
from __future__ import annotations

import copy
import datetime as dt
import math
from pathlib import Path
from typing import Any

import yaml

from ..errors import LibraryError
from ..model.library import ModuleLibrary, parse_library
from ..paths import default_library_path
from ..yaml_file import read_yaml
from .fits import Summary, TypeFit

# Fewer specimens than this cannot tell how far a new one may lie (two specimens' spread is
# off by a factor of two or more a third of the time): a threshold's written spread, what
# the planner's safety margin and the belief take, is then the prior's where that is larger.
MIN_SPREAD_SPECIMENS = 3
DECIMALS = {"thresholds_kpa": 3, "rest_volume_ml": 3, "compliance_ml_per_kpa": 5,
            "stiffening_plus_kpa": 2, "stiffening_minus_kpa": 2, "pop_volume_ml": 4, "keys": 3}


def _rounded(value: float | None, decimals: int) -> float | None:
    return None if value is None or not math.isfinite(value) else round(float(value), decimals)


def _measured_number(summary: Summary, decimals: int) -> dict[str, Any]:
    entry: dict[str, Any] = {"value": _rounded(summary.value, decimals), "source": "measured"}
    if summary.standard_error is not None and math.isfinite(summary.standard_error):
        entry["standard_error"] = _rounded(summary.standard_error, decimals + 2)
    if summary.spread is not None and summary.n >= 2:
        entry["spread"] = _rounded(summary.spread, decimals + 1)
    entry["n"] = int(summary.n)
    return entry


def _measured_threshold(fit, prior) -> dict[str, Any]:
    d = DECIMALS["thresholds_kpa"]
    spread = fit.spread_kpa if fit.specimens >= MIN_SPREAD_SPECIMENS else max(prior.spread_kpa, fit.spread_kpa)
    entry: dict[str, Any] = {"mean": _rounded(fit.mean_kpa, d), "spread": _rounded(spread, d),
                             "source": "measured", "n": int(fit.n), "specimens": int(fit.specimens)}
    if fit.standard_error_kpa is not None:
        entry["standard_error"] = _rounded(fit.standard_error_kpa, d + 1)
    if fit.between_kpa is not None:
        entry["spread_between_specimens"] = _rounded(fit.between_kpa, d)
    if fit.within_kpa is not None:
        # no more than the whole spread written (rounding must not make it exceed it)
        entry["spread_within_specimen"] = min(_rounded(fit.within_kpa, d), entry["spread"])
    return entry


def measured_library_data(prior: ModuleLibrary, fits: dict[str, TypeFit],
                          provenance: dict[str, Any]) -> dict:
    """The prior library's YAML tree with the measured numbers in and the provenance on top."""
    path = prior.path if prior.path is not None else default_library_path()
    data = copy.deepcopy(read_yaml(path, LibraryError, "library"))   # keeps every key as written
    types = {str(k): v for k, v in data["module_types"].items()}
    data["module_types"] = types
    for name, fit in fits.items():
        node = types[name]
        for side, threshold in fit.thresholds.items():
            prior_threshold = fit.module_type.p_plus if side == "plus" else fit.module_type.p_minus
            node["thresholds_kpa"][side] = _measured_threshold(threshold, prior_threshold)
        for number, summary in fit.cavity.items():
            node["cavity"][number] = _measured_number(summary, DECIMALS[number])
        if fit.keys:
            for key, fields in fit.keys["keys"].items():
                for field_name, summary in fields.items():
                    node["keys"][key][field_name] = _measured_number(summary, DECIMALS["keys"])
    ordered = {"schema": data.pop("schema"), "provenance": provenance}
    ordered.update(data)
    parse_library(ordered, f"{path} (measured)")    # what we write must load
    return ordered


def provenance_record(*, design: str, type_names: list[str], specimens: list[dict], cycles: int,
                      rate_ml_min: float, margin_kpa: float, rig: dict, prior: ModuleLibrary,
                      operator: str, command: str, tip_tracks: list[str]) -> dict[str, Any]:
    """Who measured what, when, how and from which logs (paths relative to the library)."""
    from .. import __version__
    return {"source": "measured",
            "tool": f"muaori characterise {__version__}",
            "created_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "operator": operator, "design": design, "module_types": type_names,
            "specimens": specimens, "cycles_per_specimen": int(cycles),
            "rate_ml_min": float(rate_ml_min), "margin_kpa": float(margin_kpa),
            "rig": rig, "logs": [s["bag"] for s in specimens] + list(tip_tracks),
            "prior_library": str(prior.path if prior.path is not None else default_library_path()),
            "command": command}


def write_measured_library(data: dict, path: Path) -> Path:
    """Create `path` with the library (refused if it exists: never written over)."""
    header = ("# MuA-Ori module library measured by `muaori characterise` (see provenance).\n"
              "# Entries with source: measured carry their standard error and what they rest\n"
              "# on (n, specimens); the rest is the prior library's, with its sources.\n")
    try:
        with open(path, "x") as out:
            out.write(header + yaml.safe_dump(data, sort_keys=False))
    except FileExistsError:
        raise LibraryError(f"{path} exists already: a measured library is never written over "
                           "(choose another --out)") from None
    except OSError as exc:
        raise LibraryError(f"cannot write the measured library {path} ({exc.strerror})") from exc
    return path
