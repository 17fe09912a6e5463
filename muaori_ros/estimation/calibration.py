"""Self-calibration: each group's snap thresholds from logged sweeps, written as a module library.

Every attributed snap event is one observation of a unit's threshold: the flow-compensated
pressure just before it (the cavity pressure at which the first unit let go). An event the
belief reads as m units at once is still one observation: the units that followed the first
in the same instant let go at its pressure, not at their own (a false alarm in hindsight
counts not at all). An event whose pressure the readings did not show (a snap across a gap,
an unobserved one in a saturated span) is none. Attribution uses the library's thresholds, which
may be rough estimates, so the fit iterates: attribute with the current thresholds, refit
mean and spread per group and direction, attribute again, until the attribution stops
changing. The detector runs once; only the belief is replayed.

The pressures are the detector's flow-compensated ones (the sensor's reading less `R q`), so
the thresholds are the cavity's, not offset by the tube. The output library is the input
one with only what the fit is sure of replaced and tagged `calibrated`, with `n`
observations and the spread: at least MIN_SNAPS observations and a standard error of the
mean within MAX_STANDARD_ERROR_KPA; anything else keeps the library's numbers (the report
still shows what was seen).

The standard error is honest for few observations: the sample spread over sqrt(n), scaled by
Student's t over the normal (95 % quantiles, n - 1 degrees of freedom: two standard errors
then cover the mean as often as a t interval does), and never below the measurement's own
error of MEASUREMENT_FLOOR_KPA (what a tube offset a few percent off, or a snap placed a
sample late, leaves in every observation alike: averaging does not remove it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable

import numpy as np
import yaml
from scipy.special import stdtrit   # Student t quantile (scipy.stats.t.ppf calls it); scipy.stats costs ~1 s to import

from ..errors import LibraryError
from ..model.actuator import Actuator
from ..model.library import ModuleLibrary, parse_library
from ..paths import default_library_path
from ..yaml_file import dump_keeping_comments, read_yaml_keeping_comments
from .belief import Belief, GroupInfo
from .detector import Snap

MAX_ITERATIONS = 6
# What a calibrated threshold must rest on before it replaces the library's.
MIN_SNAPS = 3
MAX_STANDARD_ERROR_KPA = 0.5
# Spread used for attribution is never taken below this: two lucky observations must not
# make a group's threshold so sharp that its next unit looks impossible.
MIN_ATTRIBUTION_SPREAD_KPA = 0.3
# A bias every observation shares (tube offset, timing), one sigma: the standard error's floor.
MEASUREMENT_FLOOR_KPA = 0.05


@dataclass(frozen=True)
class ThresholdEstimate:
    mean_kpa: float | None
    std_kpa: float | None
    n: int

    @property
    def standard_error_kpa(self) -> float | None:
        if self.std_kpa is None:
            return None
        scale = float(stdtrit(self.n - 1, 0.975)) / 1.959964 if self.n > 1 else math.inf
        return math.hypot(scale * self.std_kpa / math.sqrt(self.n), MEASUREMENT_FLOOR_KPA)

    @property
    def writable(self) -> bool:
        """Sure enough to replace the library's threshold (see the module docstring)."""
        return (self.n >= MIN_SNAPS and self.std_kpa is not None and math.isfinite(self.std_kpa)
                and self.standard_error_kpa <= MAX_STANDARD_ERROR_KPA)

    def as_dict(self) -> dict:
        return {"mean": self.mean_kpa, "std": self.std_kpa, "n": self.n,
                "standard_error": self.standard_error_kpa, "written": self.writable}


def _estimate(values: list[float]) -> ThresholdEstimate:
    if not values:
        return ThresholdEstimate(None, None, 0)
    array = np.asarray(values, float)
    std = float(np.std(array, ddof=1)) if len(array) > 1 else None
    return ThresholdEstimate(float(np.mean(array)), std, len(array))


