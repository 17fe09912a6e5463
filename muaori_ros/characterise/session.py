"""A characterisation session: the protocol on one specimen after another, one bag each.

The scene (`config/scenes/characterise.yaml` on the simulator, `characterise_twins` on the
serial twins, or a hardware scene such as `hardware`) names the pump side; each specimen runs
it once through `muaori run`'s own runner (`runner.run_scene`) into `OUT/<specimen id>/`
(the bag, and the protocol's record `protocol.json` beside it), with an `estimator` and a
`characterise` node added where the scene has none, and without the nodes that would
command the pump themselves (a `sweep`, a closed loop). For every specimen the scene is set
to:

- the design being characterised, on every node that takes one, and the prior library on
  the estimator and the protocol (what the lab knew before);
- on the simulator and the twins, the modules the simulator builds: the truth library
  (`--truth-library`; default the prior) with a seed of the specimen's own (its draw of the
  thresholds and cavity curves), mounted dry when the protocol fills it;
- the protocol's rate, cycles, margin and fill, and the pump node's own pressure and volume
  limits (the protocol turns inside them).

Before each specimen the operator is told which to mount (on real hardware the session
waits for Enter); progress goes to stderr. A specimen whose run ended in a fault ends the
session: what ran is kept, nothing is fitted from it.
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable, TextIO

from ..errors import MuaoriError, SceneError
from ..model.actuator import Actuator
from ..nodes.registry import NODE_KINDS
from ..runner import run_scene
from ..scene import Scene, SceneNode
from .specimen_log import PROTOCOL_RECORD

PROTOCOL_NODE = "characterise"
# Nodes of a scene that command the pump themselves: not run beside the protocol.
PUMP_COMMANDERS = ("sweep", "sequencer", "planner", "replay")
# The pump node's own defaults of the limits the protocol must respect (nodes/pump.py).
PUMP_LIMIT_DEFAULTS = {"max_pressure_kpa": 60.0, "min_pressure_kpa": -60.0,
                       "max_volume_ml": 25.0, "min_volume_ml": -25.0, "max_rate_ml_min": 30.0}
# The volume plan: the top of a cycle is this far past the highest threshold (its spread
# times this, plus the margin, plus the estimator's confirmation on the way).
PLAN_SIGMAS = 3.0
CONFIRMATION_KPA = 3.0
# A specimen's run may last this many times its planned time (the scene's own length, if
# longer, stands): the protocol ends it, the length is only the backstop.
DURATION_FACTOR = 3.0
HOLD_S, START_S = 2.0, 60.0


@dataclass(frozen=True)
class SessionSettings:
    design: str
    specimen_ids: tuple[str, ...]
    cycles: int
    rate_ml_min: float
    margin_kpa: float
    fill: str
    prior_library: str          # "" = the shipped one
    truth_library: str = ""     # simulator and twins: the modules built ("" = the prior)
    seed: int | None = None     # the first specimen's draw (None: the scene's seed)


@dataclass
class SpecimenRun:
    specimen: str
    folder: Path
    report: dict

    @property
    def protocol(self) -> dict:
        return self.report.get("characterise", {})

    @property
    def failed(self) -> bool:
        return bool(self.report.get("failed")) or self.protocol.get("phase") != "done"


def pump_side(scene: Scene) -> SceneNode:
    """The node that drives the pump (the sim node stands in for it on the simulator)."""
    for node in scene.nodes:
        if node.kind.name in ("pump", "sim"):
            return node
    raise SceneError(f"scene {scene.path}: characterisation needs a pump (or sim) node")


def pump_limits(scene: Scene) -> dict[str, float]:
    node = pump_side(scene)
    return {name: float(node.parameters.get(name, default)) for name, default in PUMP_LIMIT_DEFAULTS.items()}


def check_scene(scene: Scene, settings: SessionSettings, actuator: Actuator) -> None:
    """Refuse up front what cannot work: a rate the pump refuses, a truth library on real
    hardware, a syringe too small for the fill and the cycle."""
    if scene.hardware == "serial" and settings.truth_library:
        raise MuaoriError("--truth-library gives the simulator's modules; on real hardware the "
                          "modules are the printed ones")
    limits = pump_limits(scene)
    if settings.rate_ml_min > limits["max_rate_ml_min"]:
        raise MuaoriError(f"--rate {settings.rate_ml_min:g} mL/min is above the pump node's "
                          f"max_rate_ml_min {limits['max_rate_ml_min']:g}")
    low, high = planned_volume_ml(actuator, settings)
    if high > limits["max_volume_ml"] - 1.0 or low < limits["min_volume_ml"] + 1.0:
        raise MuaoriError(
            f"the protocol may need {low:.0f} to {high:.0f} mL pumped (library estimate"
            f"{', the dry fill included' if settings.fill == 'pump' else ''}), beyond the pump "
            f"node's volume limits {limits['min_volume_ml']:g} to {limits['max_volume_ml']:g} mL "
            f"in scene {scene.name}: use a larger syringe (and its limits)"
            + (", or fill the specimens beforehand (--fill prefilled)" if settings.fill == "pump" else ""))


def planned_volume_ml(actuator: Actuator, settings: SessionSettings) -> tuple[float, float]:
    """(lowest, highest) net pumped volume the protocol should reach, from the prior library:
    the top of a cycle with every unit out, the bottom with every unit in."""
    groups = actuator.diagram.groups
    if groups:
        top = max(g.p_plus.mean_kpa + PLAN_SIGMAS * g.p_plus.spread_kpa for g in groups)
        bottom = min(g.p_minus.mean_kpa - PLAN_SIGMAS * g.p_minus.spread_kpa for g in groups)
        top, bottom = top + settings.margin_kpa + CONFIRMATION_KPA, bottom - settings.margin_kpa - CONFIRMATION_KPA
    else:
        ranges = [t.key_pressures_kpa for t in actuator.module_types]
        top, bottom = min(r["B"] for r in ranges), max(r["F"] for r in ranges)
    everything_out = (1 << len(groups)) - 1
    rest = float(actuator.cavity_volume_ml(0, 0.0))
    high = float(actuator.cavity_volume_ml(everything_out, top)) - rest
    low = float(actuator.cavity_volume_ml(0, bottom)) - rest
    if settings.fill == "pump":
        high, low = high + rest, low + rest
    return min(low, 0.0), high


def specimen_scene(scene: Scene, settings: SessionSettings, index: int, actuator: Actuator) -> Scene:
    """The scene for specimen `index` (0-based), as the module docstring says."""
    limits = pump_limits(scene)
    seed = specimen_scene_seed(scene, settings, index)
    modules = settings.truth_library or settings.prior_library
    dry = settings.fill == "pump"
    syringe = simulated_syringe(scene, settings)
    protocol = {"rate_ml_min": float(settings.rate_ml_min), "cycles": int(settings.cycles),
                "margin_kpa": float(settings.margin_kpa), "fill": settings.fill,
                **{name: limits[name] for name in ("max_pressure_kpa", "min_pressure_kpa",
                                                    "max_volume_ml", "min_volume_ml")}}
    nodes = []
    for node in scene.nodes:
        if node.kind.name in PUMP_COMMANDERS:
            continue        # a hardware scene's own sweep, a closed loop: the protocol drives
        if node.kind.name == "estimator" and not actuator.diagram.groups:
            continue        # nothing snaps: no belief to keep (and the estimator needs a group)
        parameters = dict(node.parameters)
        if "design" in node.kind.scene_parameters:
            parameters["design"] = settings.design
        if "library" in node.kind.scene_parameters:
            parameters["library"] = settings.prior_library
        if node.kind.name == "sim":
            parameters.update(library=modules, seed=seed, dry_start=dry, **syringe)
        if node.kind.name == PROTOCOL_NODE:
            parameters.update(protocol)
        nodes.append(replace(node, parameters=parameters))
    kinds = {node.kind.name for node in nodes}
    if "estimator" not in kinds and actuator.diagram.groups:
        nodes.append(SceneNode("estimator", NODE_KINDS["estimator"],
                               {"design": settings.design, "library": settings.prior_library}))
    if PROTOCOL_NODE not in kinds:
        nodes.append(SceneNode(PROTOCOL_NODE, NODE_KINDS[PROTOCOL_NODE],
                               {"design": settings.design, "library": settings.prior_library,
                                **protocol}))
    twin = None
    if scene.hardware == "twins":
        twin = {**(scene.twin or {}), "design": settings.design, "library": modules,
                "seed": seed, "dry_start": dry, **syringe}
    duration = max(scene.duration_s, DURATION_FACTOR * planned_seconds(actuator, settings))
    return replace(scene, design=settings.design, seed=seed, nodes=tuple(nodes),
                   until=PROTOCOL_NODE, twin=twin, duration_s=duration)


def specimen_scene_seed(scene: Scene, settings: SessionSettings, index: int) -> int:
    """The simulator's draw of specimen `index`: the first specimen's seed, counted up."""
    return (scene.seed if settings.seed is None else settings.seed) + index


def planned_seconds(actuator: Actuator, settings: SessionSettings) -> float:
    """About how long one specimen's protocol runs (the library's volumes at the rate)."""
    low, high = planned_volume_ml(actuator, settings)
    rest = float(actuator.cavity_volume_ml(0, 0.0)) if settings.fill == "pump" else 0.0
    volume = rest + settings.cycles * 2.0 * (high - low) + abs(low)
    return 60.0 * volume / settings.rate_ml_min + 2 * settings.cycles * HOLD_S + START_S


def simulated_syringe(scene: Scene, settings: SessionSettings) -> dict[str, float]:
    """The simulated syringe's fill: as the scene gives it for a dry fill (it must push the
    rest volume and the cycle in), half of it for a prefilled specimen (it must also pull)."""
    if settings.fill == "pump":
        return {}
    node = scene.twin if scene.hardware == "twins" else next(
        (n.parameters for n in scene.nodes if n.kind.name == "sim"), None)
    if not node or "syringe_capacity_ml" not in node:
        return {}
    return {"syringe_fill_ml": 0.5 * float(node["syringe_capacity_ml"])}


def check_folders(out: Path, specimen_ids: tuple[str, ...]) -> None:
    """Every specimen's folder must be free of a bag and a protocol record."""
    for specimen in specimen_ids:
        folder = out / specimen
        for held in ("bag", PROTOCOL_RECORD):
            if (folder / held).exists():
                raise MuaoriError(f"--out {out}: {folder / held} exists already (a run of "
                                  f"specimen {specimen}); choose another folder")


