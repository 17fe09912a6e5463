"""A batch of printed modules for the simulator: a hidden "true" library, and its specimens.

A lab's modules are not our estimates: their thresholds sit a kPa or so off, their cavities
are stiffer or softer. `draw_batch_library` draws such a library about a given one: every
bistable type's thresholds shifted by up to `threshold_shift_kpa` (uniform), its cavity's
compliance scaled by up to `compliance_factor`, its rest volume, stiffening and pop volume
by up to `volume_factor`; then gives the numbers the spreads a batch has from specimen to
specimen (`specimen_spreads`) and the thresholds a unit's own scatter from cycle to cycle
(`cycle_scatter_kpa`). Written as a library file, it is what `muaori characterise
--truth-library` builds specimens from: each specimen is the plant's draw with its seed
(`specimen_truth` reads that draw back, for the benchmarks and tests that score a
characterisation against it).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from muaori_ros.model.actuator import Actuator
from muaori_ros.model.library import parse_library
from muaori_ros.paths import default_library_path

from .parameters import PlantParameters
from .plant import Plant

# One sigma over specimens, as a fraction of each cavity number (estimates of a printed batch).
SPECIMEN_SPREADS = {"rest_volume_ml": 0.01, "compliance_ml_per_kpa": 0.03,
                    "stiffening_plus_kpa": 0.03, "stiffening_minus_kpa": 0.03, "pop_volume_ml": 0.03}


def draw_batch_library(seed: int, base: str | Path | None = None, *, threshold_shift_kpa: float = 1.5,
                       compliance_factor: float = 0.2, volume_factor: float = 0.1,
                       specimen_spreads: dict[str, float] | None = None,
                       cycle_scatter_kpa: float = 0.1, key_shift: tuple[float, float, float] = (0.0, 0.0, 0.0),
                       at_bounds: bool = False) -> dict:
    """The YAML tree of a hidden batch library drawn about `base` (default: the shipped one).

    `key_shift` (mm, deg, deg): the keys' u_z, theta and phi shifted by up to that much
    (uniform; a bend stays within [0, theta_max], and the paper's theta_max at E is kept).
    `at_bounds`: every shift and factor at its bound, with a random sign (the batch as far
    from the base as the bounds allow)."""
    rng = np.random.default_rng(seed)

    def shift(bound: float) -> float:
        return bound * (1.0 if rng.random() < 0.5 else -1.0) if at_bounds else rng.uniform(-bound, bound)

    data = copy.deepcopy(yaml.safe_load(Path(base or default_library_path()).read_text()))
    spreads = SPECIMEN_SPREADS if specimen_spreads is None else specimen_spreads
    theta_max = float(data["theta_max_deg"]["value"])
    for name, node in data["module_types"].items():
        for key, fields in node["keys"].items():
            for field_name, bound in zip(("u_z_mm", "theta_deg", "phi_deg"), key_shift):
                entry = fields[field_name]
                if bound <= 0 or key == "A" or (field_name == "theta_deg" and (key == "E" or name == "K")):
                    continue        # A is the rest (0 by definition), E's bend the caps' stop
                value = float(entry["value"]) + shift(bound)
                if field_name == "theta_deg":
                    value = min(max(value, 0.0), theta_max)
                entry["value"], entry["source"] = value, "estimate"
        cavity = node["cavity"]
        for number, entry in cavity.items():
            if number == "form":
                continue
            factor = compliance_factor if number == "compliance_ml_per_kpa" else volume_factor
            entry["value"] = float(entry["value"]) * (1.0 + shift(factor))
            entry["source"] = "estimate"
            if spreads.get(number, 0.0) > 0:
                entry["spread"] = spreads[number] * entry["value"]
        if "thresholds_kpa" in node:
            for side in ("plus", "minus"):
                threshold = node["thresholds_kpa"][side]
                threshold["mean"] = float(threshold["mean"]) + shift(threshold_shift_kpa)
                threshold["source"] = "estimate"
                threshold["spread_within_specimen"] = min(cycle_scatter_kpa, threshold["spread"])
    parse_library(data, f"batch library (seed {seed})")
    return data


def write_batch_library(path: str | Path, seed: int, **options) -> Path:
    path = Path(path)
    path.write_text("# A hidden batch of modules for the simulator (sim_driver.batch), seed "
                    f"{seed}.\n" + yaml.safe_dump(draw_batch_library(seed, **options), sort_keys=False))
    return path


@dataclass(frozen=True)
class SpecimenTruth:
    """What the plant built for one specimen: each unit's own thresholds and cavity curve."""

    seed: int
    thresholds_kpa: tuple[tuple[float, float], ...]     # (p+, p-) per unit, its own (mean)
    cavities: tuple                                     # CavityCurve per unit


def specimen_truth(actuator: Actuator, seed: int, parameters: PlantParameters | None = None) -> SpecimenTruth:
    """The draw of the specimen the simulator builds with `seed` (the same Plant draws)."""
    plant = Plant(actuator, parameters or PlantParameters(), seed=seed)
    return SpecimenTruth(seed, plant.unit_threshold_means_kpa, plant.unit_cavities)


def type_truth(truths: list[SpecimenTruth], actuator: Actuator, type_name: str) -> dict[str, float]:
    """A type's true mean over the given specimens: thresholds and cavity numbers."""
    units = [k for k, t in enumerate(actuator.module_types) if t.name == type_name]
    out = {}
    if actuator.module_types[units[0]].bistable:
        out["plus"] = float(np.mean([t.thresholds_kpa[k][0] for t in truths for k in units]))
        out["minus"] = float(np.mean([t.thresholds_kpa[k][1] for t in truths for k in units]))
    for number in ("rest_volume_ml", "compliance_ml_per_kpa", "stiffening_plus_kpa",
                   "stiffening_minus_kpa", "pop_volume_ml"):
        out[number] = float(np.mean([getattr(t.cavities[k], number) for t in truths for k in units]))
    return out

