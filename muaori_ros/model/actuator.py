"""An actuator: a design bound to a module library, with its pose at any (state, pressure)."""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from ..paths import config_dir
from .design import Design, load_design
from .kinematics import (Geometry, chain_frames_floats, chain_tip_floats, compose_chains,
                         face_angle_rad, module_transform_floats, module_transforms, tip_metrics)
from .library import ModuleLibrary, ModuleType, load_library
from .state_diagram import StateDiagram

CAVITY_VOLUMES_KEPT = 4096   # (state, pressure) answers an actuator keeps (then starts again)


@dataclass(frozen=True)
class Pose:
    """Tip of the actuator in the base frame, with the paper's two summary numbers (worked
    out when asked: most callers -- the estimator ten times a second -- want the tip only)."""

    tip_mm: np.ndarray
    rotation: np.ndarray
    height_mm: float = field(repr=False)

    @cached_property
    def _metrics(self) -> tuple[float, float]:
        deployment, theta_act = tip_metrics(self.tip_mm, self.height_mm)
        return float(deployment), float(theta_act)

    @property
    def deployment(self) -> float:
        """||d|| / h"""
        return self._metrics[0]

    @property
    def theta_act_deg(self) -> float:
        return self._metrics[1]


def interpolate_keys(module_type: ModuleType, branch: int, pressure_kpa) -> np.ndarray:
    """(..., 3) u_z mm, theta deg, phi deg on a branch, piecewise linear between keys.

    Past the last key the end value holds (the module is not characterised beyond it)."""
    pressures, values = module_type.branch_table(branch)
    p = np.asarray(pressure_kpa, dtype=float)
    return np.stack([np.interp(p, pressures, values[:, j]) for j in range(3)], axis=-1)


def interp_scalar(x: float, xp: list[float], fp: list[float]) -> float:
    """`np.interp(x, xp, fp)` for one float, the same arithmetic without the array round trip."""
    return interp_columns(x, xp, (fp,))[0]


def interp_columns(x: float, xp: list[float], columns) -> list[float]:
    """`interp_scalar(x, xp, fp)` for every fp in `columns`, the knot found once."""
    if x != x:
        return [x for _ in columns]
    if x >= xp[-1]:
        return [fp[-1] for fp in columns]
    if x < xp[0]:
        return [fp[0] for fp in columns]
    j = bisect_right(xp, x) - 1
    if xp[j] == x:
        return [fp[j] for fp in columns]
    step, offset = xp[j + 1] - xp[j], x - xp[j]
    values = []
    for fp in columns:
        slope = (fp[j + 1] - fp[j]) / step
        value = slope * offset + fp[j]
        if value != value:   # inf slope times 0: numpy's fall-backs
            value = slope * (x - xp[j + 1]) + fp[j + 1]
            if value != value and fp[j] == fp[j + 1]:
                value = fp[j]
        values.append(value)
    return values