class Operator:
    """What the operator is told (stderr) and, on real hardware, asked (stdin)."""

    def __init__(self, hardware: str, stream: TextIO | None = None, answers: TextIO | None = None):
        # The process's streams as they are when the session starts (not when this module was
        # first imported: a caller, or a test's capture, may have replaced them since).
        self.hardware = hardware
        self.stream = stream if stream is not None else sys.stderr
        self.answers = answers if answers is not None else sys.stdin

    def say(self, text: str) -> None:
        print(f"muaori characterise: {text}", file=self.stream, flush=True)

    def mount(self, specimen: str, index: int, total: int, fill: str, previous: str | None) -> None:
        how = ("dry, vent open, on the primed line" if fill == "pump"
               else "filled with water, at rest, on the primed line")
        swap = f"swap specimens: take {previous} off; " if previous else ""
        if self.hardware == "serial":
            self.say(f"{swap}mount specimen {specimen} ({index + 1} of {total}) {how}, then "
                     "press Enter (Ctrl-D to stop)")
            if not self.answers.readline():
                raise KeyboardInterrupt
        else:
            where = "the serial twins" if self.hardware == "twins" else "the simulator"
            self.say(f"{swap}specimen {specimen} ({index + 1} of {total}) on {where}, "
                     f"mounted {how}")


