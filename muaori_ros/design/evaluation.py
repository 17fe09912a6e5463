"""Counting, batched evaluation of an objective over designs, with the tables that make it fast.

Why it is fast. A design's configurations depend only on its signature (the set of panel
depths present), and stacking a super-cell can change it. So per signature S and super-cell
length k, the frames of every (k-1)-module "stem" whose depths lie within S are composed once
at S's configurations and kept, with the 38 modules' local tips. Scoring all 38^k
super-cells on a fixed prefix is then, for each signature the prefix can grow into: the
prefix's frames at S's configurations (one short chain), composed with every stem in one
batch (prefix R @ stem R, prefix t + prefix R @ stem t), and the objective's `score_local`
of the last modules' tips in those frames. For target errors that needs no per-candidate
rotation at all: the targets move into each stem's frame (a few thousand small products)
and what remains is distances, 38 candidates per stem.

Every score computed counts as one evaluation of Psi (`evaluations`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import SearchError
from ..model.actuator import Actuator
from ..model.design import DELTAS_MM, Design, ModuleSpec
from ..model.design_space import MODULE_CHOICES, DesignSpace, design_from_indices, signature_of
from ..model.kinematics import compose_chains
from ..model.state_diagram import StateDiagram
from .objectives import Objective

N_CHOICES = len(MODULE_CHOICES)
# Super-cells longer than 3 modules would need 38^4 = 2.1e6 cached tips per configuration.
MAX_CELL_LENGTH = 3
CHOICE_SIGNATURES = signature_of(np.arange(N_CHOICES)[:, None])
# Floats held at once by the generic evaluation's gathered frames (about 50 MB).
GENERIC_CHUNK_FLOATS = 6_000_000
# Stems scored together: 64 stems x 38 modules x 36 configurations keep an objective's
# temporaries in cache, and bound its memory whatever the number of targets.
STEM_CHUNK = 64


@dataclass(frozen=True)
class Stems:
    """All (k-1)-module stems and last modules of super-cells within one signature."""

    rotations: np.ndarray     # (s, m, 3, 3) stem top frame at each configuration
    translations: np.ndarray  # (s, m, 3)
    last_tips: np.ndarray     # (3, c, m) each allowed last module's tip in its base frame
    indices: np.ndarray       # (s, c) super-cell index in all_designs(k) order
    signatures: np.ndarray    # (s, c) each super-cell's own signature


class Evaluator:
    """One objective over one design space, counting its evaluations."""

    def __init__(self, space: DesignSpace, objective: Objective):
        self.space = space
        self.objective = objective
        self.evaluations = 0
        self._contexts: dict[int, object] = {}
        self._stems: dict[tuple[int, int], Stems] = {}

    # -- per-signature data ------------------------------------------------------------------
    def diagram(self, signature: int) -> StateDiagram:
        deltas = self.space.table(signature).deltas_mm
        modules = tuple(ModuleSpec(d, 1, 1) for d in deltas) or (ModuleSpec(None, 1, None),)
        return StateDiagram.for_design(Design(modules), self.space.library)

    def context(self, signature: int):
        if signature not in self._contexts:
            table = self.space.table(signature)
            self._contexts[signature] = self.objective.context(table, self.diagram(signature))
        return self._contexts[signature]

    def prefix_frames(self, prefix: np.ndarray, signature: int) -> tuple[np.ndarray, np.ndarray]:
        """The prefix's top frame at each configuration of `signature`: (m,3,3), (m,3)."""
        table = self.space.table(signature)
        m = len(table.configurations)
        if len(prefix) == 0:
            return np.broadcast_to(np.eye(3), (m, 3, 3)), np.zeros((m, 3))
        rotations = np.moveaxis(table.rotations[prefix], 0, 1)      # (m, n_p, 3, 3)
        translations = np.moveaxis(table.translations[prefix], 0, 1)
        return compose_chains(rotations, translations)

    def stems(self, length: int, signature: int) -> Stems:
        key = (length, signature)
        if key not in self._stems:
            self._stems[key] = self._build_stems(length, signature)
        return self._stems[key]

    def _build_stems(self, length: int, signature: int) -> Stems:
        table = self.space.table(signature)
        m = len(table.configurations)
        choices = np.flatnonzero((CHOICE_SIGNATURES & ~signature) == 0)
        rotations, translations = table.rotations[choices], table.translations[choices]
        stem_rot = np.broadcast_to(np.eye(3), (1, m, 3, 3))
        stem_t = np.zeros((1, m, 3))
        for _ in range(length - 1):
            stem_t = (stem_t[:, None] + np.einsum("smij,cmj->scmi", stem_rot, translations)
                      ).reshape(-1, m, 3)
            stem_rot = (stem_rot[:, None] @ rotations[None]).reshape(-1, m, 3, 3)
        grids = np.meshgrid(*([choices] * length), indexing="ij")          # first module slowest
        combos = np.stack([g.ravel() for g in grids], axis=-1)
        shape = (len(stem_rot), len(choices))
        indices = np.ravel_multi_index(combos.T, (N_CHOICES,) * length).reshape(shape)
        signatures = np.bitwise_or.reduce(CHOICE_SIGNATURES[combos], axis=1).reshape(shape)
        last_tips = np.ascontiguousarray(np.moveaxis(translations, -1, 0))
        return Stems(np.ascontiguousarray(stem_rot), stem_t, last_tips, indices, signatures)

    # -- scoring -----------------------------------------------------------------------------
    def extensions(self, prefix, length: int) -> np.ndarray:
        """Scores of the prefix with each of the 38^length super-cells on top, in all_designs order."""
        if not 1 <= length <= MAX_CELL_LENGTH:
            raise SearchError(f"super-cells have 1..{MAX_CELL_LENGTH} modules, got {length}")
        prefix = np.asarray(prefix, dtype=np.int64)
        prefix_signature = int(signature_of(prefix[None])[0]) if len(prefix) else 0
        scores = np.full(N_CHOICES ** length, np.nan)
        for signature in range(1 << len(DELTAS_MM)):
            if signature & prefix_signature != prefix_signature:
                continue
            stems = self.stems(length, signature)
            mask = (stems.signatures | prefix_signature) == signature
            rows = np.flatnonzero(mask.any(axis=1))      # stems with a super-cell of this S
            if not len(rows):
                continue
            prefix_rot, prefix_t = self.prefix_frames(prefix, signature)
            context = self.context(signature)
            for start in range(0, len(rows), STEM_CHUNK):
                chunk = rows[start:start + STEM_CHUNK]
                frame_rot = prefix_rot[None] @ stems.rotations[chunk]
                frame_t = prefix_t[None] + np.einsum("mij,smj->smi", prefix_rot,
                                                     stems.translations[chunk])
                block = self.objective.score_local(stems.last_tips, frame_rot, frame_t, context)
                scores[stems.indices[chunk][mask[chunk]]] = block[mask[chunk]]
        self.evaluations += scores.size
        return scores

    def evaluate(self, designs) -> np.ndarray:
        """Scores of arbitrary designs (D, n) of one length, composed from scratch."""
        designs = np.atleast_2d(np.asarray(designs, dtype=np.int64))
        if designs.size == 0:
            return np.empty(len(designs))
        if designs.min() < 0 or designs.max() >= N_CHOICES:
            raise SearchError(f"module choice indices must be 0..{N_CHOICES - 1}")
        scores = np.empty(len(designs))
        # 12 floats per module frame, at most 36 configurations (three groups)
        chunk = max(1, GENERIC_CHUNK_FLOATS // (designs.shape[1] * 12 * 36))
        for start in range(0, len(designs), chunk):
            block = designs[start:start + chunk]
            for rows, table, tips in self.space.tips(block):
                signature = int(signature_of(block[rows[:1]])[0])
                scores[start + rows] = self.objective.score_tips(np.moveaxis(tips, -1, 0),
                                                                 self.context(signature))
        self.evaluations += len(designs)
        return scores

    def fresh_score(self, indices) -> float:
        """One design's score from the scalar kinematics (Actuator.pose), not counted.

        The searches' batched numbers are checked against this."""
        indices = np.asarray(indices, dtype=np.int64)
        actuator = self.actuator(indices)
        points = tuple(self.space.configurations(actuator.diagram))
        signature = int(signature_of(indices[None])[0])
        if len(points) != len(self.space.table(signature).configurations):
            raise RuntimeError("configuration lists of a design and its signature differ")
        tips = np.array([actuator.pose(p.state, p.pressure_kpa).tip_mm for p in points])
        return float(self.objective.score_tips(tips.T[:, None, :], self.context(signature))[0])

    def actuator(self, indices) -> Actuator:
        return Actuator(design_from_indices(indices), self.space.library)