class Actuator:
    """A design plus the library that gives its modules' behaviour."""

    def __init__(self, design: Design, library: ModuleLibrary):
        self.design = design
        self.library = library
        self.module_types = tuple(library.module_type(m.delta_mm) for m in design)
        self.diagram = StateDiagram.for_design(design, library)
        self.geometry = Geometry(library.height_mm, library.alpha_deg, library.apothem_mm)

    @cached_property
    def module_groups(self) -> np.ndarray:
        """Group index of each module (-1 for K modules)."""
        index = {g.delta_mm: i for i, g in enumerate(self.diagram.groups)}
        return np.array([index.get(m.delta_mm, -1) for m in self.design], dtype=int)

    def module_branches(self, state: int) -> np.ndarray:
        """Branch (0 or 1) of each module in actuator state `state` (bit i = group i)."""
        groups = self.module_groups
        return np.where(groups >= 0, (state >> np.maximum(groups, 0)) & 1, 0)

    def module_keys(self, state: int, pressure_kpa: float) -> np.ndarray:
        """(n, 3) interpolated key values of every module."""
        branches = self.module_branches(state)
        return np.array([interpolate_keys(t, int(b), pressure_kpa)
                         for t, b in zip(self.module_types, branches)])

    @cached_property
    def _key_tables(self) -> list[dict[int, tuple[list[float], list[list[float]]]]]:
        """Per module, per branch: key pressures and the three key columns, as lists."""
        tables = []
        for module_type in self.module_types:
            branches = (0, 1) if module_type.bistable else (0,)
            per_branch = {}
            for b in branches:
                pressures, values = module_type.branch_table(b)
                per_branch[b] = (pressures.tolist(), values.T.tolist())
            tables.append(per_branch)
        return tables

    @cached_property
    def _distinct_modules(self) -> tuple[list[tuple[int, int, int | None, dict]], list[int]]:
        """The modules that move alike -- same type, chirality and side, so the same group
        and branch in every state -- once each: ((group or -1, chirality, face, key table)
        per distinct module, the distinct index of every module bottom first)."""
        distinct, index, seen = [], [], {}
        for group, module, table in zip(self.module_groups, self.design, self._key_tables):
            key = (module.delta_mm, module.chirality, module.face)
            if key not in seen:
                seen[key] = len(distinct)
                distinct.append((int(group), module.chirality, module.face, table))
            index.append(seen[key])
        return distinct, index

    def _module_transforms(self, state: int, pressure_kpa: float) -> list:
        # The scalar path on floats (the same interpolation as module_keys): the estimator
        # and the markers call it at every state they publish. Each distinct module is
        # evaluated once (a 12-module stack of four kinds: four transforms, not twelve).
        self.diagram.check_state(state)
        p = float(pressure_kpa)
        distinct, index = self._distinct_modules
        transforms = []
        for group, chirality, face, table in distinct:
            xp, columns = table[(state >> group) & 1 if group >= 0 else 0]
            u_z, theta, phi = interp_columns(p, xp, columns)
            transforms.append(module_transform_floats(self.geometry, u_z, theta, phi, chirality, face))
        return [transforms[k] for k in index]

    def pose(self, state: int, pressure_kpa: float) -> Pose:
        """Scalar forward kinematics: one (state, pressure)."""
        rotation, tip = chain_frames_floats(self._module_transforms(state, pressure_kpa))[-1]
        return Pose(np.array(tip), np.array(rotation), self.geometry.height_mm)

    def tip_floats(self, state: int, pressure_kpa: float) -> tuple[float, float, float]:
        """`pose(...).tip_mm` as a float tuple (the estimator's state message needs no more)."""
        return chain_tip_floats(self._module_transforms(state, pressure_kpa))

    def cap_frames(self, state: int, pressure_kpa: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """(R, centroid mm) of every cap in the base frame, the base cap first (for drawing)."""
        return cap_frames_as_arrays(self.cap_frames_floats(state, pressure_kpa))

    def cap_frames_floats(self, state: int, pressure_kpa: float) -> list:
        """`cap_frames` above the base cap, as float tuples (the markers look at the tip
        first and draw only when it moved)."""
        return chain_frames_floats(self._module_transforms(state, pressure_kpa))

    def poses(self, states, pressures_kpa) -> tuple[np.ndarray, np.ndarray]:
        """Batched forward kinematics over many (state, pressure): (R (m,3,3), tips (m,3))."""
        states = np.atleast_1d(np.asarray(states, dtype=int))
        pressures = np.atleast_1d(np.asarray(pressures_kpa, dtype=float))
        states, pressures = np.broadcast_arrays(states, pressures)
        n = len(self.design)
        keys = np.empty(states.shape + (n, 3))
        groups = self.module_groups
        for k, module_type in enumerate(self.module_types):
            branch = (states >> max(groups[k], 0)) & 1 if groups[k] >= 0 else np.zeros_like(states)
            for b in np.unique(branch):
                mask = branch == b
                keys[mask, k] = interpolate_keys(module_type, int(b), pressures[mask])
        chirality = np.array([m.chirality for m in self.design], dtype=float)
        faces = np.array([face_angle_rad(m.face) if m.face else 0.0 for m in self.design])
        bent = np.array([m.face is not None for m in self.design], dtype=float)
        rotations, translations = module_transforms(
            self.geometry, keys[..., 0], keys[..., 1], keys[..., 2], chirality, faces, bent)
        return compose_chains(rotations, translations)

    def cavity_volume_ml(self, state: int, pressure_kpa) -> np.ndarray:
        """Total cavity volume of the stack (mL) at a gauge pressure on state's branches.

        One pressure (not an array) is answered from the answers kept for this actuator when
        it was asked before: planning a tour asks the same few (state, pressure) pairs over
        and over (a 12-module tour: 1500 questions, 22 of them different)."""
        if np.ndim(pressure_kpa) == 0:
            key = (int(state), float(pressure_kpa))
            kept = self._cavity_volumes.get(key)
            if kept is None:
                if len(self._cavity_volumes) >= CAVITY_VOLUMES_KEPT:
                    self._cavity_volumes.clear()
                kept = self._cavity_volumes[key] = self._sum_cavity_volumes(state, pressure_kpa)
            return kept
        return self._sum_cavity_volumes(state, pressure_kpa)

    def _sum_cavity_volumes(self, state: int, pressure_kpa) -> np.ndarray:
        branches = self.module_branches(state)
        return sum(t.cavity.volume_ml(pressure_kpa, bool(b))
                   for t, b in zip(self.module_types, branches))

    @cached_property
    def _cavity_volumes(self) -> dict[tuple[int, float], Any]:
        return {}


def cap_frames_as_arrays(frames) -> list[tuple[np.ndarray, np.ndarray]]:
    """`Actuator.cap_frames` from its `cap_frames_floats`: arrays, the base cap first."""
    return [(np.eye(3), np.zeros(3))] + [(np.array(r), np.array(p)) for r, p in frames]


def load_actuator(design: str, library: str | None = None) -> Actuator:
    """An actuator from a design text, design file or shipped design name, and a library file
    (None or empty: the shipped library)."""
    return Actuator(load_design(design, config_dir() / "designs"), load_library(library or None))