class SpecimenProgress:
    """Progress lines on stderr: at every leg and at least every `every_s` of wall time."""

    def __init__(self, operator: Operator, specimen: str, every_s: float = 2.0, clock=time.monotonic):
        self.operator, self.specimen, self.every_s, self.clock = operator, specimen, every_s, clock
        self._last = (None, -math.inf)

    def __call__(self, at) -> None:
        if at.until is None:
            return
        done, total, what = at.until
        now = self.clock()
        if done != self._last[0] or now - self._last[1] >= self.every_s:
            self._last = (done, now)
            self.operator.say(f"{self.specimen}: {done:.0f} / {total:.0f} {what}, "
                              f"{at.elapsed_s:.1f} s run")


def declared_tube(scene: Scene) -> dict:
    """The tube's resistance as the scene declares it (its estimator's parameter, > 0), which
    the fits correct with; {} where it declares none (then it is estimated from the log)."""
    for node in scene.nodes:
        resistance = node.parameters.get("tube_resistance_kpa_per_ml_min", 0.0) \
            if node.kind.name == "estimator" else 0.0
        if resistance > 0:
            return {"resistance_kpa_per_ml_min": float(resistance), "source": f"scene {scene.name}"}
    return {}


def describe_rig(scene: Scene) -> dict:
    """The rig as the scene describes it: hardware, pump and syringe, sensor (provenance)."""
    rig: dict = {"hardware": scene.hardware, "scene": scene.name}
    for node in scene.nodes:
        p = node.parameters
        if node.kind.name == "pump":
            rig["pump"] = {k: p[k] for k in ("protocol", "port", "address", "syringe_volume_ml",
                                             "syringe_diameter_mm") if k in p}
        elif node.kind.name == "pressure_sensor":
            rig["sensor"] = {"part": "Honeywell ASDXRRX015PDAA5 (+-15 psi)",
                             **{k: p[k] for k in ("port", "calibration_file") if k in p}}
        elif node.kind.name == "sim":
            rig["pump"] = {"simulated": True, **{k: p[k] for k in ("syringe_capacity_ml", "sample_period_s",
                                                                   "mode", "noise_kpa") if k in p}}
    if scene.hardware == "twins":
        rig["twin"] = {k: v for k, v in (scene.twin or {}).items() if k != "library"}
        rig["twin_time_scale"] = scene.twin_time_scale
    return rig


