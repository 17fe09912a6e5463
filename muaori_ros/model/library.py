"""The module library: geometry, thresholds, key configurations and cavity curves per type.

Loaded from `config/modules.yaml`. Every number there carries its source (`paper`,
`estimate`, `measured` or `calibrated`); the loader checks the whole schema, rejects unknown
keys (a typo must not silently fall back to a default) and names the offending key on any
error.

A measured library (written by `muaori characterise`) carries more, all optional so that
every library written before still loads: a top-level `provenance` mapping (who measured
what, when, on which rig, from which logs); per threshold its `standard_error`, its
`spread_between_specimens` and `spread_within_specimen` (a unit's threshold varies from
cycle to cycle by the latter; `spread` stays the whole unit-to-unit spread) and the
`specimens` it rests on; per cavity or key number a `spread` over specimens (the simulator
draws each unit's curve from it), a `standard_error` and `n`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import LibraryError
from ..paths import default_library_path
from ..yaml_file import parse_yaml_text, read_text, unknown_key_message
from .hydraulics import CURVE_FORMS, CavityCurve

SOURCES = ("paper", "estimate", "measured", "calibrated")
# Optional keys of a `{value, source}` number in a cavity or a key configuration.
NUMBER_EXTRAS = ("spread", "standard_error", "n")
# Optional keys of a threshold beyond mean, spread, source and n.
THRESHOLD_EXTRAS = ("standard_error", "spread_between_specimens", "spread_within_specimen",
                    "specimens")
CAVITY_NUMBERS = ("rest_volume_ml", "compliance_ml_per_kpa", "stiffening_plus_kpa",
                  "stiffening_minus_kpa", "pop_volume_ml")
KEY_NAMES = ("A", "B", "C", "D", "E", "F")
# Branch s0 runs F (p-) -> A (0) -> B (p+); branch s1 runs E (p-) -> D (0) -> C (p+).
BRANCH_KEYS = {0: ("F", "A", "B"), 1: ("E", "D", "C")}
TYPE_NAMES = {"K": None, "2": 2, "3": 3, "4": 4}


@dataclass(frozen=True)
class Threshold:
    """A snap threshold: mean and spread (one sigma) over units, in kPa."""

    mean_kpa: float
    spread_kpa: float
    source: str
    n: int | None = None      # observations behind a calibrated threshold, when known
    standard_error_kpa: float | None = None
    # The part of `spread_kpa` that is a unit's own scatter from cycle to cycle (measured
    # libraries; 0: a unit snaps at the same pressure every time).
    spread_within_kpa: float = 0.0


@dataclass(frozen=True)
class KeyConfiguration:
    """Axial displacement from the rest height, bending angle, and twist added to alpha."""

    u_z_mm: float
    theta_deg: float
    phi_deg: float


@dataclass(frozen=True)
class ModuleType:
    """Everything the model knows about one kind of module (`K`, or Delta = 2, 3, 4 mm)."""

    name: str
    delta_mm: int | None
    keys: dict[str, KeyConfiguration]
    key_pressures_kpa: dict[str, float]
    structural_min_kpa: float
    structural_max_kpa: float
    cavity: CavityCurve
    p_plus: Threshold | None = None
    p_minus: Threshold | None = None
    # One sigma over units of each cavity number that has one (CAVITY_NUMBERS' names): a
    # measured library's spread over specimens; the simulator draws each unit's curve from it.
    cavity_spreads: dict[str, float] = field(default_factory=dict)

    @property
    def bistable(self) -> bool:
        return self.delta_mm is not None

    def keys_at(self, p_plus_kpa: float, p_minus_kpa: float) -> "ModuleType":
        """This type with its keys at other thresholds (B, C at p+; E, F at p-): a key is the
        configuration at the snap, wherever a unit or a specimen snaps."""
        if not self.bistable:
            return self
        pressures = {**self.key_pressures_kpa, "B": p_plus_kpa, "C": p_plus_kpa,
                     "E": p_minus_kpa, "F": p_minus_kpa}
        return replace(self, key_pressures_kpa=pressures)

    def branch_table(self, branch: int) -> tuple[np.ndarray, np.ndarray]:
        """(pressures kPa (m,), key values (m, 3) as u_z mm, theta deg, phi deg) along a branch."""
        if branch == 1 and not self.bistable:
            raise LibraryError(f"module type {self.name} has no branch s1")
        names = BRANCH_KEYS[branch]
        pressures = np.array([self.key_pressures_kpa[k] for k in names])
        values = np.array([[self.keys[k].u_z_mm, self.keys[k].theta_deg, self.keys[k].phi_deg]
                           for k in names])
        return pressures, values


@dataclass(frozen=True)
class ModuleLibrary:
    edge_mm: float
    height_mm: float
    alpha_deg: float
    theta_max_deg: float
    types: dict[int | None, ModuleType]
    path: Path | None = None
    sources: dict[str, str] = field(default_factory=dict, compare=False)
    # Who measured the library, when, on which rig, from which logs (measured libraries).
    provenance: dict[str, Any] | None = field(default=None, compare=False)

    @property
    def apothem_mm(self) -> float:
        """Distance from a cap's centroid to a side: a = l sqrt(3) / 2."""
        return self.edge_mm * math.sqrt(3.0) / 2.0

    def module_type(self, delta_mm: int | None) -> ModuleType:
        try:
            return self.types[delta_mm]
        except KeyError:
            name = "K" if delta_mm is None else f"{delta_mm} mm"
            raise LibraryError(f"library {self.path}: no module type for Delta = {name}") from None


