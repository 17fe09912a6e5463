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



def closed_loop_scene(design: str, batch_library: str | Path, library: str, target_mm, seed: int,
                      scene: str = "demo"):
    """The shipped closed-loop scene driving one specimen of the batch (`seed`) to a target
    tip with the stack on `library` ("" = the shipped one): the planner, estimator and
    sequencer believe `library`, the sim builds the batch's modules."""
    from dataclasses import replace
    from muaori_ros.scene import load_scene
    loaded = load_scene(scene)
    nodes = []
    for node in loaded.nodes:
        if node.kind.name == "markers":
            continue
        parameters = dict(node.parameters)
        if "design" in node.kind.scene_parameters:
            parameters["design"] = design
        if "library" in node.kind.scene_parameters:
            parameters["library"] = library
        if node.kind.name == "sim":
            parameters.update(library=str(batch_library), seed=seed)
        if node.kind.name == "planner":
            parameters.update(targets_mm=", ".join(f"{v:.4f}" for v in target_mm), target_states="")
        nodes.append(replace(node, parameters=parameters))
    return replace(loaded, design=design, seed=seed, nodes=tuple(nodes))


def leg_outcome(report: dict, truth: Actuator, target_mm, flow_ml_min: float, seed: int) -> dict:
    """A closed-loop run's first leg against the truth (the batch, `truth`, and the specimen
    the simulator built from it with `seed`): the true tip's error at its end (mm),
    and the planner's predicted seconds against the leg's own and against its pumping (the
    volume it moved at the full rate: the seconds the plan's volume stands for; the
    sequencer's slow approach to each set-point and its settling come on top, whatever the
    library)."""
    from muaori_ros.io.pump_log import read_pump_bag
    from .tracker import true_tips
    leg = report["targets"][0]
    start, end = leg["started_s"], leg["started_s"] + leg["seconds"]
    log = read_pump_bag(report["bag"])
    _, tip, cavity = true_tips(truth, report["bag"], [end], log=log,
                               unit_thresholds_kpa=specimen_truth(truth, seed).thresholds_kpa,
                               tube_resistance_kpa_s_per_ml=PlantParameters().tube_resistance_kpa_s_per_ml)
    during = (log.t_s >= start) & (log.t_s <= end)
    pumped_s = float(np.sum(np.abs(np.diff(log.volume_ml[during])))) / flow_ml_min * 60.0
    return {"tip error mm": float(np.linalg.norm(tip[0] - np.asarray(target_mm))),
            "predicted s": leg["predicted_seconds"], "took s": leg["seconds"], "pumping s": pumped_s,
            "time error %": 100.0 * (leg["predicted_seconds"] / leg["seconds"] - 1.0),
            "pumping time error %": 100.0 * (leg["predicted_seconds"] / pumped_s - 1.0),
            "reached": leg.get("reached_state"), "planned kPa": leg["planned_pressure_kpa"],
            "true kPa": float(cavity[0]), "failed": report["failed"]}