def run_session(scene: Scene, settings: SessionSettings, actuator: Actuator, out: Path,
                operator: Operator, progress: bool = True) -> list[SpecimenRun]:
    """Every specimen in turn; stops at the first that failed or was interrupted."""
    runs = []
    total = len(settings.specimen_ids)
    for index, specimen in enumerate(settings.specimen_ids):
        operator.mount(specimen, index, total, settings.fill,
                       settings.specimen_ids[index - 1] if index else None)
        folder = out / specimen
        report = run_scene(specimen_scene(scene, settings, index, actuator), folder,
                           progress=SpecimenProgress(operator, specimen) if progress else None)
        run = SpecimenRun(specimen, folder, report)
        record = {**run.protocol, "rig": describe_rig(scene), "seed": specimen_scene_seed(scene, settings, index),
                  "tube": declared_tube(scene)}
        (folder / PROTOCOL_RECORD).write_text(json.dumps(_json_safe(record), indent=1))
        runs.append(run)
        operator.say(f"{specimen}: {run.protocol.get('outcome', report['stopped'])}")
        if report["stopped"] == "interrupted":
            raise KeyboardInterrupt
        if run.failed:
            break
    return runs


def _json_safe(value):
    """NaN as null (the record is read back by json, which takes no NaN in strict form)."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