class _Reader:
    """Walks the YAML tree, remembering where it is, so errors can name the key."""

    def __init__(self, origin: str, sources: dict[str, str]):
        self.origin = origin
        self.sources = sources

    def fail(self, where: str, message: str) -> LibraryError:
        return LibraryError(f"library {self.origin}: {where}: {message}")

    def mapping(self, node: Any, where: str, required: tuple[str, ...],
                optional: tuple[str, ...] = ()) -> dict:
        if not isinstance(node, dict):
            raise self.fail(where, f"expected a mapping, got {type(node).__name__}")
        allowed = required + optional
        unknown = sorted(str(k) for k in node if k not in allowed)
        if unknown:  # before missing keys: a typo is reported as the typo it is
            raise self.fail(where, unknown_key_message(unknown[0], allowed))
        for key in required:
            if key not in node:
                raise self.fail(where, f"missing key '{key}'")
        return node

    def number(self, node: Any, where: str, key: str = "value") -> float:
        value = node.get(key) if isinstance(node, dict) else None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(f"{where}.{key}", f"expected a number, got {value!r}")
        if not math.isfinite(value):
            raise self.fail(f"{where}.{key}", f"must be finite, got {value!r}")
        return float(value)

    def tagged(self, node: Any, where: str, extra: tuple[str, ...] = ()) -> float:
        """A `{value, source}` number; returns the value and records the source."""
        self.mapping(node, where, ("value", "source"), extra)
        self.source(node, where)
        for key in set(extra) & set(node):
            if key == "n":
                self.count(node, where)
            else:
                self.nonnegative(node, where, key)
        return self.number(node, where)

    def nonnegative(self, node: dict, where: str, key: str) -> float:
        value = self.number(node, where, key)
        if value < 0:
            raise self.fail(f"{where}.{key}", f"must be >= 0, got {value}")
        return value

    def count(self, node: dict, where: str, key: str = "n") -> int | None:
        n = node.get(key)
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise self.fail(f"{where}.{key}", f"must be a whole number >= 1, got {n!r}")
        return n

    def source(self, node: dict, where: str) -> None:
        if node["source"] not in SOURCES:
            raise self.fail(f"{where}.source", f"must be one of {', '.join(SOURCES)}, "
                                               f"got {node['source']!r}")
        self.sources[where] = node["source"]


def _threshold(reader: _Reader, node: Any, where: str) -> Threshold:
    reader.mapping(node, where, ("mean", "spread", "source"), ("n",) + THRESHOLD_EXTRAS)
    reader.source(node, where)
    mean, spread = reader.number(node, where, "mean"), reader.nonnegative(node, where, "spread")
    n = reader.count(node, where)
    reader.count(node, where, "specimens")
    extras = {key: reader.nonnegative(node, where, key) for key in THRESHOLD_EXTRAS
              if key in node and key != "specimens"}
    within = extras.get("spread_within_specimen", 0.0)
    if within > spread:
        raise reader.fail(f"{where}.spread_within_specimen",
                          f"{within} exceeds the whole spread {spread}: a unit cannot scatter "
                          "more than units do")
    return Threshold(mean, spread, node["source"], n, extras.get("standard_error"), within)