def attribute_sweeps(groups: tuple[GroupInfo, ...], runs: Iterable[tuple[list, int | None]],
                     measurement_kpa: float = 0.5) -> list[list[tuple[Snap, int | None, int]]]:
    """Replay the belief over each run's ordered items; returns (snap, group, units) per run,
    each snap as the whole run has it (Belief.units_in_hindsight: a pair read as one is two,
    an event that was most probably a false alarm is group None) where the belief still holds
    its update, else as attributed when it came.

    A run is (items, initial_state) where items are ("snap", Snap) and ("extreme", direction,
    pressure, miss probability per group or None) in time order, as the estimator met them."""
    results = []
    for items, initial_state in runs:
        belief = Belief(groups, measurement_kpa=measurement_kpa)
        belief.reset(initial_state)
        attributed = []
        for item in items:
            if item[0] == "snap":
                snap = item[1]
                spread = 0.0 if snap.pressure_observed else abs(snap.step_kpa)
                a = belief.observe_snap(snap.direction, snap.pressure_before_kpa,
                                        snap.popped_volume_ml, spread)
                attributed.append((snap, a.group if a.fault is None else None, a.units))
            else:
                belief.observe_sweep_extreme(item[1], item[2], item[3] if len(item) > 3 else None)
        hindsight = belief.units_in_hindsight()
        first = len(attributed) - len(hindsight)
        for k, (group, units, _) in enumerate(hindsight):
            attributed[first + k] = (attributed[first + k][0], group, units)
        results.append(attributed)
    return results


def fit_thresholds(groups: tuple[GroupInfo, ...], attributed_runs) -> dict[int, dict[str, ThresholdEstimate]]:
    """Per group (by Delta mm): {"plus": estimate, "minus": estimate} from attributed snaps."""
    values = {(i, d): [] for i in range(len(groups)) for d in "+-"}
    for run in attributed_runs:
        for snap, group, units in run:
            if group is not None and units > 0 and snap.pressure_observed:
                values[(group, snap.direction)].append(snap.pressure_before_kpa)
    return {g.delta_mm: {"plus": _estimate(values[(i, "+")]), "minus": _estimate(values[(i, "-")])}
            for i, g in enumerate(groups)}


def _updated_groups(groups, fitted) -> tuple[GroupInfo, ...]:
    out = []
    for g in groups:
        fit = fitted[g.delta_mm]
        changes = {}
        for side in ("plus", "minus"):
            estimate = fit[side]
            if estimate.n >= 2:
                changes[f"{side}_mean_kpa"] = estimate.mean_kpa
                changes[f"{side}_spread_kpa"] = max(estimate.std_kpa, MIN_ATTRIBUTION_SPREAD_KPA)
        out.append(replace(g, **changes))
    return tuple(out)


def calibrate(actuator: Actuator, runs, measurement_kpa: float = 0.5):
    """Iterate attribution and fit; returns (fitted thresholds by Delta, attributed runs)."""
    runs = list(runs)
    groups = Belief.for_actuator(actuator).groups
    previous = None
    for _ in range(MAX_ITERATIONS):
        attributed = attribute_sweeps(groups, runs, measurement_kpa)
        assignment = [[(group, units) for _, group, units in run] for run in attributed]
        fitted = fit_thresholds(groups, attributed)
        if assignment == previous:
            break
        previous = assignment
        groups = _updated_groups(groups, fitted)
    return fitted, attributed


def calibrated_library_data(library: ModuleLibrary, fitted: dict[int, dict[str, ThresholdEstimate]]) -> dict:
    """The library's YAML tree with the fitted thresholds it is sure of replaced, tagged
    `calibrated`."""
    path = library.path if library.path is not None else default_library_path()
    # Re-read the file rather than dump the parsed library: the copy keeps every key as
    # written, and (read round-trip) every comment: the provenance notes of what stays.
    data = read_yaml_keeping_comments(path, LibraryError, "library")
    types = data["module_types"]
    for delta, sides in fitted.items():
        key = next(k for k in types if str(k) == str(delta))
        thresholds = types[key]["thresholds_kpa"]
        for side, estimate in sides.items():
            if estimate.writable:
                thresholds[side] = {"mean": round(estimate.mean_kpa, 3),
                                    "spread": round(estimate.std_kpa, 3),
                                    "n": estimate.n, "source": "calibrated"}
    # what we write must load
    parse_library(yaml.safe_load(dump_keeping_comments(data)), f"{path} (calibrated)")
    return data


def write_calibrated_library(library: ModuleLibrary, fitted, out_path: str | Path) -> Path:
    data = calibrated_library_data(library, fitted)
    out_path = Path(out_path)
    header = ("# MuA-Ori module library, thresholds calibrated from logged sweeps by muaori.\n"
              "# Entries with source: calibrated carry the number of snaps (n) they rest on;\n"
              "# the comments below are those of the library it started from.\n")
    try:
        out_path.write_text(header + dump_keeping_comments(data))
    except OSError as exc:
        raise LibraryError(f"cannot write calibrated library {out_path} ({exc.strerror})") from exc
    return out_path
