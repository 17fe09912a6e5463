"""The whole design space at once: the 38 module choices and batched configuration tips.

Designs are integer arrays of choice indices (bottom module first). All designs whose
modules have the same set of panel depths share one state diagram, hence one list of
configurations; per such signature the local transform of each of the 38 choices at each
configuration is computed once, and designs only gather and compose. The inverse-design
searches build on the same tables.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from itertools import product
from typing import Callable, Sequence

import numpy as np

from .actuator import interpolate_keys
from .design import DELTAS_MM, Design, ModuleSpec
from .kinematics import Geometry, compose_chains, face_angle_rad, module_transforms
from .library import ModuleLibrary
from .state_diagram import ConfigurationPoint, StateDiagram


def _all_choices() -> tuple[ModuleSpec, ...]:
    choices = [ModuleSpec(d, c, f) for d, c, f in product(DELTAS_MM, (+1, -1), range(1, 7))]
    choices += [ModuleSpec(None, c, None) for c in (+1, -1)]
    return tuple(choices)


MODULE_CHOICES: tuple[ModuleSpec, ...] = _all_choices()   # 3 x 2 x 6 + 2 = 38
CHOICE_INDEX = {m: i for i, m in enumerate(MODULE_CHOICES)}


def design_from_indices(indices) -> Design:
    return Design(tuple(MODULE_CHOICES[int(i)] for i in indices))


def indices_of(design: Design) -> np.ndarray:
    return np.array([CHOICE_INDEX[m] for m in design], dtype=np.int64)


@dataclass(frozen=True)
class SignatureTable:
    """Per set of panel depths: its configurations and every choice's local transform at each."""

    deltas_mm: tuple[int, ...]
    configurations: tuple[ConfigurationPoint, ...]
    rotations: np.ndarray      # (38, m, 3, 3)
    translations: np.ndarray   # (38, m, 3)


def choice_deltas() -> np.ndarray:
    """Delta of each choice (0 for K)."""
    return np.array([m.delta_mm or 0 for m in MODULE_CHOICES])


def signature_of(indices: np.ndarray) -> np.ndarray:
    """Bit mask of the depths present in each design ((..., n) -> (...)); bit i = DELTAS_MM[i]."""
    deltas = choice_deltas()[indices]
    mask = np.zeros(indices.shape[:-1], dtype=np.int64)
    for bit, delta in enumerate(DELTAS_MM):
        mask |= np.any(deltas == delta, axis=-1).astype(np.int64) << bit
    return mask


ConfigurationSet = Callable[[StateDiagram], Sequence[ConfigurationPoint]]


class DesignSpace:
    """Batched evaluation of configuration tips for many designs sharing one library.

    `configurations` picks the (state, pressure) points of a diagram that count as the
    design's configurations: the paper's discrete set by default; the inverse design offers a
    continuous-pressure set through it.
    """

    def __init__(self, library: ModuleLibrary, configurations: ConfigurationSet | None = None):
        self.library = library
        self.configurations = configurations or StateDiagram.configurations
        self.geometry = Geometry(library.height_mm, library.alpha_deg, library.apothem_mm)
        self._tables: dict[int, SignatureTable] = {}

    def table(self, signature: int) -> SignatureTable:
        if signature not in self._tables:
            self._tables[signature] = self._build_table(signature)
        return self._tables[signature]

    def _build_table(self, signature: int) -> SignatureTable:
        deltas = tuple(d for bit, d in enumerate(DELTAS_MM) if signature >> bit & 1)
        design = Design(tuple(ModuleSpec(d, 1, 1) for d in deltas) or (ModuleSpec(None, 1, None),))
        diagram = StateDiagram.for_design(design, self.library)
        configs = tuple(self.configurations(diagram))
        group_of = {d: i for i, d in enumerate(deltas)}
        m = len(configs)
        keys = np.empty((len(MODULE_CHOICES), m, 3))
        for c, choice in enumerate(MODULE_CHOICES):
            module_type = self.library.module_type(choice.delta_mm)
            for j, point in enumerate(configs):
                # Choices whose depth is not in this signature never occur in its designs.
                group = group_of.get(choice.delta_mm)
                branch = point.state >> group & 1 if group is not None else 0
                keys[c, j] = interpolate_keys(module_type, branch, point.pressure_kpa)
        chirality = np.array([m_.chirality for m_ in MODULE_CHOICES], dtype=float)[:, None]
        faces = np.array([face_angle_rad(m_.face) if m_.face else 0.0 for m_ in MODULE_CHOICES])[:, None]
        bent = np.array([m_.bistable for m_ in MODULE_CHOICES], dtype=float)[:, None]
        rotations, translations = module_transforms(self.geometry, keys[..., 0], keys[..., 1],
                                                    keys[..., 2], chirality, faces, bent)
        return SignatureTable(deltas, configs, rotations, translations)

    def tips(self, indices) -> list[tuple[np.ndarray, SignatureTable, np.ndarray]]:
        """Configuration tips of designs (D, n): per signature, (design rows, table, tips (d, m, 3))."""
        indices = np.atleast_2d(np.asarray(indices, dtype=np.int64))
        signatures = signature_of(indices)
        out = []
        for signature in np.unique(signatures):
            rows = np.flatnonzero(signatures == signature)
            table = self.table(int(signature))
            chosen = indices[rows]                                   # (d, n)
            rotations = np.moveaxis(table.rotations[chosen], 1, 2)   # (d, m, n, 3, 3)
            translations = np.moveaxis(table.translations[chosen], 1, 2)
            _, tips = compose_chains(rotations, translations)
            out.append((rows, table, tips))
        return out


@lru_cache(maxsize=None)
def all_designs(n: int) -> np.ndarray:
    """Every design of n modules as choice indices, (38^n, n)."""
    grids = np.meshgrid(*([np.arange(len(MODULE_CHOICES))] * n), indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=-1)