def _cavity(reader: _Reader, node: Any, where: str,
            bistable: bool) -> tuple[CavityCurve, dict[str, float]]:
    """The curve and the spread over units of each number that has one."""
    names = CAVITY_NUMBERS if bistable else CAVITY_NUMBERS[:-1]
    reader.mapping(node, where, names, ("form",))
    values = {name: reader.tagged(node[name], f"{where}.{name}", NUMBER_EXTRAS) for name in names}
    for name, value in values.items():
        if value <= 0:
            raise reader.fail(f"{where}.{name}", f"must be > 0, got {value}")
    spreads = {name: float(node[name]["spread"]) for name in names if "spread" in node[name]}
    form, knots = _cavity_form(reader, node.get("form"), f"{where}.form")
    return CavityCurve(rest_volume_ml=values["rest_volume_ml"],
                       compliance_ml_per_kpa=values["compliance_ml_per_kpa"],
                       stiffening_plus_kpa=values["stiffening_plus_kpa"],
                       stiffening_minus_kpa=values["stiffening_minus_kpa"],
                       pop_volume_ml=values.get("pop_volume_ml", 0.0),
                       form=form, knots_kpa=knots), spreads


def _cavity_form(reader: _Reader, node: Any, where: str) -> tuple[str, tuple[float, ...]]:
    """Optional curve form: `{value: tanh}` (default) or `{value: piecewise_linear, knots_kpa}`."""
    if node is None:
        return "tanh", ()
    reader.mapping(node, where, ("value", "source"), ("knots_kpa",))
    reader.source(node, where)
    form = node["value"]
    if form not in CURVE_FORMS:
        raise reader.fail(f"{where}.value", f"must be one of {', '.join(CURVE_FORMS)}, got {form!r}")
    if form == "tanh":
        if "knots_kpa" in node:
            raise reader.fail(f"{where}.knots_kpa", "only a piecewise_linear form has knots")
        return form, ()
    knots = node.get("knots_kpa")
    if (not isinstance(knots, list) or len(knots) < 2
            or any(isinstance(k, bool) or not isinstance(k, (int, float)) or not math.isfinite(k)
                   for k in knots)
            or any(b <= a for a, b in zip(knots, knots[1:]))):
        raise reader.fail(f"{where}.knots_kpa",
                          f"expected >= 2 finite, strictly increasing pressures, got {knots!r}")
    return form, tuple(float(k) for k in knots)


def _module_type(reader: _Reader, name: str, node: Any, theta_max: float) -> ModuleType:
    where = f"module_types.{name}"
    delta = TYPE_NAMES[name]
    bistable = delta is not None
    common = ("structural_limits_kpa", "keys", "cavity")
    required = common + (("thresholds_kpa",) if bistable else ("characterised_range_kpa",))
    reader.mapping(node, where, required, ("description",))

    limits = reader.mapping(node["structural_limits_kpa"], f"{where}.structural_limits_kpa",
                            ("min", "max"))
    s_min = reader.tagged(limits["min"], f"{where}.structural_limits_kpa.min")
    s_max = reader.tagged(limits["max"], f"{where}.structural_limits_kpa.max")

    if bistable:
        thr = reader.mapping(node["thresholds_kpa"], f"{where}.thresholds_kpa", ("plus", "minus"))
        p_plus = _threshold(reader, thr["plus"], f"{where}.thresholds_kpa.plus")
        p_minus = _threshold(reader, thr["minus"], f"{where}.thresholds_kpa.minus")
        if not p_minus.mean_kpa < 0 < p_plus.mean_kpa:
            raise reader.fail(f"{where}.thresholds_kpa", "need minus.mean < 0 < plus.mean")
        low, high = p_minus.mean_kpa, p_plus.mean_kpa
        key_names = KEY_NAMES
    else:
        p_plus = p_minus = None
        rng = reader.mapping(node["characterised_range_kpa"], f"{where}.characterised_range_kpa",
                             ("min", "max"))
        low = reader.tagged(rng["min"], f"{where}.characterised_range_kpa.min")
        high = reader.tagged(rng["max"], f"{where}.characterised_range_kpa.max")
        if not low < 0 < high:
            raise reader.fail(f"{where}.characterised_range_kpa", "need min < 0 < max")
        key_names = BRANCH_KEYS[0]
    if not s_min <= low or not high <= s_max:
        raise reader.fail(f"{where}.structural_limits_kpa",
                          f"[{s_min}, {s_max}] kPa must contain the keys' pressures [{low}, {high}]")

    keys_node = reader.mapping(node["keys"], f"{where}.keys", key_names)
    keys = {}
    for key in key_names:
        kw = f"{where}.keys.{key}"
        entry = reader.mapping(keys_node[key], kw, ("u_z_mm", "theta_deg", "phi_deg"))
        config = KeyConfiguration(*(reader.tagged(entry[f], f"{kw}.{f}", NUMBER_EXTRAS)
                                    for f in ("u_z_mm", "theta_deg", "phi_deg")))
        if not 0.0 <= config.theta_deg <= theta_max:
            raise reader.fail(f"{kw}.theta_deg",
                              f"must lie in [0, theta_max = {theta_max}] deg, got {config.theta_deg}")
        if not bistable and config.theta_deg != 0.0:
            raise reader.fail(f"{kw}.theta_deg", "a K module has no modified panel: theta must be 0")
        keys[key] = config
    pressures = {"A": 0.0, "D": 0.0, "B": high, "C": high, "E": low, "F": low}
    cavity, spreads = _cavity(reader, node["cavity"], f"{where}.cavity", bistable)
    return ModuleType(name=name, delta_mm=delta, keys=keys,
                      key_pressures_kpa={k: pressures[k] for k in key_names},
                      structural_min_kpa=s_min, structural_max_kpa=s_max, cavity=cavity,
                      p_plus=p_plus, p_minus=p_minus, cavity_spreads=spreads)


def parse_library(data: Any, origin: str = "<memory>") -> ModuleLibrary:
    """Validate a library already read from YAML; `origin` names it in errors."""
    sources: dict[str, str] = {}
    reader = _Reader(origin, sources)
    root = reader.mapping(data, "top level", ("schema", "geometry", "theta_max_deg", "module_types"),
                          ("provenance",))
    if root["schema"] != 1:
        raise reader.fail("schema", f"unsupported schema {root['schema']!r} (this version reads 1)")
    geometry = reader.mapping(root["geometry"], "geometry", ("edge_mm", "height_mm", "alpha_deg"))
    edge = reader.tagged(geometry["edge_mm"], "geometry.edge_mm")
    height = reader.tagged(geometry["height_mm"], "geometry.height_mm")
    alpha = reader.tagged(geometry["alpha_deg"], "geometry.alpha_deg")
    for key, value in (("edge_mm", edge), ("height_mm", height)):
        if value <= 0:
            raise reader.fail(f"geometry.{key}", f"must be > 0, got {value}")
    theta_max = reader.tagged(root["theta_max_deg"], "theta_max_deg", ("spread",))
    if not 0 < theta_max < 90:
        raise reader.fail("theta_max_deg.value", f"must lie in (0, 90) deg, got {theta_max}")
    if not isinstance(root["module_types"], dict):
        raise reader.fail("module_types", "expected a mapping of module types")
    # `2:` and `"2":` both name the 2 mm type.
    types_node = reader.mapping({str(k): v for k, v in root["module_types"].items()},
                                "module_types", (), tuple(TYPE_NAMES))
    if "K" not in types_node:
        raise reader.fail("module_types", "missing key 'K'")
    types = {TYPE_NAMES[str(name)]: _module_type(reader, str(name), node, theta_max)
             for name, node in types_node.items()}
    return ModuleLibrary(edge_mm=edge, height_mm=height, alpha_deg=alpha, theta_max_deg=theta_max,
                         types=types, path=Path(origin) if origin != "<memory>" else None,
                         sources=sources, provenance=_provenance(reader, root.get("provenance")))


def _provenance(reader: _Reader, node: Any) -> dict[str, Any] | None:
    """Who measured the library and how: a mapping (its keys are the writer's; a `source`
    there, if any, is one of SOURCES)."""
    if node is None:
        return None
    if not isinstance(node, dict):
        raise reader.fail("provenance", f"expected a mapping, got {type(node).__name__}")
    if "source" in node and node["source"] not in SOURCES:
        raise reader.fail("provenance.source", f"must be one of {', '.join(SOURCES)}, "
                                               f"got {node['source']!r}")
    return dict(node)


def load_library(path: str | Path | None = None) -> ModuleLibrary:
    """Load and validate a module library file (default: the shipped `config/modules.yaml`).

    The same text from the same path gives the same library again, not parsed anew: every
    node of a `muaori run` loads it (the file is read each time, so an edit is seen)."""
    path = Path(path) if path is not None else default_library_path()
    return _parse_library_text(str(path), read_text(path, LibraryError, "library"))


@lru_cache(maxsize=16)
def _parse_library_text(path: str, text: str) -> ModuleLibrary:
    return parse_library(parse_yaml_text(text, path, LibraryError, "library"), path)
